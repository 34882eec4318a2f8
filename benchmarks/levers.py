"""One row of the lever table (benchmarks/README.md): train 16 random targets (seed 1, pools 5-250, 1-3 spikes)
with the given settings, judge them in the full network on cycles 1-8, append a JSON record.

    python benchmarks/levers.py NAME "{'cpg': {...}, 'rule': {...}, 'optimizer': 'sgd', ...}"

The records in results/levers.jsonl were made during the session that built the trainer, with this runner at
the commits before c69aa65 (before the stopping fixes described in benchmarks/README.md); rerun to refresh.
"""
import os, sys, time, json, ast, pickle, hashlib
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
import numpy as np
from cpgjax import CPGConfig
from cpgjax.train import TrainConfig, prepare, Trainer
from cpgjax.resume import ReSuMe
from cpgjax.evaluate import evaluate
name = sys.argv[1]; kw = ast.literal_eval(sys.argv[2])
ckw = kw.pop("cpg", {}); rkw = kw.pop("rule", {}); ntg = kw.pop("n", 16); ep = kw.pop("epochs", 200)
tseed = kw.pop("tseed", 1); spn = kw.pop("spn", (1,3))
cfg = CPGConfig(**ckw); tc = TrainConfig(rule=ReSuMe(**rkw), epochs=ep, **kw)
key = hashlib.md5(repr((cfg, tc.tonic_rates, tc.skip_cycles, tc.train_cycles, tc.x64)).encode()).hexdigest()[:10]
cache = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"cpgjax_levers_up_{key}.pkl")
ups = pickle.load(open(cache, "rb")) if os.path.exists(cache) else None
t0 = time.time()
p = prepare(cfg, tc, n_random=ntg, target_seed=tseed, spikes_per_neuron=spn, upstreams=ups)
if ups is None: pickle.dump(p.upstreams, open(cache, "wb"))
tr = Trainer(p)
t1 = time.time()
for e in range(ep):
    r = tr.step()
    if tr.all_done: break
t2 = time.time()
ev = evaluate(cfg, p.targets, tr.weights(), cycles=range(1, 9), x64=tc.x64)
per_cycle = [float(np.mean([all(e.learned(3.0) for e in [row[j]]) for row in ev.errors])) for j in range(8)]
steady = float(np.mean([all(e.learned(3.0) for e in row[4:]) for row in ev.errors]))
s = ev.summary()
s["right_per_cycle"] = [float(sum(row[j].right for row in ev.errors) / sum(row[j].n_neurons for row in ev.errors)) for j in range(8)]
out = dict(name=name, kw=sys.argv[2], train_last=r, epochs=e+1, train_s=t2-t1, eval=s, learned_cycles_1_8=float(np.mean(ev.learned)),
           learned_steady_5_8=steady, learned_per_cycle=per_cycle, stopped=float(np.mean(tr.stopped_epochs()>=0)))
print(json.dumps(out))
open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "levers.jsonl"), "a").write(json.dumps(out) + "\n")
