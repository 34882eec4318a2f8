"""A Python stand-in for the relay firmware, on a pseudo-terminal pair.

:class:`RelayCore` is the firmware's state machine (``firmware/allbot_relay/allbot_relay.ino``) without I/O:
the same parser (:class:`~cpgjax.robot.protocol.Parser`), clamp, 20 ms servo frames with the slew limit and the
frame lock (:meth:`RelayCore._lock_on_frame`),
flips/offsets/pulse widths of :mod:`cpgjax.robot.servo`, watchdog and stop latch. :class:`Emulator` serves
it on a pty (``emulator.port`` is the path a host opens, optionally a stable symlink ``link``), records
every servo frame it would output, and can play a silent or unplugged board for tests. ``deploy --simulate``
feeds the recorded angles into the MuJoCo model.

Times are seconds on ``time.monotonic`` (or an injected clock); angles are command degrees (neutral 45).
"""
from __future__ import annotations

import os
import select
import threading
import time
import tty
from dataclasses import dataclass

import numpy as np

from . import allbot, protocol as P, servo


#: the frame lock re-centres at once on this many SET_ANGLES in a row landing within 4 ms of the update (the
#: firmware's ``LOCK_LATE_RUN``, checked against allbot_relay.ino by the tests)
LOCK_LATE_RUN = 2


@dataclass(frozen=True)
class RelayConfig:
    """What the firmware is built with (``firmware/allbot_relay/config.h`` comes from the same constants)."""

    watchdog_ms: int = allbot.WATCHDOG_MS
    slew_deg_s: int = allbot.SLEW_DEG_S
    frame_timeout_ms: int = allbot.FRAME_TIMEOUT_MS
    limits_deg: tuple = allbot.JOINT_LIMITS_DEG
    flipped: tuple = tuple(bool(f) for f in allbot.FLIPPED)
    offsets_deg: tuple = tuple(float(o) for o in allbot.OFFSETS_DEG)
    neutral_deg: float = allbot.NEUTRAL_DEG
    firmware: tuple = allbot.FIRMWARE_VERSION
    servo_frame_s: float = allbot.SERVO_FRAME_MS / 1000.0

    def hello(self) -> P.Hello:
        return P.Hello(P.PROTOCOL_VERSION, tuple(self.firmware), P.N_SERVOS, self.watchdog_ms, self.slew_deg_s,
                       tuple(self.flipped), self.neutral_deg, tuple(tuple(x) for x in self.limits_deg),
                       tuple(self.offsets_deg))


class RelayCore:
    """The firmware's logic. ``receive(data, now)`` and ``tick(now)`` return the bytes it would send."""

    def __init__(self, config: RelayConfig = RelayConfig(), now: float = 0.0):
        self.cfg = config
        self._now = now
        self.parser = P.Parser(accept=P.HOST_TYPES, frame_timeout=config.frame_timeout_ms / 1000.0,
                               clock=lambda: self._now)
        self.neutral = int(P.to_tenths(config.neutral_deg))  # tenths of a degree, as in the firmware
        self.target, self.current = np.full(P.N_SERVOS, self.neutral), np.full(P.N_SERVOS, self.neutral)
        self.lo, self.hi = P.to_tenths(config.limits_deg).T
        self.session, self.state = False, P.ST_IDLE
        self.last_valid = now
        self.next_frame = now
        # the frame lock, as in the firmware: the servo frames follow the host's SET_ANGLES
        self.last_update = now
        self.arrivals, self.single_run, self.idle_frames, self.late_run = 0, 0, 255, 0
        self._extra, self._restart_next = 0.0, None
        self._due: list = []  # servo frames run but not yet returned by tick()
        self.watchdog_trips = 0
        self._dropped_reported = 0
        self._event_seq = 0
        self.frames: list = []  # every valid frame handled: (now, Frame)
        self.out = bytearray()
        self._send(P.EVENT, self._next_event_seq(), P.event_payload(P.EV_BOOT, *config.firmware))

    # ---------------------------------------------------------------- outgoing
    def _next_event_seq(self) -> int:
        s = self._event_seq
        self._event_seq = (s + 1) & 0xFF
        return s

    def _send(self, ftype, seq, payload=b""):
        self.out += P.encode(ftype, seq, payload)

    def _ack(self, seq, ftype, flags=0):
        d = self.parser.dropped_bytes - self._dropped_reported
        self._dropped_reported = self.parser.dropped_bytes
        self._send(P.ACK, seq, P.ack_payload(ftype, flags, d))

    def _flush(self) -> bytes:
        b = bytes(self.out)
        self.out.clear()
        return b

    # ---------------------------------------------------------------- incoming
    def receive(self, data: bytes, now: float) -> bytes:
        self._advance(now)
        self._run_frames(now, before=True)  # the updates due before these bytes (the firmware runs them as they fall due)
        self._process(self.parser.feed(data), now)
        return self._flush()

    def _process(self, items, now):
        for item in items:
            if isinstance(item, P.Reject):
                self._send(P.NACK, item.seq, P.nack_payload(item.code, item.detail, 0))
            else:
                self._handle(item, now)

    def _handle(self, f: P.Frame, now: float):
        self.frames.append((now, f))
        self.last_valid = now
        if f.type == P.HELLO:
            if f.payload[0] != P.PROTOCOL_VERSION:
                self._send(P.NACK, f.seq, P.nack_payload(P.BAD_VERSION, P.PROTOCOL_VERSION, f.type))
                return
            self.session, self.state = True, P.ST_IDLE
            self._send(P.HELLO_REPLY, f.seq, self.cfg.hello().pack())
        elif f.type == P.PING:
            self._ack(f.seq, f.type)
        elif f.type == P.STATUS:
            self._send(P.STATUS_REPLY, f.seq, self.status().pack())
        elif f.type == P.STOP:
            self.target[:] = self.neutral
            self.state = P.ST_STOPPED
            self._ack(f.seq, f.type)
        elif f.type == P.SET_ANGLES:
            if not self.session:
                self._send(P.NACK, f.seq, P.nack_payload(P.NO_SESSION, 0, f.type))
                return
            if self.state == P.ST_STOPPED:
                self._send(P.NACK, f.seq, P.nack_payload(P.STOPPED, 0, f.type))
                return
            a = P.parse_tenths(f.payload)
            c = np.clip(a, self.lo, self.hi)
            flags = (P.ACK_CLAMPED if (c != a).any() else 0) | (P.ACK_RESUMED if self.state == P.ST_WATCHDOG else 0)
            self.target = c
            self.state = P.ST_RUNNING
            self._lock_on_frame(now)
            self._ack(f.seq, f.type, flags)

    # ---------------------------------------------------------------- frame lock
    def _lock_on_frame(self, now: float):
        """A SET_ANGLES arrived: keep the servo frames in step with the host's, so that each lands half a frame
        before an update and none races a frame boundary (the firmware's ``lock_on_frame``). A new stream (none
        for 3 frames) updates at once and puts the next update a frame and a half after this arrival; then each
        frame is stretched or shrunk by an eighth of the phase error (-80 us .. +1 ms), or re-centred at once when
        a second frame in a row lands within 4 ms of the update (``LOCK_LATE_RUN``; one alone is a host hiccup).
        Other host rates leave the frames as they are."""
        F = self.cfg.servo_frame_s
        since = now - self.last_update
        self.arrivals += 1
        if self.idle_frames >= 3:
            self.next_frame = now
            self._restart_next = now + 1.5 * F
            self.idle_frames = self.single_run = self.late_run = 0
            return
        if self.arrivals != 1 or self.single_run < 2 or since >= F:
            return
        e = since - F / 2
        self.late_run = min(self.late_run + 1, 255) if since > F - 0.004 else 0
        self._extra = e if self.late_run >= LOCK_LATE_RUN else float(np.clip(e / 8, -80e-6, 1e-3))

    def _lock_on_update(self):
        self.single_run = min(self.single_run + 1, 255) if self.arrivals == 1 else 0
        self.idle_frames = min(self.idle_frames + 1, 255) if self.arrivals == 0 else 0
        self.arrivals = 0

    def _run_frames(self, now: float, before: bool = False):
        """Every servo frame update due by ``now`` (``before``: strictly before it): the slew step, then the
        frame lock's bookkeeping."""
        step = servo.slew_step_tenths(self.cfg.slew_deg_s, self.cfg.servo_frame_s)
        while self.next_frame < now or (self.next_frame == now and not before):
            t = self.next_frame
            self.current = servo.slew_tenths(self.current, self.target, step)
            self._due.append((t, P.from_tenths(self.current)))
            self.last_update = t
            self._lock_on_update()
            if self._restart_next is not None:
                self.next_frame, self._restart_next = self._restart_next, None
            else:
                self.next_frame = t + self.cfg.servo_frame_s + self._extra
            self._extra = 0.0

    def status(self) -> P.Status:
        r = self.parser.rejects
        return P.Status(self.parser.frames_ok, self.parser.dropped_bytes, r.get(P.BAD_CRC, 0),
                        r.get(P.BAD_LENGTH, 0), r.get(P.BAD_TYPE, 0), r.get(P.TRUNCATED, 0), self.watchdog_trips,
                        self.state, int(self.session), tuple(P.from_tenths(self.current)))

    # ---------------------------------------------------------------- time
    def _advance(self, now: float):
        self._now = now
        if self.state == P.ST_RUNNING and now - self.last_valid > self.cfg.watchdog_ms / 1000.0:
            self.target[:] = self.neutral
            self.state = P.ST_WATCHDOG
            self.watchdog_trips += 1
            ms = int((now - self.last_valid) * 1000)
            self._send(P.EVENT, self._next_event_seq(), P.event_payload(P.EV_WATCHDOG, 0, ms))

    def tick(self, now: float) -> tuple[bytes, list]:
        """Advance to ``now``: partial-frame timeouts, the watchdog, and every 20 ms servo frame due.
        Returns ``(bytes to send, [(t, angles_deg (8,)), ...] one per servo frame)``."""
        self._advance(now)
        if self.parser.buf:  # a partial frame may have timed out
            self._process(self.parser.feed(b""), now)
        self._run_frames(now)
        frames, self._due = self._due, []
        return self._flush(), frames

    def written(self) -> np.ndarray:
        """Angles written to the servos now (degrees, after flips and offsets)."""
        return servo.written_angles(P.from_tenths(self.current), flipped=np.array(self.cfg.flipped),
                                    offsets=np.array(self.cfg.offsets_deg))

    def pulses_us(self) -> np.ndarray:
        return servo.pulse_us(self.written())


class Emulator:
    """Serves a :class:`RelayCore` on a pty in a background thread (start with ``with Emulator() as emu``).

    ``port``: the slave path to open (``link``: a symlink to it, stable across :meth:`restart`).
    ``history``: ``[(t, angles_deg)]`` of every 20 ms servo frame. ``on_frame(t, angles)`` is called for each.
    Test hooks: :meth:`go_silent` (the board stops answering), :meth:`unplug` (the pty closes),
    :meth:`restart` (a reset board on the same link), :meth:`inject` (raw bytes to the host).
    """

    def __init__(self, config: RelayConfig = RelayConfig(), *, link: str | None = None, on_frame=None,
                 clock=time.monotonic):
        self.cfg, self.link, self.on_frame, self.clock = config, link, on_frame, clock
        self.history: list = []
        self._lock = threading.Lock()
        self._thread = None
        self._silent = False
        self._open()

    def _open(self):
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.slave_path = os.ttyname(self._slave)
        if self.link:
            tmp = self.link + ".tmp"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.slave_path, tmp)
            os.replace(tmp, self.link)
        self.core = RelayCore(self.cfg, now=self.clock())
        self._pending = self.core._flush()  # the boot EVENT
        self._run = True

    @property
    def port(self) -> str:
        return self.link or self.slave_path

    def start(self) -> "Emulator":
        self._thread = threading.Thread(target=self._loop, name="cpgjax-emulator", daemon=True)
        self._thread.start()
        return self

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    def _write(self, data: bytes):
        if data and not self._silent:
            try:
                os.write(self.master, data)
            except (BlockingIOError, OSError):
                pass  # nobody reading: a real UART drops the bytes too

    def _loop(self):
        self._write(self._pending)
        while self._run:
            try:
                r, _, _ = select.select([self.master], [], [], 0.002)
            except (OSError, ValueError):
                return
            now = self.clock()
            with self._lock:
                if r:
                    try:
                        data = os.read(self.master, 4096)
                    except BlockingIOError:
                        data = b""
                    except OSError:  # EIO: the host side is not open; keep serving
                        data = b""
                        time.sleep(0.005)
                    if data and not self._silent:
                        self._write(self.core.receive(data, now))
                out, frames = self.core.tick(now)
                self._write(out)
                for t, a in frames:
                    self.history.append((t, a))
                    if self.on_frame:
                        self.on_frame(t, a)

    def inject(self, data: bytes):
        with self._lock:
            os.write(self.master, data)

    def go_silent(self, silent: bool = True):
        """The board stops (or resumes) answering: it still runs its watchdog, as a hung link would."""
        self._silent = silent

    def received(self, ftype: int | None = None) -> list:
        """Valid frames handled so far ``[(t, Frame)]``, optionally of one type."""
        with self._lock:
            return [(t, f) for t, f in self.core.frames if ftype is None or f.type == ftype]

    def _stop_thread(self):
        self._run = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None

    def unplug(self):
        """The USB cable is pulled: the pty closes (the host's reads and writes fail)."""
        self._stop_thread()
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.link and os.path.lexists(self.link):
            os.unlink(self.link)

    def restart(self):
        """Plugged in again: a freshly booted board (no session) on a new pty, at the same ``link``."""
        self.unplug()
        self._silent = False
        self._open()
        self.start()

    def close(self):
        self.unplug()
