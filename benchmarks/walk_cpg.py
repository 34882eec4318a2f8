"""Make the walking CPGs shipped with cpgjax: the constructed one (the default, ``--shipped``) and the learned one.

    python benchmarks/walk_cpg.py --shipped       # assets/walk_cpg/: the readout constructed to hold at every rate
    python benchmarks/walk_cpg.py                 # assets/walk_cpg_learned/ and benchmarks/results/walk_cpg.json
    python benchmarks/walk_cpg.py --tiny          # a few epochs, small PFN, into a temporary folder (the tests)

``--shipped`` is ``--readout constructed`` with the flags in ``SHIPPED_FLAGS``: the symmetric CPG (phases 2-3
play phases 0-1's PFN again, each right leg's motor neuron gets its left partner's synapses half a cycle on), the
cycle in whole coding windows, each phase's time normalised apart, 500 PFN neurons per phase (the default;
``--pfn-size`` after ``--shipped`` changes it), the counts by the leaky error diffusion (``--quantizer leaky``),
each desired spike aimed at its coding window (the PFN neuron whose motor spike stays deepest inside it at every
calibration rate). No epoch is run; it takes a minute or two.

The learned one (the library walk, learned by ReSuMe), two stages: 4 encodings of the walk trained side by side
at 250 Hz (the best decoding one kept), then that one's weights trained on at 250 and 500 Hz in alternation (the
targets time-normalised), which makes the pattern hold at both rates (from scratch at both rates it held at
neither), and only at those.

Seeded end to end (the network instance, the encodings, the trainer): a rerun writes the same weights. The
walking figures of the result: ``benchmarks/gait.py --walk-cpg learned`` (objects cpg_250, cpg_500, cpg_switch).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time


from common import report

from cpgjax.learn.checkpoint import config_to_dict, export_weights
from cpgjax.cpg.coding import QUANTIZERS
from cpgjax.tasks import walking

HERE = os.path.dirname(os.path.abspath(__file__))

#: --shipped: the constructed design shipped as assets/walk_cpg (network seed 0); walk_symmetry.py's
#: ``mirrored_window_leaky`` judges it on three networks (``mirrored_window``: the full error diffusion)
SHIPPED_FLAGS = ("--readout", "constructed", "--mirror", "--mirror-halves", "--whole-windows", "--normalise", "phase",
                 "--aim", "window", "--quantizer", "leaky")


def _portable(args) -> list:
    """The command line as recorded in the export: paths relative to the checkout, never a machine's own."""
    root = os.path.abspath(os.path.join(HERE, ".."))
    return [os.path.relpath(x, root) if os.path.isabs(x) and x.startswith(root) else
            ("<outside the checkout>" if os.path.isabs(x) else x) for x in args]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--shipped", action="store_true", help="the shipped walking CPG's design (SHIPPED_FLAGS; "
                    "further flags after it still apply), written to assets/walk_cpg unless --out says otherwise")
    ap.add_argument("--epochs", type=int, default=600)
    ap.add_argument("--encodings", type=int, default=4)
    ap.add_argument("--rates", default="250", help="tonic rates trained on (Hz, comma separated)")
    ap.add_argument("--finetune-rates", default="250,500", help="then continue from the chosen weights at these "
                    "rates (Hz; empty: no second stage)")
    ap.add_argument("--finetune-epochs", type=int, default=800)
    ap.add_argument("--finetune-lr", type=float, default=0.25)
    ap.add_argument("--finetune-lr-decay", type=float, default=400.0,
                    help="stage 2's learning rate e-folds every this many epochs (0: constant)")
    ap.add_argument("--margin-ms", type=float, default=walking.MARGIN_MS)
    ap.add_argument("--placement", default="random", choices=("random", "even"))
    ap.add_argument("--quantizer", default="diffuse", choices=QUANTIZERS,
                    help="how a window's angle becomes a count (cpgjax.cpg.coding)")
    ap.add_argument("--readout", default="learned", choices=("learned", "constructed"),
                    help="learned: ReSuMe (the stages above); constructed: no training, one strong synapse per desired "
                    "spike from a PFN neuron chosen for its timing across the calibration rates, on the network with "
                    "the tonic input reaching the PFN (cpgjax.tasks.walking.construct_walk)")
    ap.add_argument("--calibrate", default=",".join(f"{r:g}" for r in walking.CALIBRATE_HZ),
                    help="--readout constructed: the calibration rates (Hz, comma separated)")
    ap.add_argument("--tune-latency", action="store_true", help="--readout constructed: each synapse's weight "
                    "sets its motor spike's latency (the PFN neuron chosen by its timing across rates alone)")
    ap.add_argument("--residual-weight", type=float, default=0.75,
                    help="--readout constructed: the weight of a PFN neuron's timing residual across rates")
    ap.add_argument("--pfn-size", type=int, default=500, help="--readout constructed: PFN neurons per phase")
    ap.add_argument("--normalise", default="cycle", choices=("cycle", "phase"),
                    help="--readout constructed: compare the rates' timing over the whole cycle (decoded by the "
                    "cycle decoder) or each phase apart (decoded by the phase decoder)")
    ap.add_argument("--whole-windows", action="store_true", help="--readout constructed: encode the cycle in a whole "
                    "number of equal windows (the nearest to 20 ms each at 250 Hz), none of the gait left out")
    ap.add_argument("--mirror", action="store_true", help="--readout constructed: the right legs' counts are the left "
                    "partners' half a cycle on (the gait's own symmetry)")
    ap.add_argument("--mirror-halves", action="store_true", help="--readout constructed: phases 2 and 3 play phases "
                    "0 and 1's PFN again (CPGConfig(mirror_halves=True)); with --mirror each right leg's neuron gets "
                    "its left partner's synapses from the PFN half a cycle on")
    ap.add_argument("--motor-timing", action="store_true", help="--readout constructed: judge each PFN neuron across "
                    "rates by the motor spike it would cause (its arrival plus the synapse's latency, which does not "
                    "shrink with the cycle) instead of its arrival")
    ap.add_argument("--neurons-per-joint", type=int, default=25, help="--readout constructed: motor neurons per joint "
                    "(the paper: 25; a joint's angle is its count of spikes in a window over this many neurons)")
    ap.add_argument("--group", type=int, default=1, help="--readout constructed: PFN neurons per desired spike, each "
                    "1/group of the one-synapse weight, chosen so that their timing moves across rates cancel")
    ap.add_argument("--aim", default="time", choices=("time", "window"), help="--readout constructed: aim each "
                    "desired spike at its time, or only at its coding window (the PFN neuron that stays deepest "
                    "inside it at every rate)")
    ap.add_argument("--cycles", default="2-7", help="--readout constructed: the cycles the PFN's timing is read in, "
                    "FIRST-LAST (0: the first)")
    ap.add_argument("--seed", type=int, default=0, help="--readout constructed: the network's seed (CPGConfig.seed)")
    ap.add_argument("--tonic-jitter", type=float, default=0.0, help="--readout constructed: the tonic train's interval "
                    "jitter (a share of its period; CPGConfig(tonic_jitter=...)); 0: clock-regular, as the paper")
    ap.add_argument("--out", default=None, help="export folder (default: assets/walk_cpg for a constructed readout, "
                    "assets/walk_cpg_learned for the learned one)")
    ap.add_argument("--results", default=None, help="the results file (default: results/walk_cpg.json for the "
                    "learned readout, results/walk_cpg_shipped.json for a constructed one into assets/walk_cpg, else "
                    "walk_cpg.json beside the export)")
    argv = sys.argv[1:] if argv is None else list(argv)
    a = ap.parse_args(list(SHIPPED_FLAGS) + argv if "--shipped" in argv else argv)
    rates = tuple(float(x) for x in a.rates.split(","))
    if a.readout == "constructed":
        if a.results is None:
            a.results = (os.path.join(a.out, "walk_cpg.json") if a.out else
                         os.path.join(HERE, "results", "walk_cpg_shipped.json"))
        return _constructed(a, argv)
    a.results = a.results or os.path.join(HERE, "results", "walk_cpg.json")
    if a.tiny:
        cfg = walking.walk_cpg_config(pfn_size=60, w_drive=(200.0, 1100.0))
        tc = walking.train_config(epochs=3, train_cycles=1, skip_cycles=1, tonic_hz=rates)
        out = a.out or tempfile.mkdtemp(prefix="walk-cpg-")
        encodings = 2
    else:
        cfg = walking.walk_cpg_config(pfn_size=500, w_drive=(200.0, 1100.0))
        tc = walking.train_config(epochs=a.epochs, tonic_hz=rates)
        out = a.out or os.path.join(HERE, "..", "assets", "walk_cpg_learned")
        encodings = a.encodings
    t0 = time.perf_counter()
    tr = walking.train_walk(cfg, tc, encodings=encodings, margin_ms=a.margin_ms, placement=a.placement,
                            quantizer=a.quantizer, progress=not a.tiny)
    W, hist2 = tr.W, {}
    ft_rates = tuple(float(x) for x in a.finetune_rates.split(",") if x.strip())
    if ft_rates:
        tc2 = tc.replace(tonic_hz=ft_rates, learning_rate=a.finetune_lr,
                         lr_decay_epochs=a.finetune_lr_decay or None, epochs=2 if a.tiny else a.finetune_epochs)
        W, hist2 = walking.finetune_walk(cfg, tc2, tr.W, tr.best, margin_ms=a.margin_ms, placement=a.placement,
                                         quantizer=a.quantizer, progress=not a.tiny)
    wall = time.perf_counter() - t0
    curve = walking.period_curve(cfg, walking.CURVE_RATES_HZ if not a.tiny else (250.0, 500.0))
    hist = tr.history.get("decoded_rmse_deg", [])
    extra = {"period_curve_ms": {str(k): v for k, v in curve.items()}, "gait": "walk", "decoder": "sliding",
             "encoding_seed": tr.best, "margin_ms": a.margin_ms, "placement": a.placement,
             "quantizer": a.quantizer,
             "train_config": config_to_dict(tc), "cycle_ms": tr.cycle_ms,
             "finetune_rates_hz": list(ft_rates), "finetune_train_config": config_to_dict(tc2) if ft_rates else None,
             "decoded_rmse_deg_final": float(tr.final_rmse_deg[tr.best]),
             "made_by": " ".join(["python benchmarks/walk_cpg.py"] + _portable(argv))}
    os.makedirs(out, exist_ok=True)
    export_weights(out, cfg, W[None], [cfg.n_motor], extra=extra)
    res = {"export": _portable([os.path.abspath(out)])[0] if not a.tiny else out, "cycle_ms": tr.cycle_ms, "encodings": encodings,
           "chosen_encoding": tr.best, "decoded_rmse_deg_final_per_encoding": tr.final_rmse_deg.tolist(),
           "train_wall_s": wall, "epochs_run": len(hist), "period_curve_ms": extra["period_curve_ms"],
           "per_epoch": {k: tr.history[k] for k in ("decoded_rmse_deg", "share_neurons_right", "missed", "extra")
                         if k in tr.history},
           "per_epoch_joint_rmse_deg_every_50": tr.history.get("decoded_rmse_deg_joint", [])[::50],
           "finetune_per_epoch": {k: hist2[k] for k in ("decoded_rmse_deg", "share_neurons_right", "missed", "extra")
                                  if k in hist2}}
    return report(res, a.results, write=not a.tiny)


def _constructed(a, argv):
    """--readout constructed: the walking CPG with the tonic input reaching the PFN (w_tonic_pfn = 100 pA) and a
    constructed readout; no epoch is run."""
    try:
        cal = tuple(float(x) for x in a.calibrate.split(",") if x.strip())
    except ValueError:
        raise SystemExit(f"--calibrate {a.calibrate!r}: expected tonic rates in Hz, comma separated") from None
    try:
        lo, hi = (int(x) for x in a.cycles.split("-"))
        if not 0 <= lo <= hi:
            raise ValueError
    except ValueError:
        raise SystemExit(f"--cycles {a.cycles!r}: expected FIRST-LAST, cycle indices 0 <= FIRST <= LAST (0: the "
                         "first)") from None
    if a.tiny:
        cfg = walking.walk_cpg_config(pfn_size=60, w_drive=(200.0, 1100.0), w_tonic_pfn=100.0,
                                      mirror_halves=a.mirror_halves, tonic_jitter=a.tonic_jitter, seed=a.seed,
                                      neurons_per_joint=a.neurons_per_joint)
        out, cycles, cal, curve_rates = a.out or tempfile.mkdtemp(prefix="walk-cpg-"), range(1, 3), cal[:1], (250.0, 500.0)
    else:
        cfg = walking.walk_cpg_config(pfn_size=a.pfn_size, w_drive=(200.0, 1100.0), w_tonic_pfn=100.0,
                                      mirror_halves=a.mirror_halves, tonic_jitter=a.tonic_jitter, seed=a.seed,
                                      neurons_per_joint=a.neurons_per_joint)
        out, cycles, curve_rates = a.out or os.path.join(HERE, "..", "assets", "walk_cpg"), range(lo, hi + 1), walking.CURVE_RATES_HZ
    t0 = time.perf_counter()
    try:
        W, gt, info = walking.construct_walk(cfg, calibrate_hz=cal, cycles=cycles, margin_ms=a.margin_ms,
                                             quantizer=a.quantizer, residual_weight=a.residual_weight,
                                             tune_latency=a.tune_latency, normalise=a.normalise,
                                             windows_per_cycle="whole" if a.whole_windows else None,
                                             mirror=a.mirror, motor_timing=a.motor_timing, group=a.group,
                                             aim=a.aim)
    except ValueError as e:  # a readout the PFN cannot play (too few candidates for --group, say), or bad flags
        raise SystemExit(f"walk_cpg.py --readout constructed: {e}") from None
    wall = time.perf_counter() - t0
    curve = walking.period_curve(cfg, curve_rates)
    extra = {"period_curve_ms": {str(k): v for k, v in curve.items()}, "gait": "walk", "readout": "constructed",
             "decoder": a.normalise, **({"windows_per_cycle": info["windows_per_cycle"]} if a.whole_windows else {}),
             "mirror": a.mirror,
             "construction": info, "encoding_seed": 0, "margin_ms": a.margin_ms, "placement": "random",
             "quantizer": a.quantizer, "cycle_ms": gt.cycle_ms,
             "made_by": " ".join(["python benchmarks/walk_cpg.py"] + _portable(argv))}
    os.makedirs(out, exist_ok=True)
    export_weights(out, cfg, W[None], [cfg.n_motor], extra=extra)
    res = {"export": _portable([os.path.abspath(out)])[0] if not a.tiny else out, "readout": "constructed",
           "cycle_ms": gt.cycle_ms, "construct_wall_s": wall, "construction": info,
           "period_curve_ms": extra["period_curve_ms"]}
    return report(res, a.results, write=not a.tiny)


if __name__ == "__main__":
    main()
