"""Train random target patterns from Python and judge them in the full network: the recommended settings start each
target at a constructed readout that ReSuMe tunes; ``presets.drawn()`` learns with ReSuMe from drawn weights.

    python examples/train_random_targets.py          # 16 random targets on the recommended network (minutes)
    python examples/train_random_targets.py --tiny   # 2 targets, a few epochs, a small network
"""
import argparse

from cpgjax.learn.presets import recommended
from cpgjax.learn.evaluate import evaluate
from cpgjax.learn.train import fit, prepare


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    a = ap.parse_args(argv)
    cfg, tc = recommended()  # the settings the speed study found best
    n = 16
    if a.tiny:
        cfg, tc, n = cfg.replace(pfn_size=150, pfn_indegree=50), tc.replace(epochs=40), 2
    p = prepare(cfg, tc, None, n_random=n, pool_sizes=(5, 20) if a.tiny else (5, 250))  # upstream simulated once
    res = fit(p, progress=not a.tiny)  # every target trained at once (vmap)
    cycles = range(tc.skip_cycles + 1, tc.skip_cycles + 3)
    ev = evaluate(cfg, p.targets, res.trainer.weights(), cycles=cycles)  # the full network decides "learned"
    s = ev.summary()
    print({k: s[k] for k in ("n_targets", "share_learned", "mean_shift_ms")})
    return s


if __name__ == "__main__":
    main()
