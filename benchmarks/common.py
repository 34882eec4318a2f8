"""Shared by the benchmark scripts: print the results and write them to ``results/`` (not for --tiny runs), and
time one network in cpgjax and in NEST the same way (simulate.py on the CPG, scaling.py on random networks)."""
import argparse
import json
import os
import time

import numpy as np


def walk_args(argv, name: str, extra=None):
    """The arguments of a walking benchmark: ``--tiny`` (2 s walks, no file) and ``--out`` (default
    ``results/<name>.json``); ``extra(ap)`` adds the script's own. Returns ``(args, seconds per walk)``."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", f"{name}.json"))
    if extra:
        extra(ap)
    a = ap.parse_args(argv)
    return a, (2.0 if a.tiny else 20.0)


def lever_args(ap, out_help: str) -> None:
    """The arguments of a speed-lever script that makes a folder for ``speed_modulation.py --dir``: ``--out``,
    ``--n-targets``, ``--seed`` (the targets ``cpgjax train --random N --seed S`` draws), ``--cpg`` and ``--tiny``."""
    ap.add_argument("--out", default=None, help=out_help)
    ap.add_argument("--n-targets", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0, help="seed of the random targets (cpgjax train --random's)")
    ap.add_argument("--cpg", default="{}", help="CPGConfig fields changed from the lever study's network "
                    "(cpgjax.learn.presets.drawn; a dict literal)")
    ap.add_argument("--tiny", action="store_true")


def lever_problem(ap, a, train_changes: dict | None = None):
    """The lever study's network and settings (ReSuMe from drawn weights, :func:`cpgjax.learn.presets.drawn`) with ``--cpg`` (and ``train_changes``), and the random targets of
    :func:`lever_args`' options laid out (``cpgjax.learn.train.prepare``); with ``--tiny``, a small CPG and 2 small
    targets. Returns ``(cfg, tc, problem)``; a bad change is ``ap.error`` naming it."""
    from cpgjax import CPGConfig
    from cpgjax.learn.presets import drawn
    from cpgjax.learn.train import prepare

    if a.n_targets < 1:
        ap.error("--n-targets must be >= 1")
    cfg, tc = drawn()
    try:
        cfg = cfg.replace(**dict_arg(ap, "--cpg", a.cpg))
        tc = tc.replace(**(train_changes or {}))
    except (TypeError, ValueError) as e:
        ap.error(str(e))
    n, pools = a.n_targets, (5, 250)
    if a.tiny:
        cfg = CPGConfig(phase_durations=(300.0, 300.0), pfn_size=200, pfn_indegree=100, w_drive=(200.0, 1100.0))
        tc = tc.replace(epochs=min(tc.epochs, 4), train_cycles=2)
        n, pools = min(n, 2), (3, 6)
    return cfg, tc, prepare(cfg, tc, None, n_random=n, pool_sizes=pools, target_seed=a.seed)


def epoch_memory(tr) -> dict:
    """The epoch programs' argument and temporary bytes of a ``cpgjax.learn.train.Trainer`` (XLA's memory analysis,
    summed over the devices), per target: one more epoch records each bucket's arguments (``tr`` trains on by one
    epoch), each bucket's program is compiled again from them, and the bytes are summed over the buckets and
    divided by their targets (padding entries included). ``weights_bytes_per_target``: the trained weights alone,
    over the same targets."""
    import jax

    from cpgjax.learn import train as train_mod

    seen = []
    orig_fn = train_mod.epoch_fn
    orig = orig_fn()

    def spy(*args):
        named = lambda x: x.sharding if isinstance(getattr(x, "sharding", None), jax.sharding.NamedSharding) else None  # noqa: E731
        seen.append(jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=named(x)) if hasattr(x, "shape") else x, args))
        return orig(*args)

    train_mod.epoch_fn = lambda: spy  # noqa: E731  (the next epoch records its arguments' shapes)
    try:
        tr.step()
    finally:
        train_mod.epoch_fn = orig_fn
    arg = temp = 0
    with jax.enable_x64(tr.p.train_config.x64):
        for args in seen:
            m = orig.lower(*args).compile().memory_analysis()
            if m is None:
                return {}
            arg, temp = arg + m.argument_size_in_bytes, temp + m.temp_size_in_bytes
    n = sum(s.W.shape[0] for s in tr.state.buckets)
    n_dev = jax.device_count()
    return {"targets": n, "buckets": len(seen), "argument_bytes_per_target": arg * n_dev / n,
            "temp_bytes_per_target": temp * n_dev / n,
            "weights_bytes_per_target": sum(int(np.prod(s.W.shape)) * s.W.dtype.itemsize for s in tr.state.buckets) / n}


def replay_stretches(period_s: float, T: float, dt: float | None = None) -> list:
    """The walk gait replayed at ``period_s`` on ``dt`` s frames: the metrics (``cpgjax.robot.sim.metrics``) of
    three ``T`` s stretches of a ``2 T`` s replay, starting at 0, 1/3 and 2/3 of ``T``, each from a standing start."""
    import numpy as np

    from cpgjax.robot import allbot, gaits
    from cpgjax.robot.sim import metrics, replay

    dt = allbot.CONTROL_DT_S if dt is None else dt
    n = int(round(T / dt))
    base = gaits.commands(np.arange(2 * n) * dt, period_s, "walk")
    return [metrics(replay(base[o:o + n], dt)) for o in (0, n // 3, 2 * n // 3)]


def dict_arg(ap, flag: str, text: str) -> dict:
    """A ``--cpg``/``--train`` argument: a Python dict literal of config fields; a bad one is ``ap.error`` naming
    the flag."""
    import ast

    try:
        d = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        d = None
    if not isinstance(d, dict):
        ap.error(f"{flag} {text!r}: expected a dict literal of config fields, e.g. \"{{'w_tonic_pfn': 100.0}}\"")
    return d


def provenance() -> dict:
    """What a results file was made with: the commit (and whether the tree had uncommitted changes), the package
    versions, the CPU and its core count. No machine paths."""
    import platform
    import subprocess
    from importlib import metadata

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    def version(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {"commit": git("rev-parse", "--short", "HEAD") or None,
            # uncommitted changes to the code: the results folder itself (a study that writes its file as it goes)
            # does not count
            "tree_dirty": bool(git("status", "--porcelain", "--untracked-files=no", "--", ".",
                                   ":(exclude)benchmarks/results")),
            "versions": {n: version(n) for n in ("cpgjax", "jax", "jaxlib", "numpy", "nest-simulator", "mujoco")},
            "cpu": cpu, "cpu_count": os.cpu_count(), "python": platform.python_version()}


def report(out: dict, path: str, write: bool) -> dict:
    """Print ``out`` as JSON; unless ``write`` is false (``--tiny`` runs), write it to ``path`` with its
    :func:`provenance` under the key ``provenance``."""
    out = dict(out, provenance=provenance())
    print(json.dumps(out, indent=2, default=float))
    if write:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            json.dump(out, f, indent=2, default=float)
    return out


def cpgjax_runner(net, inp, t_sim, x64, **sim_kw):
    """Build and warm a :class:`cpgjax.Simulator` up (compile, settle the bucket capacities; ``sim_kw``: more
    of its arguments, e.g. ``one_kernel``); returns
    ``(run, build_s, first_s, result, memory_bytes)``: ``run()`` times one fresh run of ``t_sim`` ms (the
    simulator built with the settled capacities, outside the timing), ``first_s`` the warm-up run (compilation
    included), ``memory_bytes`` the network's device arrays."""
    from cpgjax import Simulator

    import jax

    kw = {"key": jax.random.key(0)} if inp.poisson else {}  # Poisson drives: an explicit key, the same each run
    kw.update(sim_kw)
    t0 = time.perf_counter()
    warm = Simulator(net, inp, x64=x64, **kw)
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = warm.run(t_sim)
    first = time.perf_counter() - t0
    k = warm.capacities()
    # a second, untimed run with the settled capacities: whatever a run compiles for them at its start is
    # compiled here, not inside the first timed run (the prime step once was: ~0.25 s in the CPG's first round)
    Simulator(net, inp, x64=x64, k_override=k, **kw).run(min(t_sim, 10 * net.resolution))

    def run():
        sim = Simulator(net, inp, x64=x64, k_override=k, **kw)
        t0 = time.perf_counter()
        sim.run(t_sim)
        return time.perf_counter() - t0

    return run, build, first, res, warm.memory_bytes


def nest_run(net, inp, t_sim, threads):
    """Build the network in a fresh NEST kernel (``to_nest``) and time ``nest.Simulate`` only; returns
    ``(simulate_s, spikes, build_s, events)``, ``events`` NEST's spike trains as ``(senders, times)`` with
    cpgjax's 0-based neuron indices."""
    import nest

    from cpgjax.sim.interop import to_nest

    nest.set_verbosity("M_ERROR")
    nest.ResetKernel()
    nest.SetKernelStatus({"resolution": net.resolution, "local_num_threads": threads, "print_time": False})
    t0 = time.perf_counter()
    h = to_nest(net, inp)
    sr = nest.Create("spike_recorder")
    nest.Connect(h["neurons"], sr)
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    nest.Simulate(t_sim)
    t = time.perf_counter() - t0
    ev = sr.get("events")
    first = int(h["neurons"][0].global_id)
    return t, int(sr.get("n_events")), build, (np.asarray(ev["senders"], np.int64) - first,
                                                np.asarray(ev["times"], np.float64))


def spike_differences(res, events, resolution: float) -> int:
    """How many spikes are in one of two spike trains and not in the other: cpgjax's ``res`` (a
    :class:`cpgjax.SimResult`) against NEST's ``events`` (:func:`nest_run`), matched by neuron and grid step
    (multiset difference both ways; 0: identical trains)."""
    from collections import Counter

    def key(s, t):
        return Counter(zip(np.asarray(s, np.int64).tolist(), np.round(np.asarray(t) / resolution).astype(np.int64).tolist()))

    a, b = key(res.senders, res.times), key(*events)
    return int(sum(((a - b) + (b - a)).values()))
