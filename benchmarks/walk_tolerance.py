"""How precisely must the motor spikes land for the walk to speed up with the tonic rate? The perfect code of the
mirrored walking design with every desired spike moved by a fixed offset, the same in every cycle, walked at
every rate of ``gait.py``'s sweep.

    python benchmarks/walk_tolerance.py    # writes benchmarks/results/walk_tolerance.json (about 8 minutes)
    python benchmarks/walk_tolerance.py --tiny   # 2 s walks, two rates, no file (keeps the script working)

The code is the one ``walk_cpg.py --readout constructed --mirror --whole-windows`` builds a readout for (the walk
gait over the walking CPG's 250 Hz cycle in an even whole number of 20 ms windows, error-diffused counts, each
right leg's counts its left partner's half a cycle on); at each rate its spikes are laid on cycles of the CPG's
period there, time-normalised, and decoded by the cycle-aligned decoder at that rate's windows
(``walking.decode_aligned``), as ``gait.py``'s sweep decodes the network. A CPG's timing errors are mostly the
same from cycle to cycle (each desired spike is played by one PFN neuron whose arrival moves with the rate by its
own amount), so each draw gives every desired spike one Gaussian offset of standard deviation ``sigma`` (ms,
time-normalised onto the 250 Hz cycle) and keeps it in every cycle, at every rate alike (``fixed``) or growing
with the cycle's compression from 250 Hz (``grow``: none at 250 Hz, the whole offset at 600); the offsets of different
desired spikes are independent (a mirrored readout's right legs share their partners' PFN neurons' timing: this
is the harder case). Per code size, sigma and draw: the forward distance and heading drift in 20 s at each rate,
and whether the walk meets ``gait.speed_floors``' rising floor (each rate's forward >= the previous one's minus
5%) and its 80% of the replay.
"""
from __future__ import annotations

import numpy as np

from common import report, walk_args
from gait import SWEEP_HZ, keeps_share_of_replay, rises_with_rate
from walk_gap import DT, _walk

from cpgjax.cpg.coding import PopulationCode
from cpgjax.robot import gaits
from cpgjax.tasks import walking

SIGMAS_MS = (0.0, 2.0, 3.0, 4.0)
#: how a draw's offsets depend on the rate: ``fixed``, the same at every rate; ``grow``, in proportion to how much
#: the cycle is compressed against 250 Hz, ``(P_250 - P) / (P_250 - P_600)`` (0 at 250 Hz, the whole offset at
#: 600 Hz, the other way below 250 Hz), as a PFN neuron's move grows with the rate's distance from the one the
#: readout was built at
MODES = ("fixed", "grow")


def _args(ap):
    ap.add_argument("--sigmas", default=",".join(f"{s:g}" for s in SIGMAS_MS), help="offsets' standard deviations "
                    "(ms, time-normalised), comma separated")
    ap.add_argument("--modes", default=",".join(MODES), help=f"of {', '.join(MODES)}: offsets the same at every "
                    "rate, or growing with the cycle's compression (comma separated)")
    ap.add_argument("--draws", type=int, default=4, help="draws of the offsets per sigma (sigma 0: one walk)")
    ap.add_argument("--neurons-per-joint", default="25", help="code sizes (motor neurons per joint; the paper: "
                    "25), comma separated")


def _numbers(text: str, name: str, kind=float) -> list:
    try:
        vals = [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"{name} {text!r}: expected numbers, comma separated") from None
    if not vals or any(v < 0 for v in vals):
        raise SystemExit(f"{name} {text!r}: expected one or more numbers >= 0")
    return vals


def tolerance(cfg, T: float, rates, sigmas, draws: int, neurons_per_joint: int, modes=MODES) -> dict:
    """The study for one code size (see the module): ``{"sigma_0": row, "<mode>": {"sigma_<s>": row}}``, each
    row ``{"forward_cm_20s": (draws, rates), "heading_drift_deg": (draws, rates), "rises": [bool per draw],
    "ge_0.8_of_replay": [...], "max_abs_drift_deg"}`` (lists; sigma 0 is one walk, the same in every mode)."""
    curve = walking.period_curve(cfg, tuple(sorted(set(rates) | {walking.SLOW_HZ})))
    cyc = float(walking.period_at(curve, walking.SLOW_HZ))
    code = PopulationCode.of(cfg.replace(neurons_per_joint=neurons_per_joint))
    n_win = walking.whole_windows(cyc, code.window_ms, even=True)
    scale = cyc / (n_win * code.window_ms)
    gt = walking.gait_targets("walk", cyc, code=code, seed=0, quantizer="diffuse", windows_per_cycle=n_win,
                              mirror=True)
    neuron, t_ms = gt.targets.neuron, gt.targets.time_ms
    n_t = int(round(T / DT))
    replay = []
    for rate in rates:
        P = walking.period_at(curve, rate)
        replay.append(_walk(gaits.commands(np.arange(n_t) * DT, P / 1000.0, "walk"))["forward_cm"])
    out = {"cycle_ms": cyc, "windows_per_cycle": int(n_win), "desired_spikes": int(neuron.size),
           "replay_forward_cm_20s": replay}
    p_fast = walking.period_at(curve, 600.0)
    for mode, sig in [(None, 0.0)] * (0.0 in sigmas) + [(m, s) for m in modes for s in sigmas if s != 0]:
        fwd, drift = [], []
        for d in range(1 if sig == 0 else draws):
            off = np.random.default_rng(d).normal(0.0, sig, neuron.size)  # one offset per desired spike
            f_row, d_row = [], []
            for rate in rates:
                P = walking.period_at(curve, rate)
                s = P / cyc
                g = 1.0 if mode != "grow" else (cyc - P) / (cyc - p_fast)
                on = np.arange(int(1000.0 * T / P) + 2) * P
                tt = np.concatenate([o + (t_ms + g * off) * s for o in on[:-1]])
                tt = np.round(tt / cfg.resolution) * cfg.resolution
                nn = np.tile(neuron, on.size - 1)
                o = np.argsort(tt, kind="stable")
                win = walking.window_for_rate(curve, rate, window_ms=code.window_ms) * scale
                w = _walk(walking.decode_aligned(nn[o], tt[o], on, 20.0, n_t, win, code))
                f_row.append(w["forward_cm"])
                d_row.append(w["heading_drift_deg"])
            fwd.append(f_row)
            drift.append(d_row)
        (out if mode is None else out.setdefault(mode, {}))[f"sigma_{sig:g}"] = {
            "forward_cm_20s": fwd, "heading_drift_deg": drift,
            "rises": [rises_with_rate(r) for r in fwd], "ge_0.8_of_replay": [keeps_share_of_replay(r, replay) for r in fwd],
            "max_abs_drift_deg": float(np.abs(drift).max())}
    return out


def main(argv=None):
    a, T = walk_args(argv, "walk_tolerance", extra=_args)
    sigmas = _numbers(a.sigmas, "--sigmas")
    sizes = [int(n) for n in _numbers(a.neurons_per_joint, "--neurons-per-joint", int)]
    modes = [m.strip() for m in a.modes.split(",") if m.strip()]
    if not modes or any(m not in MODES for m in modes):
        raise SystemExit(f"--modes {a.modes!r}: expected some of {', '.join(MODES)}")
    if a.draws < 1 or 0 in sizes:
        raise SystemExit("--draws and --neurons-per-joint: expected whole numbers >= 1")
    rates = (250.0, 500.0) if a.tiny else SWEEP_HZ
    cfg = walking.walk_cpg_config(pfn_size=500, w_drive=(200.0, 1100.0), w_tonic_pfn=100.0, mirror_halves=True)
    res = {"rates_hz": list(rates), "sigmas_ms": sigmas, "draws": a.draws, "modes": modes,
           "codes": {str(n): tolerance(cfg, T, rates, sigmas, a.draws, n, modes) for n in sizes}}
    return report(res, a.out, write=not a.tiny)


if __name__ == "__main__":
    main()
