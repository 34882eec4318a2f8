"""Stream a gait to the firmware stand-in (the relay firmware's logic on a pseudo-terminal) as to the robot.

    python examples/stream_to_standin.py           # 10 s of the walk gait
    python examples/stream_to_standin.py --tiny    # 1 s
"""
import argparse

from cpgjax.robot.emulator import Emulator
from cpgjax.robot.serial import Driver
from cpgjax.live.sources import GaitSource


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tiny", action="store_true")
    a = ap.parse_args(argv)
    with Emulator() as board:  # on the robot: Driver("/dev/ttyACM0") or Driver(None) to find the Arduino Mega
        with Driver(board.port, out=None) as d:
            stats = d.stream(GaitSource("walk", period_s=1.6), seconds=1.0 if a.tiny else 10.0)
        frames = len(board.history)
    s = stats.summary()
    print({k: s[k] for k in ("sent", "acked", "lost", "latency_ms_median")}, f"servo frames: {frames}")
    return {**s, "servo_frames": frames}


if __name__ == "__main__":
    main()
