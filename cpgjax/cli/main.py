"""The ``cpgjax`` command.

    cpgjax demo [--out DIR] [--n-targets N] [--epochs N]       the main job: ReSuMe on random targets
    cpgjax train --targets FILE --out DIR [--config TOML] ...  (see cpgjax.cli.train)
    cpgjax eval DIR | cpgjax plot DIR
    cpgjax run [--preset default|authors|self-sustaining] [--t-sim MS] [--rate HZ] [--x64] [--out DIR]
    cpgjax preview [--gait walk|trot] [--period S] [--switch-at S --period2 S] [--spikes FILE] [--out DIR]
    cpgjax preview --cpg [--tonic HZ] [--switch-at S --tonic2 HZ] [--weights DIR|learned]   the walking CPG
    cpgjax deploy SOURCE [--port DEV | --simulate | --dry-run] [--seconds S] [--rate HZ] [--period S]
                  [--tonic HZ] [--weights FILE|DIR] [--readout shipped|learned|constructed] [--pfn-size N] [--out DIR]

``cpgjax run`` simulates a CPG (built-in defaults: the paper's 4-phase [200, 300, 200, 300] ms CPG with 8 x 25
motor neurons, 3 s at 250 Hz) and writes ``raster.png`` and ``summary.json`` into ``--out``. ``cpgjax`` alone
prints this list; ``cpgjax --version`` the version; every ``--help`` shows the defaults.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time


from ..util.outdir import out_refusal  # noqa: E402 (shared with cpgjax.cli.train)


def _run(a) -> int:
    from ..cpg import analysis
    from ..cpg.builder import CPGConfig, build_cpg
    from ..sim.engine import Simulator
    from ..sim.inputs import RateSchedule
    from ..cpg.plots import raster

    import math

    h = CPGConfig.resolution  # every preset's grid
    if not (math.isfinite(a.t_sim) and 0 < a.t_sim <= 600_000):
        print(f"cpgjax run: --t-sim must be a finite time in (0, 600000] ms (got {a.t_sim})", file=sys.stderr)
        return 2
    if abs(a.t_sim / h - round(a.t_sim / h)) > 1e-6:
        print(f"cpgjax run: --t-sim {a.t_sim} ms is not a multiple of the {h} ms grid", file=sys.stderr)
        return 2
    from ..util.values import rate_problem

    problem = rate_problem(a.tonic, "--tonic")
    if problem:
        print(f"cpgjax run: {problem}", file=sys.stderr)
        return 2
    if a.seed < 0:
        print(f"cpgjax run: --seed must be >= 0 (got {a.seed})", file=sys.stderr)
        return 2
    refusal = out_refusal(a.out, ["summary.json", "raster.png"], a.force)
    if refusal:
        print(f"cpgjax run: {refusal}", file=sys.stderr)
        return 2
    try:
        os.makedirs(a.out, exist_ok=True)
    except OSError as e:
        print(f"cpgjax run: --out {a.out!r} cannot be created ({e.strerror})", file=sys.stderr)
        return 2
    if rate_warning(a.tonic):
        print(f"cpgjax run: WARNING: {rate_warning(a.tonic)}", file=sys.stderr)
    cfg = {"authors": CPGConfig.authors, "self-sustaining": CPGConfig.self_sustaining}.get(a.preset, CPGConfig)()
    cfg = cfg.replace(seed=a.seed)
    print(f"cpgjax run: building the {cfg.n_phases}-phase CPG and simulating {a.t_sim:g} ms at {a.tonic:g} Hz "
          f"(compiles first) ...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    cpg = build_cpg(cfg)
    sim = Simulator(cpg.net, cpg.inputs(a.t_sim, tonic=RateSchedule.constant(a.tonic)), x64=a.x64)
    res = sim.run(a.t_sim, progress=True)
    wall = time.perf_counter() - t0
    summ = analysis.summary(res, cpg)
    summ.update(preset=a.preset, t_sim_ms=a.t_sim, tonic_hz=a.tonic, neurons=cpg.net.n,
                synapses=cpg.net.n_synapses, spikes=int(res.senders.size), wall_s_incl_compile=wall,
                float64=bool(a.x64))
    with open(os.path.join(a.out, "summary.json"), "w") as f:
        json.dump(summ, f, indent=2)
    raster(res, cpg, os.path.join(a.out, "raster.png"))
    print(json.dumps(summ, indent=2))
    for w in rhythm_warnings(summ, cfg):
        print(f"cpgjax run: WARNING: {w}", file=sys.stderr)
    print(f"wrote {os.path.join(a.out, 'raster.png')} and {os.path.join(a.out, 'summary.json')}")
    return 0


#: tonic rates at which the default CPG's rhythm was measured to hold (benchmarks/README.md, speed modulation:
#: no rhythm at 150 Hz; 1160 .. 640 ms periods at 200 .. 600 Hz; phases overlapping by 114 ms at 5000 Hz)
RHYTHM_RATES_HZ = (200.0, 600.0)


def rate_warning(rate: float) -> str | None:
    lo, hi = RHYTHM_RATES_HZ
    if lo <= rate <= hi:
        return None
    return (f"a tonic rate of {rate:g} Hz lies outside {lo:g}-{hi:g} Hz, where the CPG's rhythm was measured to "
            "hold: it may stop (150 Hz) or its phases overlap (5000 Hz)")


def rhythm_warnings(summ: dict, cfg) -> list:
    """What is wrong with the rhythm of a run (its :func:`cpgjax.cpg.analysis.summary`): no complete cycle, phases
    out of order, or phases that overlap by more than a chain link (a tonic rate outside the range where the
    rhythm holds does this: 150 Hz stops it, 5000 Hz makes phases overlap by ~110 ms)."""
    out, (lo, hi) = [], RHYTHM_RATES_HZ
    if summ["n_cycles"] < 1:
        out.append(f"no complete cycle at {summ.get('tonic_hz', '?')} Hz: the rhythm does not run (try {lo:g}-{hi:g} Hz)")
    else:
        if not summ["phases_in_order"]:
            out.append("the phases do not follow each other in order: the rhythm is broken")
        if summ["max_overlap_ms"] > cfg.chain_link_ms:
            out.append(f"phases overlap by {summ['max_overlap_ms']:.0f} ms (more than a chain link, "
                       f"{cfg.chain_link_ms:g} ms): at {summ.get('tonic_hz', '?')} Hz the rhythm no longer "
                       f"holds (it was measured to hold at {lo:g}-{hi:g} Hz)")
    return out


def _preview_refusal(a) -> str | None:
    """Why ``cpgjax preview`` refuses its flags ``a`` (None: they are fine); fills in the defaults that depend on
    the mode. Every flag the chosen mode would ignore is refused, naming it and the mode."""
    import math

    mode = "--cpg" if a.cpg else "--spikes" if a.spikes else None
    if mode:  # the gait flags describe the built-in gait, which these modes do not play
        given = [f for f, v in (("--gait", a.gait), ("--period", a.period), ("--period2", a.period2)) if v is not None]
        if given:
            return (f"{' and '.join(given)} set(s) the built-in gait, which {mode} does not play: drop "
                    f"{'it' if len(given) == 1 else 'them'}" + (" (use --tonic2 with --cpg)" if a.cpg else ""))
    if a.spikes and a.switch_at is not None:
        return "--switch-at with --spikes: the decoded spike file has its own timing; drop --switch-at"
    if not a.cpg:
        given = [f for f, v in (("--weights", a.weights), ("--tonic", a.tonic), ("--tonic2", a.tonic2)) if v is not None]
        if given:
            return f"{' and '.join(given)} need(s) --cpg (the walking CPG drives the model only with --cpg)"
    a.gait = a.gait or "walk"
    a.period = 1.6 if a.period is None else a.period
    a.tonic = 250.0 if a.tonic is None else a.tonic
    for name in ("seconds", "period"):
        v = getattr(a, name)
        if not (math.isfinite(v) and 0 < v <= 3600):
            return f"--{name} must be a finite time in (0, 3600] s (got {v})"
    if a.switch_at is not None and not (math.isfinite(a.switch_at) and 0 <= a.switch_at < a.seconds):
        return f"--switch-at must lie in [0, --seconds = {a.seconds}) s (got {a.switch_at})"
    if a.period2 is not None:
        if a.switch_at is None:
            return "--period2 needs --switch-at (when the period changes)"
        if not (math.isfinite(a.period2) and 0 < a.period2 <= 3600):
            return f"--period2 must be a finite time in (0, 3600] s (got {a.period2})"
    if not 1 <= a.fps <= 120:
        return f"--fps must be in [1, 120] (got {a.fps})"
    for name in ("width", "height"):
        v = getattr(a, name)
        if not 16 <= v <= 4096:
            return f"--{name} must be in [16, 4096] pixels (got {v})"
    if a.interactive and not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
        return "--interactive needs a display (none here: $DISPLAY is unset); render to files instead"
    refusal = out_refusal(a.out, [a.name + x for x in (".mp4", ".gif", ".png", "_frame.png")],
                          a.force or a.interactive)  # the interactive viewer writes no files
    if refusal:
        return refusal
    if a.cpg and a.spikes:
        return "--cpg drives the model from the walking CPG: drop --spikes"
    if a.tonic2 is not None and a.switch_at is None:
        return "--tonic2 needs --switch-at (when the tonic rate changes)"
    from ..util.values import rate_problem

    for name in ("tonic", "tonic2"):
        v = getattr(a, name)
        problem = rate_problem(v, f"--{name}") if v is not None else None
        if problem:
            return problem
    return None


def _preview(a) -> int:
    from ..robot import preview
    from ..robot.checks import load_spikes, plausible_commands

    def refuse(msg):
        print(f"cpgjax preview: {msg}", file=sys.stderr)
        return 2

    refusal = _preview_refusal(a)
    if refusal:
        return refuse(refusal)
    try:
        if a.cpg:
            from ..learn.checkpoint import CheckpointError
            from ..sim.inputs import RateSchedule
            from ..tasks import walking

            try:
                w = walking.load_walk_cpg(a.weights)
            except CheckpointError as e:
                return refuse(f"cannot load the walking CPG: {e}")
            warm = walking.WARMUP_MS
            sched = (RateSchedule.constant(a.tonic) if a.switch_at is None else
                     RateSchedule((0.0, round(warm + 1000.0 * a.switch_at, 1)),
                                  (a.tonic, 500.0 if a.tonic2 is None else a.tonic2)))
            print(f"cpgjax preview: simulating the {w.meta.get('readout', 'learned')} walking CPG "
                  f"({w.cpg_config.n_phases} phases, "
                  f"{w.cpg_config.pfn_size} PFN neurons per phase) for {a.seconds:g} s ...", file=sys.stderr)
            cmd = walking.network_walk(w.cpg_config, w.W, w.period_curve, sched, a.seconds,
                                       **walking.decoding_of(w)).commands
            cmd = plausible_commands(cmd, "the walking CPG's decoded motor spikes", need_motion=True)
        elif a.spikes:
            from ..cpg.coding import PopulationCode

            neurons, times = load_spikes(a.spikes, PopulationCode().n_neurons, 1000.0 * a.seconds)
            cmd = preview.commands_from_spikes(neurons, times, 1000.0 * a.seconds)
            cmd = plausible_commands(cmd, f"the motor spikes of {a.spikes!r} decoded", need_motion=True)
        else:
            cmd = preview.gait_commands(a.gait, a.period, a.seconds, switch_at=a.switch_at, period2_s=a.period2)
    except ValueError as e:
        return refuse(str(e))
    from ..robot.allbot import CONTROL_DT_S as dt
    if a.interactive:
        preview.interactive(cmd, dt)
        return 0
    out = preview.render(cmd, dt, a.out, name=a.name, fps=a.fps, width=a.width, height=a.height)
    print(json.dumps({"files": out["files"], "metrics": out["metrics"]}, indent=2, default=float))
    return 0


def _deploy_flags_fit_the_source(a) -> None:
    """Raise ValueError naming a flag that the chosen SOURCE would ignore."""
    from ..robot.gaits import GAITS

    kind = "gait" if a.source in GAITS else "cpg" if a.source == "cpg" else "trajectory"
    for_kind = {"--period": (a.period is not None, "gait"), "--tonic": (a.tonic is not None, "cpg"),
                "--weights": (a.weights is not None, "cpg"), "--x64": (a.x64, "cpg"),
                "--pfn-size": (a.pfn_size is not None, "cpg"), "--readout": (a.readout != "shipped", "cpg"),
                "--once": (a.once, "trajectory")}
    for flag, (given, kinds) in for_kind.items():
        if given and kind != kinds:
            raise ValueError(f"{flag} applies to {kinds} sources only; SOURCE {a.source!r} is a {kind} source: "
                             f"drop {flag}")
    if a.readout_gait is not None and a.readout != "constructed":
        raise ValueError("--readout-gait chooses the gait of the constructed readout: it needs --readout constructed")
    if a.readout != "shipped" and a.weights is not None:
        raise ValueError(f"--readout {a.readout} chooses its own PFN->motor weights: drop --weights (or drop "
                         "--readout to load them)")
    a.readout_gait = a.readout_gait or "walk"


def _deploy(a) -> int:
    from ..live import deploy
    from ..robot.serial import LinkError

    import math

    try:
        if a.seconds is not None and not (math.isfinite(a.seconds) and a.seconds > 0):
            raise ValueError(f"--seconds must be a finite time > 0 s (got {a.seconds}; leave it out to stream "
                             "until q or Ctrl-C)")
        if a.simulate and a.dry_run:
            raise ValueError("--simulate and --dry-run exclude each other (--simulate streams to the firmware "
                             "stand-in; --dry-run opens no port at all)")
        if a.port is not None and (a.dry_run or a.simulate):
            raise ValueError(f"--port {a.port!r} with {'--dry-run' if a.dry_run else '--simulate'}: that mode opens "
                             "no real port; drop one of them")
        if not (math.isfinite(a.rate) and 1 <= a.rate <= 200):
            raise ValueError(f"--rate must be a control rate in [1, 200] Hz (got {a.rate})")
        if a.period is not None and not (math.isfinite(a.period) and 0.2 <= a.period <= 60):
            raise ValueError(f"--period must be in [0.2, 60] s (got {a.period})")
        from ..util.values import rate_problem

        problem = rate_problem(a.tonic, "--tonic") if a.tonic is not None else None
        if problem:
            raise ValueError(f"{problem}; at 0 Hz the CPG has no "
                             "rhythm and the servos would get 0 degrees")
        _deploy_flags_fit_the_source(a)
        if a.pfn_size is not None and a.pfn_size < 1:
            raise ValueError(f"--pfn-size must be >= 1 PFN neuron per phase (got {a.pfn_size})")
        refusal = out_refusal(a.out, ["frames.csv", "deploy.json", "deploy.mp4"], a.force)
        if refusal:
            raise ValueError(refusal)
        if a.source == "cpg" and a.tonic is not None and rate_warning(a.tonic):
            print(f"cpgjax deploy: WARNING: {rate_warning(a.tonic)}", file=sys.stderr)
        from ..util.signals import as_interrupt, signame

        with as_interrupt():  # SIGTERM / SIGHUP stop the stream as Ctrl-C does: STOP sent, logs flushed
            try:
                src = deploy.make_source(a.source, period_s=a.period, tonic_hz=a.tonic, weights=a.weights,
                                         readout_gait=a.readout_gait, x64=a.x64, loop=not a.once,
                                         pfn_size=a.pfn_size, readout=a.readout)
                summ = deploy.deploy(src, port=a.port, simulate=a.simulate, dry_run=a.dry_run, seconds=a.seconds,
                                     rate_hz=a.rate, out_dir=a.out, keys=not a.no_keys, render=not a.no_render)
            except KeyboardInterrupt as e:  # before streaming began (building, compiling): nothing was sent
                print(f"cpgjax deploy: {signame(e)} before streaming; nothing was sent", file=sys.stderr)
                return 130
    except ValueError as e:
        print(f"cpgjax deploy: {e}", file=sys.stderr)
        return 2
    except LinkError as e:
        print(f"cpgjax deploy: {e}", file=sys.stderr)
        return 3
    print(json.dumps(summ, indent=2, default=float))
    return 0


def main(argv=None) -> int:
    from .. import __version__

    fmt = argparse.ArgumentDefaultsHelpFormatter
    ap = argparse.ArgumentParser(prog="cpgjax", description="Spiking CPGs in JAX", formatter_class=fmt)
    ap.add_argument("--version", action="version", version=f"cpgjax {__version__}")
    sub = ap.add_subparsers(dest="cmd", parser_class=lambda **kw: argparse.ArgumentParser(formatter_class=fmt, **kw))
    r = sub.add_parser("run", help="simulate a CPG and write a raster plot and a summary")
    r.add_argument("--preset", choices=["default", "authors", "self-sustaining"], default="default",
                   help="default: the paper's CPG; authors: their NEST code as it ran; self-sustaining: chain 380 pA, "
                        "the NPG runs on without the tonic input")
    r.add_argument("--t-sim", type=float, default=3000.0, help="simulated time in ms")
    r.add_argument("--tonic", "--rate", dest="tonic", type=float, default=250.0, help="tonic drive rate in Hz")
    r.add_argument("--seed", type=int, default=0, help="network seed (PFN parameters and connections)")
    r.add_argument("--x64", action="store_true", help="float64 (NEST-exact) mode")
    r.add_argument("--out", default="cpgjax-out", help="output folder")
    r.add_argument("--force", action="store_true", help="overwrite the results of an earlier run in --out")
    p = sub.add_parser("preview", help="replay a gait (or decoded motor spikes) on the ALLBOT model; MP4, GIF, figure")
    p.add_argument("--gait", choices=["walk", "creep", "trot"], default=None,
                   help="walk: the ALLBOT library's walkforward keyframes; creep, trot: phase-table gaits")
    p.add_argument("--period", type=float, default=None, help="gait period in s (default 1.6 = speedms 160)")
    p.add_argument("--switch-at", type=float, default=None, help="change the period at this time (s), mid-cycle too")
    p.add_argument("--period2", type=float, default=None, help="period after --switch-at (default half)")
    p.add_argument("--spikes", default=None, help=".npz with motor spikes 'neurons', 'times' (ms) to decode instead")
    p.add_argument("--cpg", action="store_true", help="drive the model with the shipped walking CPG: the whole "
                   "network simulated, its motor spikes decoded (--tonic sets the speed)")
    p.add_argument("--weights", default=None, help="--cpg: a walking CPG's export folder, or a preset: shipped (the "
                   "default) or learned (the ReSuMe-trained one)")
    p.add_argument("--tonic", type=float, default=None, help="--cpg: tonic drive rate in Hz (default 250)")
    p.add_argument("--tonic2", type=float, default=None, help="--cpg: rate after --switch-at (default 500)")
    p.add_argument("--seconds", type=float, default=10.0, help="length of the preview (s)")
    p.add_argument("--out", default="cpgjax-out", help="output folder")
    p.add_argument("--name", default="preview", help="base name of the files")
    p.add_argument("--force", action="store_true", help="overwrite an earlier preview of this --name in --out")
    p.add_argument("--fps", type=int, default=25, help="video frames per second")
    p.add_argument("--width", type=int, default=480, help="video width (pixels)")
    p.add_argument("--height", type=int, default=360, help="video height (pixels)")
    p.add_argument("--interactive", action="store_true", help="mujoco.viewer window (needs a display)")
    d = sub.add_parser("deploy", help="stream a gait, a trajectory or a live CPG to the ALLBOT over serial")
    d.add_argument("source", help="walk | creep | trot | cpg | a trajectory file (.npz with commands, control_dt; "
                                  "or .csv with t_s and 8 servo columns)")
    d.add_argument("--port", default=None, help="serial device (default: find the Arduino Mega by its USB id)")
    d.add_argument("--simulate", action="store_true",
                   help="deploy to the firmware stand-in on a pty and replay what it received on the MuJoCo model")
    d.add_argument("--dry-run", action="store_true", help="no port: encode and log the frames only")
    d.add_argument("--seconds", type=float, default=None, help="stream this long (default: until q or Ctrl-C)")
    d.add_argument("--rate", type=float, default=50.0, help="control rate in Hz")
    d.add_argument("--period", type=float, default=None, help="gait period in s (gait sources; default 1.6)")
    d.add_argument("--tonic", type=float, default=None, help="tonic drive rate in Hz (cpg source; default 250)")
    d.add_argument("--weights", default=None, help="cpg source: a walking CPG's export folder or preset (shipped, "
                   "learned; default: the shipped one), or an .npz with 'motor_weights' (n_pfn, n_motor) for the "
                   "default live CPG")
    d.add_argument("--readout", default="shipped", choices=["shipped", "learned", "constructed"],
                   help="cpg source without --weights: the shipped walking CPG, the learned one (ReSuMe, trained at "
                        "250 and 500 Hz), or a readout constructed now for the default live CPG that plays "
                        "--readout-gait")
    d.add_argument("--readout-gait", default=None, choices=["walk", "creep", "trot"],
                   help="the gait the constructed readout plays")
    d.add_argument("--x64", action="store_true", help="cpg source: float64 engine")
    d.add_argument("--pfn-size", type=int, default=None, help="cpg source, constructed readout or --weights .npz: PFN "
                   "neurons per phase (default 150, the paper's lower end)")
    d.add_argument("--once", action="store_true", help="trajectory source: play once instead of looping")
    d.add_argument("--no-keys", action="store_true", help="do not read +/-/q from the terminal")
    d.add_argument("--no-render", action="store_true", help="--simulate: metrics only, no video")
    d.add_argument("--out", default="cpgjax-out", help="output folder: frames.csv, deploy.json (and previews)")
    d.add_argument("--force", action="store_true", help="overwrite the logs of an earlier deploy in --out")
    from . import train as cli_train

    cli_train.add_parsers(sub)
    a = ap.parse_args(argv)
    rc = cli_train.dispatch(a)
    if rc is not None:
        return rc
    if a.cmd == "deploy":
        return _deploy(a)
    if a.cmd is None:  # no subcommand: say what there is
        ap.print_help()
        return 0
    return _preview(a) if a.cmd == "preview" else _run(a)


if __name__ == "__main__":
    sys.exit(main())
