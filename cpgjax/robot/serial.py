"""Host driver for the ALLBOT relay firmware over a serial port (pyserial), protocol in ``firmware/PROTOCOL.md``.

* :func:`find_port`: the Arduino Mega among ``serial.tools.list_ports`` (USB ids of the Arduino core's
  boards.txt; common clone chips as a fallback, with a warning).
* :class:`Link`: frames over one open port; a reader thread parses the device's frames and matches ACK/NACK
  and replies to the sequence numbers sent.
* :class:`Driver`: handshake and version check, then :meth:`Driver.stream` sends SET_ANGLES at the control
  rate (default 50 Hz) from an angle source (:mod:`cpgjax.live.sources`), logs every frame sent and
  acknowledged, detects a silent or unplugged board (``silence_s``, 0.4 s by default) and reconnects;
  Ctrl-C (or :meth:`Driver.request_stop`) sends STOP and closes cleanly. ``dry_run`` encodes and logs
  frames without a port.

Times are seconds (``time.monotonic``); angles are servo command degrees in library order (neutral 45).
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import serial as pyserial
from serial.tools import list_ports

from ..util.timing import frozen_heap, prompt_threads
from . import allbot, protocol as P


class LinkError(RuntimeError):
    """Base of the driver's errors: the message says what happened and on which port."""


class BoardNotFound(LinkError):
    pass


class HandshakeError(LinkError):
    pass


class LinkLost(LinkError):
    """The board went silent or the port closed (``reason``: "silent" or "closed")."""

    def __init__(self, msg: str, reason: str):
        super().__init__(msg)
        self.reason = reason


# ---------------------------------------------------------------------------------------------- discovery
def find_port(ports=None, *, warn=sys.stderr) -> str:
    """The serial device of the one Arduino Mega plugged in. ``ports``: ``list_ports.comports()`` entries
    (or look-alikes with ``device``, ``vid``, ``pid``, ``description``)."""
    ports = list(list_ports.comports() if ports is None else ports)
    ids = lambda p: (getattr(p, "vid", None), getattr(p, "pid", None))  # noqa: E731
    megas = [p for p in ports if ids(p) in allbot.MEGA_USB_IDS]
    clones = [p for p in ports if ids(p) in allbot.CLONE_USB_IDS]
    seen = ", ".join(f"{p.device} ({p.description}, {_vidpid(p)})" for p in ports) or "none"
    if len(megas) == 1:
        return megas[0].device
    if len(megas) > 1:
        raise BoardNotFound(f"{len(megas)} Arduino Megas found ({', '.join(p.device for p in megas)}): "
                            "pass --port to choose one")
    if len(clones) == 1:
        if warn:
            print(f"cpgjax: no genuine Arduino Mega found; using {clones[0].device} ({clones[0].description}, "
                  f"{_vidpid(clones[0])}), a USB-serial chip used by Mega clones", file=warn)
        return clones[0].device
    raise BoardNotFound(f"no Arduino Mega found (serial ports seen: {seen}); plug the ALLBOT in or pass --port")


def _vidpid(p) -> str:
    v, d = getattr(p, "vid", None), getattr(p, "pid", None)
    return f"{v:04x}:{d:04x}" if v is not None and d is not None else "no USB id"


# ---------------------------------------------------------------------------------------------- frame log
class FrameLog:
    """CSV log of every frame: ``t_s,dir,type,seq,info`` (``dir``: tx, rx, rx-reject, dry, note)."""

    def __init__(self, path=None):
        self.t0 = time.monotonic()
        self.path = path
        self._f = None  # opened at the first line: a port that fails to open leaves no header-only file
        self._lock = threading.Lock()

    def write(self, direction: str, ftype: str, seq, info="", t=None):
        if not self.path:
            return
        t = time.monotonic() if t is None else t
        with self._lock:
            if self._f is None:
                self._f = open(self.path, "w", buffering=1 << 16)
                self._f.write("t_s,dir,type,seq,info\n")
            self._f.write(f"{t - self.t0:.6f},{direction},{ftype},{'' if seq is None else seq},{info}\n")

    def close(self):
        with self._lock:
            if self._f:
                self._f.close()
            self._f = None
            self.path = None  # nothing is written after close


# ---------------------------------------------------------------------------------------------- link
@dataclass
class _Pending:
    t: float
    type: int
    event: threading.Event = field(default_factory=threading.Event)
    reply: P.Frame | None = None


class Link:
    """One open port: ``send`` frames, a reader thread parses replies and matches them by sequence number.

    ``on_ack(seq, type, t_sent, t_ack, flags, dropped)``, ``on_nack(seq, code, detail, type)``,
    ``on_event(code, detail, value)`` and ``on_reject(Reject)`` are called from the reader thread.
    ``dead``: the reason the port failed, or None. ``last_rx``: when the last byte came in.
    """

    def __init__(self, port: str, baud: int = allbot.BAUD, log: FrameLog | None = None, *, open_timeout=1.0):
        self.port, self.log = port, log or FrameLog()
        try:
            self.ser = pyserial.serial_for_url(port, baudrate=baud, timeout=0.005, write_timeout=open_timeout)
        except (pyserial.SerialException, OSError, ValueError) as e:
            raise LinkLost(f"cannot open serial port {port}: {e}", "closed") from None
        self.parser = P.Parser(accept=P.DEVICE_TYPES, frame_timeout=allbot.FRAME_TIMEOUT_MS / 1000.0)
        self.seq = 0
        self.tx_bytes = 0  # bytes written to the port so far
        self.pending: dict[int, _Pending] = {}
        self.lock = threading.Lock()
        self.dead: str | None = None
        self.last_rx = time.monotonic()
        self.on_ack = self.on_nack = self.on_event = self.on_reject = None
        self._run = True
        self._reader = threading.Thread(target=self._read_loop, name="cpgjax-serial-reader", daemon=True)
        self._reader.start()

    def send(self, ftype: int, payload: bytes = b"", info: str = "") -> int:
        return self._send(ftype, payload, info)[0]

    def _send(self, ftype: int, payload: bytes = b"", info: str = "") -> tuple[int, _Pending]:
        if self.dead:
            raise LinkLost(f"serial port {self.port} is closed: {self.dead}", "closed")
        with self.lock:
            seq = self.seq
            self.seq = (seq + 1) & 0xFF
            p = self.pending[seq] = _Pending(time.monotonic(), ftype)
        data = P.encode(ftype, seq, payload)
        try:
            self.ser.write(data)
        except (pyserial.SerialException, OSError) as e:
            self.dead = f"write failed: {e}"
            raise LinkLost(f"serial port {self.port} closed ({self.dead}): board unplugged?", "closed") from None
        self.tx_bytes += len(data)
        self.log.write("tx", P.TYPE_NAMES[ftype], seq, info, t=p.t)
        return seq, p

    def request(self, ftype: int, payload: bytes = b"", timeout: float = 0.5) -> P.Frame | None:
        """Send and wait for the answer with the same seq (ACK, NACK or a reply); None on timeout."""
        seq, p = self._send(ftype, payload)  # p, not a lookup: the answer may already have come and gone
        if not p.event.wait(timeout):
            with self.lock:  # unanswered: forget it (it must not count as an outstanding frame later)
                if self.pending.get(seq) is p:
                    del self.pending[seq]
            return None
        return p.reply

    def oldest_unanswered(self) -> float | None:
        with self.lock:
            return min((p.t for p in self.pending.values()), default=None)

    def _read_loop(self):
        while self._run:
            try:
                data = self.ser.read(max(1, self.ser.in_waiting))
            except (pyserial.SerialException, OSError, TypeError, AttributeError) as e:
                if self._run:
                    self.dead = f"read failed: {e}"
                return
            now = time.monotonic()
            if data:
                self.last_rx = now
            for item in self.parser.feed(data):
                if isinstance(item, P.Reject):
                    self.log.write("rx-reject", item.name, item.seq, f"detail={item.detail}", t=now)
                    if self.on_reject:
                        self.on_reject(item)
                else:
                    self._dispatch(item, now)

    def _dispatch(self, f: P.Frame, now: float):
        if f.type == P.EVENT:
            code, detail, value = P.parse_event(f.payload)
            self.log.write("rx", "EVENT", f.seq, f"code={code} detail={detail} value={value}", t=now)
            if self.on_event:
                self.on_event(code, detail, value)
            return
        with self.lock:
            p = self.pending.pop(f.seq, None)
        info = ""
        if f.type == P.ACK:
            acked, flags, dropped = P.parse_ack(f.payload)
            info = f"flags={flags} dropped={dropped}"
            if p is not None:
                info += f" latency_ms={(now - p.t) * 1e3:.3f}"
                if self.on_ack:
                    self.on_ack(f.seq, acked, p.t, now, flags, dropped)
        elif f.type == P.NACK:
            code, detail, ntype = P.parse_nack(f.payload)
            info = f"code={P.ERROR_NAMES.get(code, code)} detail={detail}"
            if self.on_nack:
                self.on_nack(f.seq if p is not None else None, code, detail, ntype)
        self.log.write("rx", f.name, f.seq, info, t=now)
        if p is not None:
            p.reply = f
            p.event.set()

    def close(self):
        # stop the reader before closing: a reader still in read() on a closed descriptor could read the next
        # port opened under the same descriptor number
        self._run = False
        try:
            self.ser.cancel_read()
        except Exception:  # noqa: BLE001 - a port that already failed
            pass
        self._reader.join(timeout=1.0)
        try:
            self.ser.close()
        except Exception:  # noqa: BLE001
            pass


# ---------------------------------------------------------------------------------------------- driver
@dataclass
class StreamStats:
    """Figures of one :meth:`Driver.stream` run (latencies in ms, from sending a frame to its ACK)."""

    sent: int = 0
    acked: int = 0
    nacked: int = 0
    clamped: int = 0
    latencies_ms: list = field(default_factory=list)
    late_ticks: int = 0
    max_lag_ms: float = 0.0
    compute_ms: list = field(default_factory=list)
    reconnects: int = 0
    link_losses: list = field(default_factory=list)  # (t, reason, detection delay s, message)
    watchdog_events: int = 0
    device_dropped_bytes: int = 0
    host_rejects: int = 0
    wall_s: float = 0.0
    stopped_by: str = ""

    @property
    def lost(self) -> int:
        return self.sent - self.acked - self.nacked

    def summary(self) -> dict:
        lat = np.asarray(self.latencies_ms) if self.latencies_ms else np.zeros(1)
        comp = np.asarray(self.compute_ms) if self.compute_ms else np.zeros(1)
        return dict(sent=self.sent, acked=self.acked, nacked=self.nacked, lost=self.lost, clamped=self.clamped,
                    latency_ms_median=float(np.median(lat)), latency_ms_p99=float(np.percentile(lat, 99)),
                    latency_ms_max=float(lat.max()), late_ticks=self.late_ticks, max_lag_ms=self.max_lag_ms,
                    source_ms_median=float(np.median(comp)), source_ms_max=float(comp.max()),
                    reconnects=self.reconnects, watchdog_events=self.watchdog_events,
                    device_dropped_bytes=self.device_dropped_bytes, host_rejects=self.host_rejects,
                    wall_s=self.wall_s, stopped_by=self.stopped_by)


class Driver:
    """Streams an angle source to the board. Use as a context manager, or call :meth:`close`.

    Args:
      port: serial device or pyserial URL; None finds the Arduino Mega (:func:`find_port`).
      rate_hz: control rate (SET_ANGLES per second).
      dry_run: no port: frames are encoded and logged (``dir`` = dry), nothing is sent.
      log: path of the CSV frame log (every frame sent and answered), or None.
      silence_s: no answer to a frame for this long -> the board is silent (detected within ``silence_s``
        plus one control tick).
      reconnect_s: how long to keep trying to reconnect after a lost link (0: raise at once).
      boot_s: how long the handshake retries HELLO (an Arduino resets when its port opens: ~1.6 s).
      out: where status messages go.
    """

    def __init__(self, port: str | None = None, *, baud: int = allbot.BAUD, rate_hz: float = 50.0,
                 dry_run: bool = False, log=None, silence_s: float = 0.4, reconnect_s: float = 10.0,
                 boot_s: float = 3.0, out=sys.stderr):
        if not 1.0 <= rate_hz <= 200.0:
            raise ValueError(f"rate_hz = {rate_hz}: expected 1..200 Hz (the board's servo frame is 50 Hz)")
        if not silence_s > 0:
            raise ValueError(f"silence_s = {silence_s} must be > 0")
        self.port = port if (port or dry_run) else find_port(warn=out)
        self.baud, self.rate_hz, self.dry_run = baud, float(rate_hz), dry_run
        self.silence_s, self.reconnect_s, self.boot_s, self.out = silence_s, reconnect_s, boot_s, out
        self.log = FrameLog(log)
        self.link: Link | None = None
        self.hello: P.Hello | None = None
        self.stats = StreamStats()
        self._stop = threading.Event()
        self._resync = threading.Event()  # the board rebooted or lost its session
        self._events: list = []

    # ------------------------------------------------------------ connection
    def _say(self, msg: str):
        if self.out:
            print(f"cpgjax deploy: {msg}", file=self.out, flush=True)
        self.log.write("note", "", None, msg.replace(",", ";"))

    def connect(self) -> P.Hello | None:
        """Open the port and handshake: HELLO until HELLO_REPLY (for ``boot_s``), then check the version."""
        if self.dry_run:
            self._say("dry run: no port opened; frames are logged, not sent")
            return None
        if self.link is not None:  # a new session replaces the old one (one reader per port)
            self.link.close()
            self.link = None
        link = Link(self.port, self.baud, self.log)
        deadline = time.monotonic() + self.boot_s
        reply = None
        while reply is None and time.monotonic() < deadline and not link.dead:
            reply = link.request(P.HELLO, bytes((P.PROTOCOL_VERSION,)), timeout=0.25)
        if reply is None:
            link.close()
            why = link.dead or f"no HELLO_REPLY within {self.boot_s:.1f} s"
            raise HandshakeError(f"no relay firmware answering on {self.port}: {why} "
                                 f"(is firmware/allbot_relay flashed, and the baud rate {self.baud}?)")
        if reply.type == P.NACK:
            code, detail, _ = P.parse_nack(reply.payload)
            link.close()
            raise HandshakeError(f"board on {self.port} refused the handshake: {P.ERROR_NAMES.get(code, code)} "
                                 f"(firmware protocol version {detail}, host {P.PROTOCOL_VERSION}): "
                                 "reflash firmware/allbot_relay from this cpgjax")
        hello = P.Hello.unpack(reply.payload)
        if hello.protocol != P.PROTOCOL_VERSION or hello.n_servos != P.N_SERVOS:
            link.close()
            raise HandshakeError(f"board on {self.port} speaks protocol {hello.protocol} with {hello.n_servos} "
                                 f"servos; this host speaks {P.PROTOCOL_VERSION} with {P.N_SERVOS}")
        link.on_ack, link.on_nack, link.on_event, link.on_reject = self._on_ack, self._on_nack, self._on_event, \
            self._on_reject
        self.link, self.hello = link, hello
        self._resync.clear()
        self._say(f"connected to {self.port}: firmware {hello.firmware[0]}.{hello.firmware[1]}, protocol "
                  f"{hello.protocol}, watchdog {hello.watchdog_ms} ms, slew {hello.slew_deg_s} deg/s")
        return hello

    def _on_ack(self, seq, acked, t_sent, t_ack, flags, dropped):
        if acked == P.SET_ANGLES:
            self.stats.acked += 1
            self.stats.latencies_ms.append((t_ack - t_sent) * 1e3)
            self.stats.clamped += bool(flags & P.ACK_CLAMPED)
        self.stats.device_dropped_bytes += dropped

    def _on_nack(self, seq, code, detail, ntype):
        if seq is not None and ntype == P.SET_ANGLES:
            self.stats.nacked += 1
        if code == P.NO_SESSION:
            self._resync.set()
        self._events.append(("nack", code, detail))

    def _on_event(self, code, detail, value):
        if code == P.EV_BOOT:
            self._resync.set()
        elif code == P.EV_WATCHDOG:
            self.stats.watchdog_events += 1
        self._events.append(("event", code, value))

    def _on_reject(self, rej):
        self.stats.host_rejects += 1

    def _check_link(self, now: float):
        link = self.link
        if link is None:
            return
        if link.dead:
            raise LinkLost(f"serial port {self.port} closed ({link.dead}): board unplugged?", "closed")
        oldest = link.oldest_unanswered()
        if oldest is not None and now - oldest > self.silence_s:
            raise LinkLost(f"board on {self.port} silent: no answer for {now - oldest:.2f} s", "silent")

    def _reconnect(self, err: LinkLost, t_fail: float):
        self.stats.link_losses.append((t_fail, err.reason, str(err)))
        self._say(f"{err}")
        if self.link:
            self.link.close()
            self.link = None
        if self.reconnect_s <= 0:
            raise err
        deadline = time.monotonic() + self.reconnect_s
        while not self._stop.is_set():
            try:
                self.connect()
                self.stats.reconnects += 1
                self._say(f"reconnected after {time.monotonic() - t_fail:.2f} s")
                return
            except LinkError as e:
                if time.monotonic() > deadline:
                    raise LinkLost(f"{err}; gave up reconnecting after {self.reconnect_s:.1f} s ({e})",
                                   err.reason) from None
                time.sleep(0.2)

    # ------------------------------------------------------------ streaming
    def request_stop(self):
        """Ask a running :meth:`stream` to end (sends STOP): the API twin of Ctrl-C."""
        self._stop.set()

    def stream(self, source, seconds: float | None = None, *, on_tick=None, keys=None) -> StreamStats:
        """Send ``source.next(dt)`` (degrees ``(8,)``) at ``rate_hz`` for ``seconds`` (None: until the source
        ends, :meth:`request_stop`, ``q`` or Ctrl-C). ``on_tick(k, t, angles)`` runs after each frame.
        ``keys``: a :class:`KeyReader` whose keys change the source's speed live (``+``/``-``), stop (``q``).
        While it streams, the process's threads take turns every 0.5 ms (``util.timing.prompt_threads``), so that
        the link's reader thread does not hold a frame back, and the garbage collector leaves the heap that was
        there at the start alone (``util.timing.frozen_heap``), so that no full collection stalls the stream."""
        with prompt_threads(), frozen_heap():
            return self._stream(source, seconds, on_tick=on_tick, keys=keys)

    def _stream(self, source, seconds, *, on_tick, keys) -> StreamStats:
        if self.link is None and not self.dry_run:
            self.connect()
        dt = 1.0 / self.rate_hz
        st = self.stats
        t0 = time.monotonic()
        k = 0
        try:
            while not self._stop.is_set():
                if seconds is not None and k * dt >= seconds - 1e-9:
                    st.stopped_by = "duration"
                    break
                if keys is not None:
                    for ch in keys.poll():
                        self._key(ch, source)
                if self._stop.is_set():
                    break
                due = t0 + k * dt
                now = time.monotonic()
                if due > now:
                    time.sleep(due - now)
                now = time.monotonic()
                lag = (now - due) * 1e3
                st.max_lag_ms = max(st.max_lag_ms, lag)
                if lag > dt * 1e3:
                    st.late_ticks += 1
                try:
                    self._check_link(now)
                    if self._resync.is_set():
                        raise LinkLost(f"board on {self.port} rebooted or lost its session", "reset")
                except LinkLost as e:
                    self._reconnect(e, now)
                    t0 = time.monotonic() - k * dt  # resume the schedule from here
                    continue
                tc = time.perf_counter()
                try:
                    angles = np.asarray(source.next(dt), np.float64)
                except StopIteration:
                    st.stopped_by = "source ended"
                    break
                st.compute_ms.append((time.perf_counter() - tc) * 1e3)
                payload = P.set_angles_payload(angles)
                info = " ".join(f"{a:.1f}" for a in angles)
                if self.dry_run:
                    self.log.write("dry", "SET_ANGLES", k & 0xFF, info)
                else:
                    try:
                        self.link.send(P.SET_ANGLES, payload, info)
                    except LinkLost as e:
                        self._reconnect(e, time.monotonic())
                        t0 = time.monotonic() - k * dt
                        continue
                st.sent += 1
                if on_tick:
                    on_tick(k, k * dt, angles)
                k += 1
            if self._stop.is_set() and not st.stopped_by:
                st.stopped_by = "request"
        except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM / SIGHUP under cpgjax.util.signals.as_interrupt
            from ..util.signals import signame

            st.stopped_by = signame(e)
            self._say(f"{st.stopped_by}: sending STOP")
        finally:
            st.wall_s = time.monotonic() - t0
            self._drain(0.25)
        return st

    def _key(self, ch: str, source):
        if ch in "+=":
            source.speed_up(1.1)
            self._say(f"faster: {source.describe()}")
        elif ch in "-_":
            source.speed_up(1 / 1.1)
            self._say(f"slower: {source.describe()}")
        elif ch in "qs":
            self._say("stop key")
            self.stats.stopped_by = "key"
            self._stop.set()

    def _drain(self, timeout: float):
        """Wait for the answers still due (they count in the stats)."""
        if self.link is None:
            return
        end = time.monotonic() + timeout
        while time.monotonic() < end and self.link.oldest_unanswered() is not None and not self.link.dead:
            time.sleep(0.005)

    def stop(self) -> bool:
        """Send STOP (neutral pose, hold) and wait for its ACK (True when acknowledged)."""
        if self.link is None or self.link.dead:
            return False
        try:
            r = self.link.request(P.STOP, b"", timeout=0.5)
        except LinkLost:
            return False
        ok = r is not None and r.type == P.ACK
        self._say("STOP acknowledged: servos to neutral" if ok else "STOP not acknowledged")
        return ok

    def status(self) -> P.Status | None:
        r = self.link.request(P.STATUS, b"", timeout=0.5) if self.link else None
        return P.Status.unpack(r.payload) if r is not None and r.type == P.STATUS_REPLY else None

    def close(self, stop: bool = True):
        if stop:
            self.stop()
        if self.link:
            self.link.close()
            self.link = None
        self.log.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class KeyReader:
    """Non-blocking single keys from a terminal (cbreak mode while open); nothing when stdin is not a tty."""

    def __init__(self, stream=sys.stdin):
        self.stream, self._old = stream, None
        self.active = hasattr(stream, "isatty") and stream.isatty()
        if self.active:
            import termios
            import tty
            self._old = termios.tcgetattr(stream.fileno())
            tty.setcbreak(stream.fileno())

    def poll(self) -> str:
        if not self.active:
            return ""
        import select
        out = ""
        while select.select([self.stream], [], [], 0)[0]:
            ch = self.stream.read(1)
            if not ch:
                break
            out += ch
        return out

    def close(self):
        if self._old is not None:
            import termios
            termios.tcsetattr(self.stream.fileno(), termios.TCSADRAIN, self._old)
            self._old = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
