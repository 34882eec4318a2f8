"""``cpgjax train | eval | plot | demo``: the trainer's command line (see :mod:`cpgjax.cli.main`).

    cpgjax train --targets FILE --out DIR [--config FILE.toml] [--epochs N] [--resume] [...]
    cpgjax eval DIR [--cycles A-B] [--tonic HZ]
    cpgjax plot DIR
    cpgjax demo [--out DIR] [--n-targets N] [--epochs N]

A TOML config has the tables ``[cpg]`` (:class:`~cpgjax.cpg.builder.CPGConfig` fields), ``[train]``
(:class:`~cpgjax.learn.train.TrainConfig` fields) and ``[rule]`` (:class:`~cpgjax.learn.resume.ReSuMe` fields); flags
override it. A training folder holds ``weights.npz`` + ``cpg_config.json`` (the export), ``targets.npz``,
``train.json`` (settings, history, timing), ``checkpoints/`` and, after ``eval``, ``eval.json``.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np


class UsageError(ValueError):
    pass


def use_all_cores() -> None:
    """One XLA host device per core (at most 8), so that the batch axis is sharded over the CPU's cores
    (measured: 4.4x faster stepping on 2 cores than one device). Nothing is set once JAX has started (a
    ``cpgjax.cli.main.main`` called in a running program, as the tests do, leaves the environment alone)."""
    try:  # once JAX has started the flag changes nothing here, and would only leak into child processes
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            return
    except (ImportError, AttributeError):  # pragma: no cover - another JAX layout: set it as before
        pass
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = max(1, min(os.cpu_count() or 1, 8))
        os.environ["XLA_FLAGS"] = (flags + f" --xla_force_host_platform_device_count={n}").strip()


def _parse_cycles(s: str):
    try:
        if "-" in s:
            a, b = s.split("-", 1)
            out = list(range(int(a), int(b) + 1))
        else:
            out = [int(x) for x in s.split(",")]
    except ValueError:
        raise UsageError(f"--cycles {s!r}: expected A-B or a comma list of cycle indices") from None
    if not out or min(out) < 0:
        raise UsageError(f"--cycles {s!r}: expected cycle indices >= 0")
    return out


from ..learn.presets import JUDGED, recommended  # noqa: E402,F401 (the command line's defaults)


def _load_config(path: str | None):
    from ..learn.config_io import CheckpointError, cpg_config_from_dict
    from ..learn.train import train_config_from_dict

    cfg, tc = recommended()
    if not path:
        return cfg, tc
    import tomllib

    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except OSError as e:
        raise UsageError(f"--config {path}: cannot be read ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"--config {path}: not valid TOML ({e})") from None
    unknown = set(raw) - {"cpg", "train", "rule"}
    if unknown:
        raise UsageError(f"--config {path}: unknown table(s) {sorted(unknown)}; expected [cpg], [train], [rule]")
    try:
        from ..learn.checkpoint import config_to_dict

        c = config_to_dict(cfg)
        for k, v in raw.get("cpg", {}).items():
            if k not in c:
                raise UsageError(f"--config {path}: [cpg] has no field {k!r}")
            c[k] = v
        cfg = cpg_config_from_dict(c, where=f"{path} [cpg]")
        t = config_to_dict(tc)
        for k, v in raw.get("train", {}).items():
            if k not in t or k == "rule":
                raise UsageError(f"--config {path}: [train] has no field {k!r}")
            t[k] = v
        for k, v in raw.get("rule", {}).items():
            if k not in t["rule"]:
                raise UsageError(f"--config {path}: [rule] has no field {k!r}")
            t["rule"][k] = v
        tc = train_config_from_dict(t, where=f"{path} [train]/[rule]")
    except CheckpointError as e:
        raise UsageError(str(e)) from None
    return cfg, tc


def _table(rows: list, cols: list) -> str:
    w = [max(len(c), *(len(str(r.get(c, ""))) for r in rows)) for c in cols]
    line = lambda vals: "  ".join(str(v).rjust(n) for v, n in zip(vals, w))  # noqa: E731
    return "\n".join([line(cols), line(["-" * n for n in w])] + [line([r.get(c, "") for c in cols]) for r in rows])


def _fmt(x, nd=2):
    return "-" if x is None else (f"{x:.{nd}f}" if isinstance(x, float) else str(x))


def train_run(cfg, tc, targets, out: str, *, resume: bool = False, checkpoint_every: int = 10, progress: bool = True,
              upstreams=None, instance_seeds=None, construct=None, tune: bool = True):
    """Train, export the weights and write ``train.json``; returns (FitResult, problem). ``instance_seeds``:
    one network seed per target (:func:`cpgjax.learn.train.prepare`), None for one shared instance.
    ``construct``: calibration rates (Hz): every target starts at a tuned constructed readout
    (``TrainConfig(start="constructed", construct_hz=construct)``, :func:`cpgjax.learn.readout.constructed_start`)
    and the rule then tunes only its synapses for the config's epochs; ``tune=False`` keeps the starting weights
    as they are (no epoch runs)."""
    from ..learn import targets as T
    from ..learn.checkpoint import export_weights
    from ..learn.train import fit, prepare

    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    if construct is not None:
        tc = tc.replace(start="constructed", construct_hz=tuple(float(r) for r in construct))
    problem = prepare(cfg, tc, targets, upstreams=upstreams, instance_seeds=instance_seeds)
    built, tc = problem.construction, problem.train_config
    t1 = time.perf_counter()
    T.save(os.path.join(out, "targets.npz"), problem.targets)
    stop_after = int(os.environ["CPGJAX_TEST_STOP_AFTER"]) if os.environ.get("CPGJAX_TEST_STOP_AFTER") else None
    if tune:
        res = fit(problem, out_dir=out, checkpoint_every=checkpoint_every, resume=resume, progress=progress,
                  stop_after=stop_after)
    else:
        from ..learn.train import FitResult, Trainer

        res = FitResult(Trainer(problem), False, None)  # epoch 0: the constructed weights
    t2 = time.perf_counter()
    tr = res.trainer
    from ..learn.checkpoint import config_to_dict

    export_weights(out, cfg, tr.weights(), problem.targets.n_motor, instance_seeds=problem.instance_seeds)
    info = {"train_config": config_to_dict(tc), "n_targets": problem.targets.n_targets,
            "epochs_run": tr.state.epoch, "interrupted": res.interrupted, "resumed_from": res.resumed_from,
            "stopped_epoch": tr.stopped_epochs().tolist(), "upstream_s": t1 - t0, "train_s": t2 - t1,
            "cycle_ms": problem.cycle_ms, "history": tr.state.history, "construction": built}
    with open(os.path.join(out, "train.json"), "w") as f:
        json.dump(info, f)
    return res, problem


def _run_bar():
    """A tqdm bar over evaluate's full-network runs: ``progress(i, n)`` after run i of n."""
    from tqdm.auto import tqdm

    bar = {}

    def update(i, n):
        if "b" not in bar:
            bar["b"] = tqdm(total=n, desc="full-network runs", unit="run")
        bar["b"].update(i - bar["b"].n)
        if i == n:
            bar["b"].close()
    return update


def eval_run(out: str, *, cycles=JUDGED, tonic_hz: float = 250.0, progress: bool = True) -> dict:
    """Re-simulate the full network with the export in ``out``; writes ``eval.json`` and ``eval_spikes.npz``."""
    from ..learn import targets as T
    from ..learn.checkpoint import load_export
    from ..learn.evaluate import evaluate

    e = load_export(out)
    cfg, W, n_motor, seeds = e.cpg_config, e.W, e.n_motor, e.instance_seed
    tg = T.load(os.path.join(out, "targets.npz"))
    if not np.array_equal(tg.n_motor, n_motor):
        raise UsageError(f"{out}: targets.npz and weights.npz disagree on the pool sizes")
    x64 = False
    tj = os.path.join(out, "train.json")
    if os.path.exists(tj):
        x64 = bool(json.load(open(tj)).get("train_config", {}).get("x64", False))
    t0 = time.perf_counter()
    ev = evaluate(cfg, tg, W, cycles=cycles, tonic_hz=tonic_hz, x64=x64, instance_seeds=seeds,
                  progress=_run_bar() if progress else None)
    s = ev.summary()
    per_target = []
    for b, row in enumerate(ev.errors):
        sh = np.concatenate([e.shifts for e in row])
        per_target.append({"target": b, "n_motor": int(n_motor[b]), "instance_seed": int(seeds[b]),
                           "learned": bool(ev.learned[b]),
                           "mean_shift_ms": float(sh.mean()) if sh.size else None,
                           "share_right": float(np.mean([e.right / e.n_neurons for e in row]))})
    s.update(tonic_hz=tonic_hz, eval_s=time.perf_counter() - t0, per_target=per_target)
    with open(os.path.join(out, "eval.json"), "w") as f:
        json.dump(s, f, indent=1)
    np.savez(os.path.join(out, "eval_spikes.npz"), onsets_ms=ev.onsets_ms,
             **{f"onsets_{b}": ev.target_onsets[b] for b in range(len(ev.spikes))},
             **{f"neurons_{b}": ev.spikes[b][0] for b in range(len(ev.spikes))},
             **{f"times_{b}": ev.spikes[b][1] for b in range(len(ev.spikes))})
    return s


def plot_run(out: str, *, n_show: int = 4) -> list:
    from ..cpg import plots
    from ..learn import targets as T

    files = []
    tj = os.path.join(out, "train.json")
    if os.path.exists(tj):
        p = os.path.join(out, "training.png")
        plots.training_curves(p, json.load(open(tj))["history"])
        files.append(p)
    ep = os.path.join(out, "eval_spikes.npz")
    if not os.path.exists(ep):
        eval_run(out, progress=False)
    tg = T.load(os.path.join(out, "targets.npz"))
    z = np.load(ep)
    on = z["onsets_ms"]
    ev = json.load(open(os.path.join(out, "eval.json")))
    c = ev["judged_cycles"][-1]
    order = np.argsort(tg.n_motor)
    show = order[np.linspace(0, order.size - 1, min(n_show, order.size)).astype(int)]
    for b in show:
        nn, tt = z[f"neurons_{b}"], z[f"times_{b}"]
        on = z[f"onsets_{b}"] if f"onsets_{b}" in z.files else z["onsets_ms"]  # its own instance's cycles
        m = (tt >= on[c]) & (tt < on[c + 1])
        rel = np.round(tt[m] - on[c], 6)
        actual = [rel[nn[m] == i] for i in range(int(tg.n_motor[b]))]
        p = os.path.join(out, f"fig3_target{b}.png")
        plots.learned_pattern(p, tg.of(b), actual, cycle_ms=on[c + 1] - on[c],
                              title=f"target {b}: {tg.n_motor[b]} motor neurons, cycle {c} of a continuous full-network "
                                    f"run (learned: {ev['per_target'][b]['learned']})")
        files.append(p)
    return files


def speed_figure(out: str, rates=(250.0, 500.0), target: int | None = None, n_cycles: int = 3) -> str:
    """The paper's Fig. 4 for one trained target: its motor raster at each tonic rate side by side, and one run
    that switches from the first rate to the last in the middle of a cycle (cycle onsets dashed, the switch
    red); the desired spikes (the target, trained at the first rate) in every cycle, time-normalised onto it."""
    from ..cpg import analysis, plots
    from ..learn.checkpoint import load_export
    from ..learn.evaluate import run_full
    from ..sim.inputs import RateSchedule

    e = load_export(out)
    cfg, W, n_motor, seeds = e.cpg_config, e.W, e.n_motor, e.instance_seed
    b = int(np.argsort(n_motor)[len(n_motor) // 4]) if target is None else target
    cfg_b = cfg.replace(seed=int(seeds[b]))

    def raster(schedule, t_sim):
        res, cpg, off = run_full(cfg_b, W[b: b + 1], n_motor[b: b + 1], t_sim, tonic=schedule)
        a, _ = cpg.net.populations["motor"]
        s, t = res.of("motor")
        return s - a, t, analysis.cycle_onsets(res, cpg)

    runs, first_onsets = [], None
    for r in rates:
        s, t, on = raster(RateSchedule.constant(r), cfg.run_ms(n_cycles + 1.5, r, margin=1.0))
        first_onsets = on if first_onsets is None else first_onsets
        runs.append((f"{n_motor[b]} motor neurons, tonic input {r:g} Hz (dashed: cycle onsets; red: desired)", s, t, on))
    lo, hi = float(rates[0]), float(rates[-1])
    if lo != hi and len(first_onsets) >= 3:  # the switch half-way through the second cycle at the first rate
        t_sw = round(float(0.5 * (first_onsets[1] + first_onsets[2])), 1)
        s, t, on = raster(RateSchedule((0.0, t_sw), (lo, hi)), cfg.run_ms(n_cycles + 1.5, lo, margin=1.0))
        runs.append((f"tonic input {lo:g} -> {hi:g} Hz at {t_sw:g} ms, mid-cycle (red)", s, t, on, [t_sw]))
    from ..learn import targets as T

    tg_path = os.path.join(out, "targets.npz")
    desired = T.load(tg_path).of(b) if os.path.exists(tg_path) else None
    ref = float(np.median(np.diff(first_onsets)[1:])) if len(first_onsets) >= 3 else None  # after the start-up cycle
    p = os.path.join(out, "fig4_speed.png")
    plots.speed_modulation(p, runs, desired=desired, ref_cycle_ms=ref)
    return p


def instance_seeds(spec: str, base: int, n: int):
    """``--instances``: ``shared`` (None: one instance, ``CPGConfig.seed``) or ``per-target`` (target b on seed
    ``base + b``)."""
    if spec == "shared":
        return None
    if spec == "per-target":
        return base + np.arange(n, dtype=np.int64)
    raise UsageError(f"--instances {spec!r}: expected 'shared' or 'per-target'")


TRAIN_OUTPUTS = ("weights.npz", "cpg_config.json", "train.json", "targets.npz", "checkpoints/", "eval.json")


def _check_out(out: str, allowed: bool, hint: str = "") -> None:
    """--out must be a folder free of an earlier training's files, unless ``allowed`` (--force, --resume)."""
    from ..util.outdir import out_refusal

    refusal = out_refusal(out, TRAIN_OUTPUTS, allowed, hint)
    if refusal:
        raise UsageError(refusal)


def _has_checkpoint(out: str) -> bool:
    """Does ``out`` hold a training checkpoint (``checkpoints/`` with at least one entry)?"""
    d = os.path.join(out, "checkpoints")
    return os.path.isdir(d) and any(n.isdigit() for n in os.listdir(d))  # orbax: one folder per saved epoch


def _clear_checkpoints(out: str) -> None:
    """--force: the earlier run's checkpoints go, so that a later --resume cannot pick one of them up."""
    import shutil

    shutil.rmtree(os.path.join(out, "checkpoints"), ignore_errors=True)


def main_train(a) -> int:
    from ..learn import targets as T

    if a.seed is not None and a.targets is not None:
        raise UsageError(f"--seed {a.seed} seeds --random targets; with --targets {a.targets} it would have no effect")
    a.seed = 0 if a.seed is None else a.seed
    if a.seed < 0:
        raise UsageError(f"--seed {a.seed}: must be >= 0")
    if a.resume and not _has_checkpoint(a.out):
        raise UsageError(f"--resume: {a.out} holds no checkpoint to continue from; run without --resume to start "
                         "afresh")
    if a.checkpoint_every < 1:
        raise UsageError(f"--checkpoint-every {a.checkpoint_every}: must be >= 1 epoch")
    _check_out(a.out, a.force or a.resume, "; or --resume to continue that training")
    if a.force and not a.resume:
        _clear_checkpoints(a.out)
    cfg, tc = _load_config(a.config)
    over = {k: v for k, v in (("epochs", a.epochs), ("x64", a.x64 or None), ("motor_state", a.motor_state),
                              ("optimizer", a.optimizer), ("learning_rate", a.lr)) if v is not None}
    if over:
        tc = tc.replace(**over)
    if a.rule:
        from ..learn.resume import ReSuMe

        tc = tc.replace(rule=ReSuMe.preset(a.rule))
    if a.pfn_size is not None:
        if a.pfn_size < 1:
            raise UsageError(f"--pfn-size {a.pfn_size}: must be >= 1 neuron per phase")
        cfg = cfg.replace(pfn_size=a.pfn_size)
    if a.start == "drawn" and a.construct is not None:
        raise UsageError(f"--construct {a.construct} builds a constructed start: it cannot go with --start drawn")
    if a.start is not None:
        tc = tc.replace(start=a.start)
    if (a.targets is None) == (a.random is None):
        raise UsageError("give exactly one of --targets FILE or --random N")
    if a.random is not None:
        if a.random < 1:
            raise UsageError(f"--random {a.random}: must be >= 1 target")
        targets = None
    else:
        targets = T.load(a.targets)
    ups = None
    n_t = targets.n_targets if targets is not None else a.random
    seeds = instance_seeds(a.instances, cfg.seed, n_t)
    if targets is None:
        from ..learn.train import prepare  # draw over the trained network's cycle

        p = prepare(cfg, tc.replace(start="drawn"), None, n_random=a.random, target_seed=a.seed,
                    instance_seeds=seeds)  # the targets only: train_run builds any constructed start
        targets, ups = p.targets, p.upstreams
    construct = None
    if a.construct is not None:
        try:
            construct = [float(x) for x in a.construct.split(",") if x.strip()]
        except ValueError:
            raise UsageError(f"--construct {a.construct!r}: expected a comma list of tonic rates in Hz") from None
        if seeds is not None:
            raise UsageError("--construct builds on one network: it cannot go with --instances per-target")
    elif seeds is not None and tc.start == "constructed":
        raise UsageError("--instances per-target: the constructed start (the recommended settings' start) builds on "
                         "one network; add --start drawn to learn from drawn weights on each target's own network")
    try:
        res, problem = train_run(cfg, tc, targets, a.out, resume=a.resume, checkpoint_every=a.checkpoint_every,
                                 upstreams=ups, instance_seeds=seeds, construct=construct,
                                 tune=construct is None or a.epochs is not None)
    except ValueError as e:
        if construct is None:
            raise
        raise UsageError(f"--construct {a.construct}: {e}") from None
    tr = res.trainer
    h = tr.state.history
    print(f"trained {problem.targets.n_targets} targets for {tr.state.epoch} epochs"
          + (" (interrupted: checkpoint written, continue with --resume)" if res.interrupted else ""))
    if h:
        print(f"last epoch: neurons right {h['share_neurons_right'][-1]:.3f}, mean shift {h['mean_shift_ms'][-1]:.2f} ms,"
              f" stopped {h['share_stopped'][-1]:.2f}")
    print(f"wrote {os.path.join(a.out, 'weights.npz')}; judge in the full network with: cpgjax eval {a.out}")
    return 130 if res.interrupted else 0


def main_eval(a) -> int:

    if not os.path.isdir(a.dir):
        raise UsageError(f"{a.dir}: no such training folder")
    from ..util.values import rate_problem

    problem = rate_problem(a.tonic, "--tonic")
    if problem:
        raise UsageError(problem)
    s = eval_run(a.dir, cycles=_parse_cycles(a.cycles), tonic_hz=a.tonic)
    rows = [{"target": r["target"], "pool": r["n_motor"], "learned": r["learned"], "mean shift ms": _fmt(r["mean_shift_ms"]),
             "neurons right": _fmt(r["share_right"], 3)} for r in s["per_target"]]
    print(_table(rows, ["target", "pool", "learned", "mean shift ms", "neurons right"]))
    print(json.dumps({k: v for k, v in s.items() if k != "per_target"}, indent=1))
    return 0


def main_plot(a) -> int:
    if not os.path.isdir(a.dir):
        raise UsageError(f"{a.dir}: no such training folder")
    files = plot_run(a.dir) + [speed_figure(a.dir)]
    print("wrote " + ", ".join(files))
    return 0


def main_demo(a) -> int:
    """The README's main job: random targets on the default-sized CPG, trained, judged, tabled, plotted."""
    cfg, tc = recommended()
    if a.epochs < 1:
        raise UsageError(f"--epochs {a.epochs}: must be >= 1")
    tc = tc.replace(epochs=a.epochs)
    if a.n_targets < 1:
        raise UsageError(f"--n-targets {a.n_targets}: must be >= 1")
    if not 1 <= a.min_pool <= a.max_pool <= 10000:
        raise UsageError(f"--min-pool {a.min_pool} / --max-pool {a.max_pool}: expected 1 <= min <= max <= 10000")
    if a.seed < 0:
        raise UsageError(f"--seed {a.seed}: must be >= 0")
    _check_out(a.out, a.force)
    if a.force:
        _clear_checkpoints(a.out)
    from ..learn.train import prepare

    print(f"cpgjax demo: {a.n_targets} random targets (pools {a.min_pool}-{a.max_pool} motor neurons, 1-3 spikes "
          f"per neuron and cycle) on the {cfg.n_phases}-phase CPG with {cfg.pfn_size} PFN neurons per phase")
    p = prepare(cfg, tc.replace(start="drawn"), None, n_random=a.n_targets, pool_sizes=(a.min_pool, a.max_pool),
                target_seed=a.seed)  # the targets only: train_run builds the constructed start
    res, problem = train_run(cfg, tc, p.targets, a.out, upstreams=p.upstreams)
    print("judging in the full network (a continuous run; cycles 6-9, after the start-up transient) ...")
    s = eval_run(a.out, progress=False)
    rows = [{"target": r["target"], "pool": r["n_motor"], "learned": r["learned"],
             "mean shift ms": _fmt(r["mean_shift_ms"]), "neurons right": _fmt(r["share_right"], 3)}
            for r in s["per_target"]]
    print(_table(rows, ["target", "pool", "learned", "mean shift ms", "neurons right"]))
    print(f"\nlearned {s['share_learned']:.0%} of targets; mean spike shift {_fmt(s['mean_shift_ms'])} ms; neurons "
          f"with the right count {s['share_neurons_right']:.3f}; spikes within 1 ms {s['share_spikes_within_1ms']:.3f}")
    files = plot_run(a.out) + [speed_figure(a.out)]
    print("wrote " + ", ".join(files + [os.path.join(a.out, f) for f in ("weights.npz", "eval.json")]))
    return 0


def add_parsers(sub) -> None:
    t = sub.add_parser("train", help="train PFN->motor weights with ReSuMe on a batch of targets")
    t.add_argument("--targets", default=None, help="target file (.npz, .json or .csv; see cpgjax.learn.targets)")
    t.add_argument("--random", type=int, default=None, help="instead: N random targets (pools 5-250, 1-3 spikes)")
    t.add_argument("--out", required=True, help="output folder (weights, checkpoints, history)")
    t.add_argument("--config", default=None, help="TOML with [cpg], [train], [rule] tables")
    t.add_argument("--epochs", type=int, default=None, help="epochs (None: the config's, 300 by default)")
    t.add_argument("--rule", choices=["paper", "authors"], default=None, help="a ReSuMe preset instead of the config's")
    t.add_argument("--optimizer", choices=["sgd", "adam"], default=None, help="None: the config's (sgd)")
    t.add_argument("--lr", type=float, default=None, help="learning rate (None: the config's, 1.0)")
    t.add_argument("--motor-state", choices=["reset", "carry"], default=None,
                   help="reset the motor pool each epoch or carry it (None: the config's, carry)")
    t.add_argument("--pfn-size", type=int, default=None, help="PFN neurons per phase (None: the config's, 1000)")
    t.add_argument("--x64", action="store_true", help="float64 training")
    t.add_argument("--seed", type=int, default=None, help="seed of --random targets (default 0; refused with "
                   "--targets, where it would have no effect)")
    t.add_argument("--instances", default="shared", choices=["shared", "per-target"],
                   help="one network instance for every target (default), or one per target: target b trains on "
                        "the CPG of seed CPGConfig.seed + b, each instance's upstream simulated once")
    t.add_argument("--construct", default=None, metavar="RATES",
                   help="instead of learning from drawn weights: a readout constructed for patterns that hold across "
                        "tonic rates (one synapse per desired spike, weight tuned to aim it), calibrated at these rates "
                        "(Hz, comma list, e.g. 300,400,500,600); --epochs N then tunes those synapses with the rule")
    t.add_argument("--start", default=None, choices=["drawn", "constructed"],
                   help="where the weights start (None: the config's, constructed): drawn, as the network builder "
                        "draws them (the paper's way), or a constructed readout calibrated at TrainConfig.construct_hz "
                        "(200-600 Hz) that the rule then tunes where it is not yet right")
    t.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    t.add_argument("--force", action="store_true", help="start afresh over an earlier training in --out")
    t.add_argument("--checkpoint-every", type=int, default=10, help="epochs between checkpoints")
    e = sub.add_parser("eval", help="re-simulate the full network with trained weights and report the errors")
    e.add_argument("dir")
    e.add_argument("--cycles", default="6-9", help="judged cycles of the continuous run (default 6-9: after the "
                                                  "start-up transient)")
    e.add_argument("--tonic", "--rate", dest="tonic", type=float, default=250.0, help="tonic rate of the judging run (Hz)")
    p = sub.add_parser("plot", help="figures of a training folder (Fig. 3, Fig. 4, training curves)")
    p.add_argument("dir")
    d = sub.add_parser("demo", help="the main job: train random targets, print the errors, write the figures")
    d.add_argument("--out", default="cpgjax-out", help="output folder")
    d.add_argument("--force", action="store_true", help="overwrite an earlier demo in --out")
    d.add_argument("--n-targets", type=int, default=16, help="random targets")
    d.add_argument("--min-pool", type=int, default=5, help="smallest motor pool")
    d.add_argument("--max-pool", type=int, default=100, help="largest motor pool")
    d.add_argument("--epochs", type=int, default=300, help="training epochs (one CPG cycle each)")
    d.add_argument("--seed", type=int, default=0, help="seed of the random targets")


def dispatch(a) -> int | None:
    fn = {"train": main_train, "eval": main_eval, "plot": main_plot, "demo": main_demo}.get(a.cmd)
    if fn is None:
        return None
    use_all_cores()
    try:
        return fn(a)
    except (UsageError, ValueError) as e:
        print(f"cpgjax {a.cmd}: {e}", file=sys.stderr)
        return 2
