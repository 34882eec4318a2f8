"""The relay firmware in the loop: builds ``firmware/allbot_relay`` (arduino-mk) and ``firmware/simavr``
(the harness), runs the firmware on simavr's ATmega2560 with UART0 on a pseudo-terminal, and collects the
servo pulse widths the harness measures on the 8 pins.

    with SimAVR() as board:          # builds if needed; board.port is the pty to open
        Driver(board.port).stream(...)
        board.widths_us()            # the latest pulse width per servo

``python -m cpgjax.robot.simavr [--firmware DIR]`` starts one and prints its port, for ``cpgjax deploy --port``
(SIGTERM, SIGHUP and Ctrl-C end it and its harness). Needs the firmware sources (the ``firmware/`` folder of a
checkout; from an installed package point at one with ``--firmware`` or ``$CPGJAX_FIRMWARE``) and Debian's gcc-avr, avr-libc, arduino-core-avr, arduino-mk, simavr,
libsimavr-dev, libelf-dev.
"""
from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import threading
import time

import numpy as np

from . import allbot
from .firmware import MEGA_PIN_PORTS, ROOT

TOOLS = ("avr-gcc", "simavr")


def use_firmware(folder) -> None:
    """Point the module at a firmware folder (``allbot_relay/`` and ``simavr/`` inside; the ``firmware/`` of a
    cpgjax checkout). Default: ``$CPGJAX_FIRMWARE``, else the checkout this module runs from."""
    global FIRMWARE, SKETCH, HARNESS_DIR, ELF, HARNESS
    FIRMWARE = pathlib.Path(folder).expanduser().resolve()
    SKETCH = FIRMWARE / "allbot_relay"
    HARNESS_DIR = FIRMWARE / "simavr"
    ELF = SKETCH / "build-mega-atmega2560" / "allbot_relay.elf"
    HARNESS = HARNESS_DIR / "harness"


use_firmware(os.environ.get("CPGJAX_FIRMWARE") or ROOT / "firmware")


def missing_tools() -> list[str]:
    """What is missing to build and run the firmware in the loop (empty when all is there)."""
    miss = [t for t in TOOLS if shutil.which(t) is None]
    for path, pkg in ((pathlib.Path("/usr/share/arduino/Arduino.mk"), "arduino-mk"),
                      (pathlib.Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino"), "arduino-core-avr"),
                      (pathlib.Path("/usr/include/simavr/sim_avr.h"), "libsimavr-dev")):
        if not path.exists():
            miss.append(pkg)
    if not SKETCH.exists() or not HARNESS_DIR.exists():
        miss.append(f"the firmware sources in {FIRMWARE} (allbot_relay/ and simavr/: the firmware/ folder of a "
                    "cpgjax checkout; point at it with --firmware DIR or $CPGJAX_FIRMWARE)")
    return miss


def build() -> None:
    """``make`` the firmware and the harness (incremental)."""
    for d in (SKETCH, HARNESS_DIR):
        _make(["-C", str(d)], d)


def _make(args, what):
    r = subprocess.run(["make", *args], capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"building {what} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")


def build_variant(out_dir, **config) -> pathlib.Path:
    """Build the firmware with another configuration (``firmware.config_h(**config)``, e.g. offsets and
    joint limits) into ``out_dir``; returns the .elf. For tests of the offsets and the clamp."""
    from .firmware import config_h

    out_dir = pathlib.Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = out_dir / "config.h"
    cfg.write_text(config_h(**config))
    _make(["-C", str(SKETCH), f"RELAY_CONFIG={cfg}", f"OBJDIR={out_dir / 'build'}"], f"{SKETCH} ({cfg})")
    _make(["-C", str(HARNESS_DIR)], HARNESS_DIR)
    return out_dir / "build" / "allbot_relay.elf"


#: one byte on the UART at the relay's baud rate (8N1: 10 bits), us
BYTE_US = 10e6 / allbot.BAUD


def byte_arrivals_us(chunks, byte_ends, byte_us: float = 0.0) -> np.ndarray:
    """When the host's byte number ``e - 1`` (for each ``e`` of ``byte_ends``, counted from the first byte of
    ``chunks``) had entered the board, from the chunks the harness handed to the UART ``[(sim_us, n_bytes)]``:
    its chunk's time plus ``byte_us`` per byte up to it in that chunk (0: the chunk's time; ``BYTE_US``: when
    the UART had clocked it in). ``(len(byte_ends),)`` simulated us."""
    n = np.array([b for _, b in chunks], np.int64)
    t = np.array([t for t, _ in chunks], np.float64)
    ends = np.cumsum(n)
    e = np.asarray(byte_ends, np.int64)
    if e.size and (not ends.size or e.max() > ends[-1]):
        raise ValueError(f"{ends[-1] if ends.size else 0} bytes reached the board, byte {e.max()} asked for")
    k = np.searchsorted(ends, e)  # the chunk holding byte e - 1
    return t[k] + (e - (ends[k] - n[k])) * byte_us


def pin_spec() -> str:
    return ",".join(f"{MEGA_PIN_PORTS[p][0]}{MEGA_PIN_PORTS[p][1]}" for p in allbot.PINS)


class SimAVR:
    """A running harness. ``pulses``: list of ``(servo, rise_us, width_us)`` in simulated time; ``received``:
    ``(sim_us, n_bytes)`` of every chunk of host bytes handed to the UART (at the simulated time the chunk
    reached the pty, whatever the simulation's lag); ``sent``: ``(sim_us, bytes)`` the firmware sent;
    ``sim_wall``: the harness's ``(simulated us, wall us)`` once a second.

    ``schedule``: ``[(sim_us, bytes)]``, the host's bytes handed to the UART at those simulated times instead
    of any from the pty (the firmware's behaviour for designed arrival times, independent of the machine's
    load), with ``until_us`` the simulated time at which the harness ends; ``realtime=False`` lets the
    simulation run as fast as it can. :meth:`wait` waits for the end."""

    def __init__(self, *, link: str | None = None, do_build: bool = True, elf=None, schedule=None,
                 until_us: float | None = None, realtime: bool = True):
        if do_build and elf is None:
            build()
        cmd = [str(HARNESS), str(elf or ELF), "--pins", pin_spec()] + (["--link", link] if link else [])
        self._sched_file = None
        if schedule is not None:
            import tempfile

            last = -1
            for t, data in schedule:
                if t < last:
                    raise ValueError(f"schedule: chunk at {t} us before the one at {last} us (times must not "
                                     "decrease)")
                if not 0 < len(data) <= 256:
                    raise ValueError(f"schedule: chunk at {t} us has {len(data)} bytes (1..256)")
                last = t
            with tempfile.NamedTemporaryFile("w", suffix=".sched", delete=False) as f:
                f.writelines(f"{int(round(t))} {bytes(data).hex()}\n" for t, data in schedule)
            self._sched_file = f.name
            cmd += ["--schedule", f.name]
        if until_us is not None:
            cmd += ["--until", str(int(until_us))]
        if not realtime:
            cmd.append("--no-realtime")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self.pulses: list = []
        self.sim_wall: list = []
        self.received: list = []
        self.sent: list = []
        self._lock = threading.Lock()
        line = ""
        t_end = time.monotonic() + 10
        while not line.startswith("PTY ") and time.monotonic() < t_end:
            line = self.proc.stdout.readline()
            if not line and self.proc.poll() is not None:
                raise RuntimeError(f"simavr harness exited: {self.proc.stderr.read()}")
        self.slave = line.split()[1]
        self.port = link or self.slave
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            if line.startswith("P "):
                _, i, t, w = line.split()
                with self._lock:
                    self.pulses.append((int(i), float(t), float(w)))
            elif line.startswith("R "):
                _, t, n = line.split()
                with self._lock:
                    self.received.append((float(t), int(n)))
            elif line.startswith("T "):
                self.sim_wall.append(tuple(int(x) for x in line.split()[1:]))
            elif line.startswith("O "):
                _, t, h = line.split()
                with self._lock:
                    self.sent.append((float(t), bytes.fromhex(h)))

    def received_bytes(self) -> int:
        """How many of the host's bytes the firmware's UART has been handed so far."""
        with self._lock:
            return sum(n for _, n in self.received)

    def wait_received(self, n_bytes: int, timeout_s: float = 30.0) -> None:
        """Wait until the UART has been handed ``n_bytes`` of the host's bytes in all (a simulation behind the
        wall clock catches up with the host); a clear error after ``timeout_s`` names the real-time factor."""
        end = time.monotonic() + timeout_s
        while self.received_bytes() < n_bytes:
            if time.monotonic() > end or self.proc.poll() is not None:
                sw = self.sim_wall[-1] if self.sim_wall else None
                raise TimeoutError(f"the simulated board took {self.received_bytes()} of the host's {n_bytes} bytes "
                                   f"in {timeout_s:.0f} s (last simulated/wall us: {sw}; harness "
                                   f"{'ended' if self.proc.poll() is not None else 'running'})")
            time.sleep(0.01)

    def settle(self, link, timeout_s: float = 30.0) -> None:
        """After a stream on ``link`` (a :class:`cpgjax.robot.serial.Link` on this board's port): wait until the
        UART has every byte the host wrote and the host has every answer due (a board behind the wall clock on a
        loaded machine answers late, past the stream's own short drain; those answers still count in its stats)."""
        self.wait_received(link.tx_bytes, timeout_s)
        end = time.monotonic() + timeout_s
        while link.oldest_unanswered() is not None and not link.dead:
            if time.monotonic() > end:
                raise TimeoutError(f"the simulated board left a frame unanswered for {timeout_s:.0f} s")
            time.sleep(0.01)

    def wait(self, timeout_s: float = 300.0) -> None:
        """Wait for the harness to end (``until_us``) and its output to be read."""
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"the simulated board did not reach its end in {timeout_s:.0f} s "
                               f"(last simulated/wall us: {self.sim_wall[-1] if self.sim_wall else None})") from None
        self._reader.join(timeout=10)
        if self.proc.returncode:
            raise RuntimeError(f"simavr harness failed ({self.proc.returncode}): {self.proc.stderr.read()[-2000:]}")

    def snapshot(self) -> np.ndarray:
        """All pulses so far, ``(n, 3)``: servo, rise time (us, simulated), width (us)."""
        with self._lock:
            return np.array(self.pulses, np.float64).reshape(-1, 3)

    def widths_us(self) -> np.ndarray:
        """The latest pulse width of each servo ``(8,)``."""
        p = self.snapshot()
        return np.array([p[p[:, 0] == i][-1, 2] for i in range(len(allbot.PINS))])

    def now_us(self) -> float:
        p = self.snapshot()
        return float(p[-1, 1]) if p.size else 0.0

    def close(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        if self._sched_file:
            os.unlink(self._sched_file)
            self._sched_file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def main(argv=None) -> int:
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m cpgjax.robot.simavr", description="run the relay firmware on "
                                 "simavr and print its serial port", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--firmware", default=str(FIRMWARE), help="the firmware folder (allbot_relay/, simavr/) of a "
                    "cpgjax checkout; also $CPGJAX_FIRMWARE")
    a = ap.parse_args(argv)
    use_firmware(a.firmware)
    miss = missing_tools()
    if miss:
        print(f"cannot run the firmware in the loop: missing {', '.join(miss)}", file=sys.stderr)
        return 2
    from ..util.signals import as_interrupt

    with as_interrupt():  # SIGTERM / SIGHUP as Ctrl-C: the harness child is ended on the way out
        try:
            with SimAVR() as b:
                print(f"relay firmware running on simavr; serial port: {b.port}  (Ctrl-C to stop)", flush=True)
                b.proc.wait()
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
