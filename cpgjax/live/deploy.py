"""``cpgjax deploy``: stream an angle source to the ALLBOT (or to the firmware stand-in with ``simulate``).

SOURCE is a gait name (``walk``, ``creep``, ``trot``), a trajectory file (``.npz``/``.csv``, see
:func:`cpgjax.live.sources.load_trajectory`) or ``cpg`` (a CPG simulated live). The ``cpg`` source runs the
shipped walking CPG (:func:`cpgjax.tasks.walking.load_walk_cpg`; ``readout="learned"``: the ReSuMe-trained
preset) unless ``weights`` names another export folder or preset, or an ``.npz`` with ``motor_weights`` for the
default live CPG, or ``readout="constructed"`` asks for a readout built now for the default live CPG to play
``readout_gait``.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from ..cpg.coding import SMOOTHING_WINDOWS
from ..robot import allbot, gaits
from ..robot.serial import Driver, KeyReader
from .sources import CPGSource, GaitSource, TrajectorySource, gait_readout_weights


#: PFN neurons per phase of the live CPG unless --pfn-size says otherwise: the low end of the paper's 150-500.
#: Its real-time factor on this project's 2-core CPU, and at 250 and 500 per phase, is in benchmarks/README.md
#: (``deploy.py``); below 3x the 50 Hz stream has too little headroom and ``make_source`` warns.
LIVE_PFN_SIZE = 150


def make_source(spec: str, *, period_s: float | None = None, tonic_hz: float | None = None, weights=None,
                readout_gait: str = "walk", x64: bool = False, smoothing: float | None = SMOOTHING_WINDOWS,
                loop: bool = True, warmup_ms: float = 1200.0, pfn_size: int | None = None, out="stderr",
                readout: str = "shipped"):
    """The angle source named by ``spec`` (see the module docstring), ready to stream. ``smoothing``: the
    live CPG's angle smoothing time constant in coding windows (1/ln 2: each new window weighs 0.5). ``out``:
    where progress goes ("stderr": ``sys.stderr`` at the time of the call; None: silent)."""
    out = sys.stderr if out == "stderr" else out  # resolved per call (a test's captured stderr, a redirect)
    if spec in gaits.GAITS:
        return GaitSource(spec, 1.6 if period_s is None else period_s)
    if spec == "cpg":
        from .. import CPGConfig, build_cpg

        from ..util.values import rate_problem

        problem = rate_problem(tonic_hz, "tonic_hz") if tonic_hz is not None else None
        if problem:
            raise ValueError(problem)
        if pfn_size is not None and not (isinstance(pfn_size, (int, np.integer)) and pfn_size >= 1):
            raise ValueError(f"pfn_size {pfn_size!r}: expected an integer >= 1 PFN neuron per phase")
        if readout not in ("shipped", "learned", "constructed"):
            raise ValueError(f"readout {readout!r}: expected 'shipped', 'learned' or 'constructed'")
        if readout != "shipped" and weights:
            raise ValueError(f"readout {readout!r} chooses its own PFN->motor weights; weights {weights!r} would "
                             "be ignored: pass one or the other")
        from ..tasks.walking import WALK_CPG_PRESETS

        curve, decoding = None, {"decoder": "sliding", "window_scale": 1.0}
        weights = weights or (readout if readout != "constructed" else None)
        if weights and (os.path.isdir(weights) or weights in WALK_CPG_PRESETS):
            from ..learn.checkpoint import CheckpointError
            from ..tasks.walking import decoding_of, load_walk_cpg, walk_cpg_dir

            if pfn_size is not None:
                raise ValueError(f"--pfn-size {pfn_size}: an export's weights belong to their own CPG (its PFN size "
                                 "is fixed); drop --pfn-size, or use --readout constructed")
            try:
                where = walk_cpg_dir(weights)
                w = load_walk_cpg(weights)
                decoding = decoding_of(w)  # the decoder it was judged with
            except CheckpointError as e:
                raise ValueError(f"cannot load the walking CPG {where!r}: {e}") from None
            cfg, W, curve = w.cpg_config, np.asarray(w.W, np.float64), w.period_curve
            if decoding["decoder"] != "sliding":
                smoothing = None  # the line through the windows' angles is the command, as the CPG was judged
            if out:
                print(f"cpgjax deploy: {w.meta.get('readout', 'learned')} walking CPG from {where} "
                      f"({cfg.n_phases} phases, {cfg.pfn_size} PFN neurons per phase; {decoding['decoder']} decoder)",
                      file=out, flush=True)
        else:
            cfg = CPGConfig(pfn_size=LIVE_PFN_SIZE if pfn_size is None else int(pfn_size))
            if weights:
                try:
                    with np.load(weights) as z:
                        W = np.asarray(z["motor_weights"], np.float64)
                except (OSError, KeyError, ValueError) as e:
                    raise ValueError(f"cannot read PFN->motor weights from {weights!r} (an export folder, or an "
                                     f".npz with array 'motor_weights' of shape (n_pfn, n_motor)): {e}") from None
            else:
                if out:
                    print(f"cpgjax deploy: constructing PFN->motor weights that play the {readout_gait!r} gait "
                          "once per CPG cycle (not learned: --readout constructed) ...", file=out, flush=True)
                W, _ = gait_readout_weights(build_cpg(cfg), readout_gait)
        src = CPGSource(build_cpg(cfg, motor_weights=W), tonic_hz=tonic_hz, x64=x64, smoothing=smoothing,
                        period_curve=curve, **decoding)
        if out:
            print(f"cpgjax deploy: compiling and warming the live CPG up ({warmup_ms:.0f} ms simulated) ...",
                  file=out, flush=True)
        src.warm_up(warmup_ms)
        src.compute_s = src.sim_ms = 0.0
        src.warm_up(200.0)
        if src.motor_spikes == 0:
            src.close()
            raise ValueError(f"the live CPG made no motor spike in its {warmup_ms + 200:.0f} ms warm-up (tonic "
                             f"{src.tonic_hz:g} Hz): it would stream 0 degrees to every servo; refusing")
        if out:
            print(f"cpgjax deploy: live CPG ({src.cpg.net.n} neurons) runs at {src.rtf:.1f}x real time here",
                  file=out, flush=True)
            if src.rtf < 3.0:
                print("cpgjax deploy: WARNING: less than 3x headroom: the 50 Hz schedule may slip; a smaller "
                      f"PFN (--pfn-size, now {cfg.pfn_size}) or a faster machine helps", file=out, flush=True)
        return src
    if os.path.splitext(spec)[1] in (".npz", ".csv"):
        return TrajectorySource(spec, loop=loop)
    raise ValueError(f"deploy SOURCE {spec!r}: expected a gait ({', '.join(gaits.GAITS)}), 'cpg', or a "
                     "trajectory file (.npz or .csv)")


def deploy(source, *, port: str | None = None, simulate: bool = False, dry_run: bool = False,
           seconds: float | None = None, rate_hz: float = 50.0, out_dir: str = "cpgjax-out", keys: bool = True,
           render: bool = True, silence_s: float = 0.4, reconnect_s: float = 10.0, out="stderr") -> dict:
    """Stream ``source`` and return a summary (stream figures; with ``simulate``, the MuJoCo metrics of what
    the robot would have done, and rendered preview files). Writes ``frames.csv`` and ``deploy.json``."""
    out = sys.stderr if out == "stderr" else out  # resolved per call (a test's captured stderr, a redirect)
    os.makedirs(out_dir, exist_ok=True)
    emu = None
    if simulate:
        from ..robot.emulator import Emulator

        emu = Emulator().start()
        port = emu.port
        if out:
            print(f"cpgjax deploy: simulated board (firmware stand-in) on {port}", file=out, flush=True)
    log = os.path.join(out_dir, "frames.csv")
    summary: dict = {}
    kr = KeyReader() if keys and not simulate else None
    try:
        with Driver(port, rate_hz=rate_hz, dry_run=dry_run, log=log, silence_s=silence_s,
                    reconnect_s=reconnect_s, out=out) as drv:
            if kr is not None and kr.active and out:
                print("cpgjax deploy: keys: + faster, - slower, q stop", file=out, flush=True)
            if isinstance(source, CPGSource):
                source.compute_s = source.sim_ms = 0.0  # the real-time factor while streaming
            summary["stream"] = drv.stream(source, seconds, keys=kr).summary()
            summary["hello"] = None if drv.hello is None else {
                "firmware": list(drv.hello.firmware), "protocol": drv.hello.protocol,
                "watchdog_ms": drv.hello.watchdog_ms, "slew_deg_s": drv.hello.slew_deg_s}
    finally:
        if kr is not None:
            kr.close()
        if hasattr(source, "close"):
            source.close()
        if emu is not None:
            time.sleep(0.1)
            emu.close()
    summary["source"] = source.describe()
    if isinstance(source, CPGSource):
        summary["real_time_factor"] = source.rtf
    summary["frame_log"] = log
    if emu is not None and emu.history:
        from ..robot import preview

        cmd = np.array([a for _, a in emu.history])  # the stand-in's servo frames: already slew-limited
        if render:
            r = preview.render(cmd, allbot.CONTROL_DT_S, out_dir, name="deploy", progress=bool(out), rate_limit=False)
            summary["files"], summary["metrics"] = r["files"], r["metrics"]
        else:
            from ..robot.sim import metrics, replay

            summary["metrics"] = metrics(replay(cmd, allbot.CONTROL_DT_S, rate_limit=False))
    with open(os.path.join(out_dir, "deploy.json"), "w") as f:
        json.dump(summary, f, indent=2, default=float)
    return summary
