"""ReSuMe training the authors' way (NEST simulates one cycle of the whole network, numpy computes the rule,
the weights are set back) against cpgjax's batch trainer, on the same network and targets, interleaved
round by round. Reports wall seconds per target-epoch, their ratio for B = 1, 16, 256, and the bare-scan
limit (a lax.scan stepping the same B x M LIF neurons through a cycle with no input); and end to end, a whole
training job of ``--job-epochs`` epochs for B targets with every fixed cost on each side: cpgjax's upstream
simulation and compilation plus every epoch, against NEST's network construction per target plus every epoch
(the authors trained one target per NEST network). The job's epochs are counted at the measured per-epoch cost
on both sides (a 300-epoch NEST job for 256 targets would take most of a day here).

    python benchmarks/vs_nest.py [--rounds 3] [--pool 100] [--batches 1,16,256] [--quick]
    python benchmarks/vs_nest.py --settings recommended --out vs_nest_recommended.json

``--settings plain``: the paper's rule (a = 3, A = 6, tau 3 ms... as ``ReSuMe()``) on the default network,
one simulation per epoch. ``--settings recommended``: the settings users train with
(ReSuMe's, ``cpgjax.learn.presets.drawn``: twice the PFN, tau 8 ms, the threshold margin), on their network; NEST then
simulates each epoch twice as well (the threshold raised and lowered by the margin), as cpgjax does.

Writes benchmarks/results/vs_nest.json (or ``--out`` in that folder).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax import lax  # noqa: E402

from common import report  # noqa: E402
from cpgjax import CPGConfig, build_cpg  # noqa: E402
from cpgjax.learn import motor, targets as T  # noqa: E402
from cpgjax.sim.interop import to_nest  # noqa: E402
from cpgjax.sim.neuron import lif_step  # noqa: E402
from cpgjax.learn.resume import ReSuMe  # noqa: E402
from cpgjax.learn.train import TrainConfig, Trainer, prepare  # noqa: E402


def numpy_resume(rule, pre_t, pre_k, K, desired, actual):
    """The rule in plain numpy, as the authors' Python loop would compute it: per motor neuron, every
    (pre, post) pair. pre_t/pre_k: PFN arrival times and rows; desired/actual: per neuron lists of times."""
    M = len(desired)
    dw = np.zeros((K, M))
    for i in range(M):
        d, a = np.asarray(desired[i]), np.asarray(actual[i])
        dw[:, i] += rule.a_d * d.size - rule.a_l * a.size
        for t, amp in ((d, rule.A_d), (a, -rule.A_l)):
            if t.size:
                s = t[None, :] - pre_t[:, None]
                np.add.at(dw[:, i], pre_k, amp * np.where(s > 0, np.exp(-np.clip(s, 0, None) / rule.tau_d), 0).sum(1))
    return dw


class NestLoop:
    """The authors' loop: one NEST network, ``Simulate(cycle)`` per session without reset."""

    def __init__(self, cfg, W0, target, threads=2, rule=None, margin_mv=0.0):
        import nest

        self.nest = nest
        nest.ResetKernel()
        nest.set_verbosity("M_ERROR")
        nest.SetKernelStatus({"resolution": cfg.resolution, "local_num_threads": threads})
        self.cfg = cfg
        self.cpg = build_cpg(cfg, motor_weights=W0)
        self.t_sim = 200 * sum(cfg.phase_durations)
        t0 = time.perf_counter()
        built = to_nest(self.cpg.net, self.cpg.inputs(self.t_sim))
        ids = np.asarray(built["neurons"].tolist())
        self.pfn = built["neurons"][int(self.cpg.motor_pre[0]): int(self.cpg.motor_pre[-1]) + 1]
        a, b = self.cpg.net.populations["motor"]
        self.mot = built["neurons"][a:b]
        self.rec = nest.Create("spike_recorder")
        nest.Connect(self.pfn, self.rec)
        nest.Connect(self.mot, self.rec)
        self.conns = nest.GetConnections(self.pfn, self.mot)
        src = np.asarray(self.conns.get("source")) - ids[0]
        tgt = np.asarray(self.conns.get("target")) - ids[a]
        self.order = (src - int(self.cpg.motor_pre[0]), tgt)
        self.W = W0.copy()
        self.build_s = time.perf_counter() - t0
        self.ids0, self.a = ids[0], a
        self.cycle = sum(cfg.phase_durations)
        self.t = 0.0
        self.target = target
        self.rule = rule or ReSuMe()
        self.margin_mv = margin_mv  # > 0: each epoch simulates the cycle twice, threshold raised then lowered
        if margin_mv:
            self.v_th = np.asarray(self.mot.get("V_th"), np.float64)

    def epoch(self):
        nest = self.nest
        if self.margin_mv:  # the margin's extra simulation (its spikes enter the rule as cpgjax's do; timed alike)
            self.mot.set(V_th=(self.v_th + self.margin_mv).tolist())
            nest.Simulate(self.cycle)
            self.rec.set(n_events=0)
            self.t += self.cycle
            self.mot.set(V_th=(self.v_th - self.margin_mv).tolist())
        nest.Simulate(self.cycle)
        ev = self.rec.get("events")
        self.rec.set(n_events=0)
        s = np.asarray(ev["senders"]) - self.ids0
        t = np.asarray(ev["times"]) - self.t
        self.t += self.cycle
        pf = s < self.a
        pre_t, pre_k = t[pf] + self.cfg.delay, s[pf] - int(self.cpg.motor_pre[0])
        M = self.W.shape[1]
        actual = [t[~pf][s[~pf] - self.a == i] for i in range(M)]
        dw = numpy_resume(self.rule, pre_t, pre_k, self.W.shape[0], self.target, actual)
        self.W += dw
        self.conns.set(weight=self.W[self.order[0], self.order[1]].tolist())


def bare_scan(B, M, n_steps, dtype=jnp.float32):
    prop = motor.motor_propagators(0.1, dtype)
    st = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), motor.motor_init(M, dtype))
    n_dev = jax.device_count()
    if B % n_dev == 0:
        mesh = jax.sharding.Mesh(np.array(jax.devices()), ("b",))
        st = jax.device_put(st, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("b")))

    def one(s):
        z = jnp.zeros((M,), dtype)
        return lax.scan(lambda c, _: (lif_step(prop, c, z, z, z)[0], None), s, None, length=n_steps)[0]

    f = jax.jit(jax.vmap(one))
    jax.block_until_ready(f(st))
    return lambda: jax.block_until_ready(f(st))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--pool", type=int, default=100)
    ap.add_argument("--batches", default="1,16,256")
    ap.add_argument("--epochs-per-round", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="tiny sizes (the test suite keeps the script working)")
    ap.add_argument("--settings", choices=("plain", "recommended"), default="plain")
    ap.add_argument("--job-epochs", type=int, default=300, help="epochs of the whole job counted end to end")
    ap.add_argument("--out", default="vs_nest.json", help="file name in benchmarks/results")
    a = ap.parse_args(argv)
    batches = [int(x) for x in a.batches.split(",")]
    if a.settings == "plain":
        cfg = CPGConfig(n_joints=1, neurons_per_joint=a.pool)
        tc = TrainConfig(rule=ReSuMe(), epochs=10**6, train_cycles=3 if a.quick else 8)
    else:
        from cpgjax.learn.presets import drawn

        cfg, tc = drawn()
        cfg = cfg.replace(n_joints=1, neurons_per_joint=a.pool)
        tc = tc.replace(epochs=10**6)  # no target stops in the timed epochs
    if a.quick:
        cfg = cfg.replace(phase_durations=(300.0, 300.0), pfn_size=100, pfn_indegree=50)
        tc = tc.replace(skip_cycles=0, train_cycles=3)
    t0 = time.perf_counter()
    p0 = prepare(cfg, tc, None, n_random=1, pool_sizes=[a.pool], target_seed=0)
    upstream_s = time.perf_counter() - t0
    tg = T.random_targets(max(batches), p0.cycle_ms, seed=0, pool_sizes=[a.pool] * max(batches))
    trainers, compile_s = {}, {}
    for B in batches:
        p = prepare(cfg, tc, tg.select(np.arange(B)), upstreams=p0.upstreams)
        tr = Trainer(p)
        t1 = time.perf_counter()
        tr.step()
        compile_s[B] = time.perf_counter() - t1
        trainers[B] = tr
    loop = NestLoop(cfg, p0.init_weights[0](a.pool), tg.of(0), rule=tc.rule, margin_mv=tc.margin_mv)
    loop.epoch()  # NEST's first Simulate includes its own preparation
    n_steps = int(p0.inputs.n_steps.max())
    bare = {B: bare_scan(B, a.pool, n_steps) for B in batches}
    rounds = []
    for r in range(a.rounds):
        row = {}
        t1 = time.perf_counter()
        for _ in range(a.epochs_per_round):
            loop.epoch()
        row["nest_s_per_target_epoch"] = (time.perf_counter() - t1) / a.epochs_per_round
        for B in batches:
            t1 = time.perf_counter()
            for _ in range(a.epochs_per_round):
                trainers[B].step()
            row[f"cpgjax_b{B}"] = (time.perf_counter() - t1) / a.epochs_per_round / B
            t1 = time.perf_counter()
            bare[B]()
            row[f"bare_b{B}"] = (time.perf_counter() - t1) / B
            row[f"ratio_b{B}"] = row["nest_s_per_target_epoch"] / row[f"cpgjax_b{B}"]
        rounds.append(row)
        print(f"round {r}: " + ", ".join(f"{k} {v:.4g}" for k, v in row.items()), flush=True)
    med = lambda k: float(np.median([x[k] for x in rounds]))  # noqa: E731
    span = lambda k: [float(min(x[k] for x in rounds)), float(max(x[k] for x in rounds))]  # noqa: E731
    out = {
        "settings": a.settings, "simulations_per_epoch": 2 if tc.margin_mv else 1,
        "network": f"{'quick test CPG' if a.quick else a.settings + ' settings network'}: {loop.cpg.net.n} neurons, "
                   f"{loop.cpg.net.n_synapses} synapses; motor pool {a.pool}",
        "device": str(jax.devices()[0].device_kind), "n_devices": jax.device_count(), "rounds": rounds,
        "nest_threads": 2, "nest_s_per_target_epoch": med("nest_s_per_target_epoch"),
        "nest_s_per_target_epoch_range": span("nest_s_per_target_epoch"),
        "nest_build_s": loop.build_s, "upstream_s": upstream_s, "compile_s": compile_s,
    }
    for B in batches:
        out[f"ratio_b{B}"] = med(f"ratio_b{B}")
        out[f"ratio_b{B}_range"] = span(f"ratio_b{B}")
        out[f"cpgjax_s_per_target_epoch_b{B}"] = med(f"cpgjax_b{B}")
        out[f"bare_scan_s_per_target_epoch_b{B}"] = med(f"bare_b{B}")
        out[f"over_bare_b{B}"] = med(f"cpgjax_b{B}") / med(f"bare_b{B}")
    E = a.job_epochs
    out["job_epochs"] = E
    for B in batches:  # a whole job, every fixed cost included, per round (then median and range)
        e2e = [(B * (loop.build_s + E * r["nest_s_per_target_epoch"]),
                upstream_s + compile_s[B] + E * B * r[f"cpgjax_b{B}"]) for r in rounds]
        ratios = [n / c for n, c in e2e]
        out[f"end_to_end_b{B}"] = {"nest_s": float(np.median([n for n, _ in e2e])),
                                   "cpgjax_s": float(np.median([c for _, c in e2e])),
                                   "ratio": float(np.median(ratios)), "ratio_range": [float(min(ratios)), float(max(ratios))]}
    report(out, os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", a.out), write=not a.quick)
    return out


if __name__ == "__main__":
    main()
