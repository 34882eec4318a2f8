"""One row of the lever table (benchmarks/README.md, "levers on the current trainer"): train N random targets
(default 32, seed 1, pools 5-250, 1-3 spikes) with cpgjax.learn.presets.drawn() plus the given overrides, judge
them on the steady cycles 6-9 with a fast proxy (the motor layer, float32, two synaptic channels, carried over
the continuous upstream run from cycle 0) and, with --full, in the full network (cpgjax.learn.evaluate.evaluate, the
judge), and append a JSON record to results/levers.jsonl.

    python benchmarks/levers.py NAME "{'margin_mv': 0.2, 'rule': {'pre_time': 'emission'}, 'n': 32}" [--full] [--tiny]

Keys of the overrides: TrainConfig fields, 'rule' (ReSuMe fields), 'cpg' (CPGConfig fields), 'n' (targets),
'tseed' (target seed), 'spn' (spikes per neuron). The records before the line with "harness": 2 were made by
the first version of this runner (16 targets, judged on cycles 1-8, before the stopping fixes).
"""
import os, sys, time, json, ast, pickle, hashlib
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
import numpy as np, jax, jax.numpy as jnp
from cpgjax.learn.presets import JUDGED, drawn
from cpgjax.learn.train import prepare, Trainer
from cpgjax.learn import motor as mm, metrics as M
from cpgjax.learn.upstream import cycle_inputs
name = sys.argv[1]; kw = ast.literal_eval(sys.argv[2]) if len(sys.argv) > 2 else {}
full = "--full" in sys.argv
tiny = "--tiny" in sys.argv  # a tiny run that only keeps the script working (tests); writes no record
cfg, tc = drawn()
pools = (5, 250)
if tiny:
    from cpgjax import CPGConfig
    cfg = CPGConfig(phase_durations=(300.0, 300.0), pfn_size=200, pfn_indegree=100, w_drive=(200.0, 1100.0))
    tc = tc.replace(epochs=2)
    kw.setdefault("n", 2)
    pools = (3, 8)
ckw = kw.pop("cpg", {}); rkw = kw.pop("rule", {}); N = kw.pop("n", 32); tseed = kw.pop("tseed", 1)
spn = kw.pop("spn", (1, 3))
cfg = cfg.replace(**ckw) if ckw else cfg
tc = tc.replace(rule=tc.rule.replace(**rkw), **kw)
key = hashlib.md5(repr((cfg, tc.tonic_hz, tc.skip_cycles, tc.train_cycles, tc.x64)).encode()).hexdigest()[:10]
cache = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"cpgjax_levers_up2_{key}.pkl")
ups = None
if os.path.exists(cache):
    try:  # a cache written by another version of cpgjax (moved modules) is simulated afresh
        ups = pickle.load(open(cache, "rb"))
    except (ImportError, AttributeError, pickle.UnpicklingError, EOFError):
        ups = None
p = prepare(cfg, tc, n_random=N, target_seed=tseed, spikes_per_neuron=spn, pool_sizes=pools, upstreams=ups)
if ups is None: pickle.dump(p.upstreams, open(cache, "wb"))
tr = Trainer(p)
t1 = time.time(); hist = []
for e in range(tc.epochs):
    r = tr.step(); hist.append(r)
    if e % 25 == 0: print(e, {k: round(v, 4) for k, v in r.items()}, file=sys.stderr, flush=True)
    if tr.all_done: break
t2 = time.time()
W = tr.weights()
def proxy(W, cycles=range(0, 10)):
    up = p.upstreams[0][0]; h = cfg.resolution; sub = mm.sub_steps(h); chunk = sub * 24
    ci = cycle_inputs(up, list(cycles), chunk=chunk)
    prop = mm.motor_propagators(h, jnp.float32)
    Mx = int(p.targets.n_motor.max())
    def one(Wt):
        st = mm.motor_init(Mx, jnp.float32); out = []
        for c in range(len(cycles)):
            st, rec = mm.run_span(prop, Wt, st, ci.chunk_rows[c], ci.chunk_offs[c], ci.n_steps[c], chunk=chunk, sub=sub, max_spikes=12)
            out.append(rec)
        return out
    f = jax.jit(jax.vmap(one))
    res = []
    for i in range(0, W.shape[0], 8):
        recs = f(jnp.asarray(W[i:i+8]))
        res.append([(np.asarray(r.steps), np.asarray(r.count)) for r in recs])
    learned, right, nn = [], 0, 0
    for b in range(W.shape[0]):
        g, j = divmod(b, 8)
        desired = p.targets.of(b); n = int(p.targets.n_motor[b]); ok = True
        for c in JUDGED:
            steps, cnt = res[g][c][0][j], res[g][c][1][j]
            actual = [((steps[i][steps[i] >= 0]) * h) for i in range(n)]
            assert (cnt[:n] <= 12).all()
            e = M.pool_errors(desired, actual)
            ok &= e.learned(3.0); right += e.right; nn += e.n_neurons
        learned.append(ok)
    return float(np.mean(learned)), right / nn, np.array(learned)
t3 = time.time(); pl, pr, lv = proxy(W); t4 = time.time()
stopped = tr.stopped_epochs() >= 0
out = dict(harness=2, name=name, kw=sys.argv[2] if len(sys.argv) > 2 else "", n=N, epochs=len(hist), train_s=t2 - t1,
           s_per_target_epoch=(t2 - t1) / N / len(hist), proxy_learned=pl, proxy_right=pr, stopped=float(stopped.mean()),
           learned_of_stopped=float(lv[stopped].mean()) if stopped.any() else None,
           train_last=hist[-1], stopped_at={k: hist[min(k, len(hist)) - 1]["share_stopped"] for k in (50, 100, 150, 200, 300, 400) if k <= len(hist)})
if full:
    from cpgjax.learn.evaluate import evaluate
    ev = evaluate(cfg, p.targets, W, cycles=JUDGED)
    out["full_learned"] = float(np.mean(ev.learned)); out["full_summary"] = ev.summary()
    out["proxy_vs_full_agree"] = float(np.mean(ev.learned == lv))
print(json.dumps(out))
if not tiny:
    open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "levers.jsonl"), "a").write(json.dumps(out) + "\n")
