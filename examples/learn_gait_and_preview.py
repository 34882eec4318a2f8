"""Learn the library's walk gait with ReSuMe, drive the MuJoCo model from the whole network, and render it.

    python examples/learn_gait_and_preview.py          # the walking CPG's network, 600 epochs (minutes)
    python examples/learn_gait_and_preview.py --tiny   # a small PFN, a few epochs, a 2 s preview
"""
import argparse
import tempfile

from cpgjax.sim.inputs import RateSchedule
from cpgjax.robot import allbot, preview
from cpgjax.tasks import walking


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--out", default=None, help="folder for the preview (default: a temporary one)")
    a = ap.parse_args(argv)
    cfg = walking.walk_cpg_config(pfn_size=60 if a.tiny else 500, w_drive=(200.0, 1100.0))
    tc = walking.train_config(epochs=3, train_cycles=1, skip_cycles=1) if a.tiny else walking.train_config()
    tr = walking.train_walk(cfg, tc, encodings=1 if a.tiny else 4, progress=not a.tiny)
    curve = walking.period_curve(cfg, (250.0, 500.0))
    seconds = 2.0 if a.tiny else 10.0
    walk = walking.network_walk(cfg, tr.W, curve, RateSchedule.constant(250.0), seconds)
    out = a.out or tempfile.mkdtemp(prefix="cpgjax-gait-")
    r = preview.render(walk.commands, allbot.CONTROL_DT_S, out, name="learned_walk", width=160 if a.tiny else 480,
                       height=120 if a.tiny else 360, progress=not a.tiny)
    print(f"decoded error {walking.decoded_error(walk)[0]:.1f} deg; files: {r['files']}")
    return r


if __name__ == "__main__":
    main()
