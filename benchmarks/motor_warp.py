"""Does a learned motor pattern survive an *ideal* speed change? The trained motor pools driven by the 250 Hz
PFN raster scaled in time by ``s = period(rate) / period(250 Hz)``: every PFN spike exactly where a perfectly
time-normalising PFN would put it. What fails here fails because of the motor layer itself, whatever the PFN
does.

Variants per rate:

* ``warp``: the scaled raster alone;
* ``warp+mean``: the same, with each motor neuron's bias current (``I_e``) set to cancel the rise of its mean
  input: each PFN neuron fires once per cycle, so a cycle shorter by ``s`` raises motor neuron i's mean input by
  ``S_i e tau_syn (1/s - 1) / period_250`` pA (``S_i``: the sum of its PFN weights);
* ``warp+mean+jitter J``: as ``warp+mean``, each PFN neuron's spikes also moved by a fixed offset drawn from
  N(0, J ms) (the residual of a PFN that time-normalises within J ms).

A pattern *survives* as in ``speed_modulation.py``: in every judged cycle (6-8) >= 95% of its neurons fire as
often as at 250 Hz (scale 1, no bias) and the mean time-normalised shift is <= 3 ms.

    python benchmarks/motor_warp.py [--dir TRAINING_DIR] [--n-targets 8] [--rates 300,400,500,600]
                                    [--jitter 0.5,1,2] [--tiny]

Without ``--dir`` it trains ``--n-targets`` random targets at 250 Hz with the recommended settings first.
Writes benchmarks/results/motor_warp.json (not with --tiny).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from common import report  # noqa: E402
from cpgjax import CPGConfig, make_params  # noqa: E402
from cpgjax.cpg.analysis import npg_period  # noqa: E402
from cpgjax.learn import targets as T  # noqa: E402
from cpgjax.learn.checkpoint import load_weights  # noqa: E402
from cpgjax.cli.train import train_run  # noqa: E402
from cpgjax.learn.presets import drawn  # noqa: E402
from cpgjax.sim.engine import Simulator  # noqa: E402
from cpgjax.sim.inputs import Inputs  # noqa: E402
from cpgjax.sim.network import Network  # noqa: E402
from cpgjax.learn.train import prepare  # noqa: E402
from cpgjax.learn.upstream import simulate_upstream  # noqa: E402
from speed_modulation import fidelity  # noqa: E402

JUDGED = (6, 7, 8)


class WarpedMotor:
    """The trained pools side by side (``W`` ``(n_pfn, sum n_motor)``), driven by one PFN raster."""

    def __init__(self, cfg: CPGConfig, W, n_motor, n_cycles: int):
        self.cfg, self.h = cfg, cfg.resolution
        self.n_motor = np.asarray(n_motor, np.int64)
        self.off = np.concatenate([[0], np.cumsum(self.n_motor)])
        self.W = np.concatenate([W[b][:, : self.n_motor[b]] for b in range(self.n_motor.size)], 1).astype(np.float64)
        self.period = npg_period(cfg, 250.0)
        self.t_sim = round((n_cycles + 1.5) * self.period * 1.1)
        self.up = simulate_upstream(cfg, self.t_sim)

    def run(self, s: float, *, mean_comp: bool = False, jitter_ms: float = 0.0, seed: int = 1):
        """Per pool, per judged cycle, per neuron: spike times (ms) from the warped cycle onset, divided by ``s``."""
        up, h, tot = self.up, self.h, int(self.off[-1])
        jit = np.random.default_rng(seed).normal(0.0, jitter_ms, up.n_pfn) if jitter_ms else np.zeros(up.n_pfn)
        t_emit = np.maximum(np.round(((up.steps + 1) * h * s + jit[up.rows]) / h), 1) * h  # on the grid
        order = np.argsort(up.rows, kind="stable")
        rows, times = up.rows[order], t_emit[order]
        bounds = np.searchsorted(rows, np.arange(up.n_pfn + 1))
        inp = Inputs()
        for r in range(up.n_pfn):
            ts = np.unique(times[bounds[r]: bounds[r + 1]])
            if ts.size:
                inp.add_spike_generator(ts, np.arange(tot), self.W[r], self.cfg.delay, h)
        i_e = np.zeros(tot)
        if mean_comp:
            i_e = -self.W.sum(0) * np.e * 2.0 * (1.0 / s - 1.0) / self.period  # motor tau_syn 2 ms (NEST default)
        empty = np.zeros(0, np.int32)
        net = Network(make_params(tot, I_e=i_e), empty, empty, np.zeros(0), empty, h, {"motor": (0, tot)})
        res = Simulator(net, inp, record_spikes="all").run(round(self.t_sim * s) + 50.0)
        on = np.round(up.onsets * s) * h  # warped cycle onsets (ms)
        out = []
        for b in range(self.n_motor.size):
            m = (res.senders >= self.off[b]) & (res.senders < self.off[b + 1])
            nn, tt = res.senders[m] - self.off[b], res.times[m]
            cycles = []
            for c in JUDGED:
                k = (tt >= on[c]) & (tt < on[c + 1])
                rel = (tt[k] - on[c]) / s
                cycles.append([rel[nn[k] == i] for i in range(int(self.n_motor[b]))])
            out.append(cycles)
        return out


def judge(ref, got) -> dict:
    rows = [fidelity(ref[b], got[b], 1.0) for b in range(len(ref))]
    return {"share_survives": float(np.mean([r >= 0.95 and s <= 3.0 for r, s in rows])),
            "neurons_same_count_worst_cycle": float(np.mean([r for r, _ in rows])),
            "mean_shift_worst_cycle_ms": float(np.mean([s for _, s in rows]))}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default=None, help="a training folder (cpgjax train --out DIR)")
    ap.add_argument("--n-targets", type=int, default=8)
    ap.add_argument("--rates", default="300,400,500,600")
    ap.add_argument("--jitter", default="0.5,1,2", help="PFN timing residuals to add (ms, comma list)")
    ap.add_argument("--tiny", action="store_true")
    a = ap.parse_args(argv)
    rates = [float(x) for x in a.rates.split(",")]
    jitters = [float(x) for x in a.jitter.split(",") if x]
    if a.dir is None:
        cfg, tc = drawn()
        n, pools = a.n_targets, (5, 250)
        if a.tiny:
            cfg = CPGConfig(phase_durations=(300.0, 300.0), pfn_size=200, pfn_indegree=100, w_drive=(200.0, 1100.0))
            tc = tc.replace(epochs=3, train_cycles=2)
            n, pools, rates, jitters = 2, (3, 6), [500.0], [1.0]
        a.dir = tempfile.mkdtemp(prefix="motorwarp-")
        p = prepare(cfg, tc, None, n_random=n, pool_sizes=pools, target_seed=7)
        train_run(cfg, tc, p.targets, a.dir, progress=not a.tiny)
    cfg, W, n_motor = load_weights(a.dir)
    tg = T.load(os.path.join(a.dir, "targets.npz"))
    wm = WarpedMotor(cfg, W, n_motor, max(JUDGED) + 1)
    ref = wm.run(1.0)
    table = {}
    for r in rates:
        s = npg_period(cfg, r) / wm.period
        row = {"scale": s, "warp": judge(ref, wm.run(s)), "warp+mean": judge(ref, wm.run(s, mean_comp=True))}
        for j in jitters:
            row[f"warp+mean+jitter {j:g}"] = judge(ref, wm.run(s, mean_comp=True, jitter_ms=j))
        table[f"{r:g}"] = row
        print(f"{r:g} Hz (s = {s:.3f}): " + ", ".join(f"{k} {v['share_survives']:.2f}" for k, v in row.items()
                                                   if k != "scale"), file=sys.stderr, flush=True)
    out = {"n_targets": tg.n_targets, "pool_sizes": [int(x) for x in n_motor], "judged_cycles": list(JUDGED),
           "period_250_ms": wm.period, "rates": table}
    return report(out, os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "motor_warp.json"),
                  write=not a.tiny)


if __name__ == "__main__":
    main()
