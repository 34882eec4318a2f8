"""The cpgjax serial protocol between the host and the ALLBOT relay firmware (``firmware/PROTOCOL.md``).

A frame is ``START | type | seq | len | payload[len] | crc_hi | crc_lo``: ``START = 0xA5``; ``crc`` is
CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection; ``binascii.crc_hqx``) over ``type .. payload``;
multi-byte payload fields are little-endian. Every type has a fixed payload length, so a corrupted type or
length byte is rejected before any CRC check, and every single-byte corruption of a frame is rejected.

This module is the reference implementation: the firmware (``firmware/allbot_relay``) and the Python
stand-in (:mod:`cpgjax.robot.emulator`) use the same constants, and the tests check all of them against it.
Angles on the wire are library servo commands (degrees, neutral 45) in tenths of a degree (``u16``).
"""
from __future__ import annotations

import binascii
import struct
import time
from dataclasses import dataclass, field

import numpy as np

START = 0xA5
PROTOCOL_VERSION = 1
MAX_PAYLOAD = 64
HEADER = 4  # START, type, seq, len
OVERHEAD = HEADER + 2

# host -> device
HELLO, SET_ANGLES, PING, STOP, STATUS = 0x01, 0x02, 0x03, 0x04, 0x05
# device -> host
HELLO_REPLY, ACK, NACK, STATUS_REPLY, EVENT = 0x81, 0x82, 0x83, 0x85, 0x86

from .allbot import N_SERVOS  # noqa: E402  (one definition: the servo names)
#: Payload length of every type.
LENGTHS: dict[int, int] = {
    HELLO: 1, SET_ANGLES: 2 * N_SERVOS, PING: 4, STOP: 0, STATUS: 0,
    HELLO_REPLY: 59, ACK: 4, NACK: 3, STATUS_REPLY: 36, EVENT: 4,
}
HOST_TYPES = frozenset({HELLO, SET_ANGLES, PING, STOP, STATUS})
DEVICE_TYPES = frozenset({HELLO_REPLY, ACK, NACK, STATUS_REPLY, EVENT})
TYPE_NAMES = {HELLO: "HELLO", SET_ANGLES: "SET_ANGLES", PING: "PING", STOP: "STOP", STATUS: "STATUS",
              HELLO_REPLY: "HELLO_REPLY", ACK: "ACK", NACK: "NACK", STATUS_REPLY: "STATUS_REPLY",
              EVENT: "EVENT"}

# NACK / reject codes
BAD_CRC, BAD_LENGTH, BAD_TYPE, TRUNCATED, NO_SESSION, STOPPED, BAD_VERSION = 1, 2, 3, 4, 5, 6, 7
ERROR_NAMES = {BAD_CRC: "BAD_CRC", BAD_LENGTH: "BAD_LENGTH", BAD_TYPE: "BAD_TYPE", TRUNCATED: "TRUNCATED",
               NO_SESSION: "NO_SESSION", STOPPED: "STOPPED", BAD_VERSION: "BAD_VERSION"}
# ACK flags
ACK_CLAMPED, ACK_RESUMED = 0x01, 0x02  # an angle was clamped; this frame ended a watchdog hold
# EVENT codes
EV_BOOT, EV_WATCHDOG = 1, 2
# device states (STATUS_REPLY)
ST_IDLE, ST_RUNNING, ST_WATCHDOG, ST_STOPPED = 0, 1, 2, 3
STATE_NAMES = {ST_IDLE: "idle", ST_RUNNING: "running", ST_WATCHDOG: "watchdog", ST_STOPPED: "stopped"}


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (check value of b"123456789": 0x29B1)."""
    return binascii.crc_hqx(bytes(data), 0xFFFF)


def encode(ftype: int, seq: int, payload: bytes = b"") -> bytes:
    """One frame. Raises ``ValueError`` for an unknown type, a seq outside 0..255 or a wrong length."""
    if ftype not in LENGTHS:
        raise ValueError(f"frame type 0x{ftype:02X} is unknown; known: {[hex(t) for t in LENGTHS]}")
    if not 0 <= seq <= 255:
        raise ValueError(f"frame seq = {seq} must be in 0..255")
    payload = bytes(payload)
    if len(payload) != LENGTHS[ftype]:
        raise ValueError(f"{TYPE_NAMES[ftype]} payload must be {LENGTHS[ftype]} bytes, got {len(payload)}")
    body = bytes((ftype, seq, len(payload))) + payload
    return bytes((START,)) + body + crc16(body).to_bytes(2, "big")


@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    payload: bytes

    @property
    def name(self) -> str:
        return TYPE_NAMES.get(self.type, f"0x{self.type:02X}")


@dataclass(frozen=True)
class Reject:
    """A candidate frame the receiver dropped: ``code`` (BAD_CRC, BAD_LENGTH, BAD_TYPE or TRUNCATED), the
    offending byte (``detail``: the type, the length, or the seq as read) and the seq byte if it was read."""

    code: int
    detail: int
    seq: int

    @property
    def name(self) -> str:
        return ERROR_NAMES.get(self.code, str(self.code))


@dataclass
class Parser:
    """Incremental receiver with resynchronisation; the firmware's parser is the same state machine.

    Bytes outside a frame are dropped (counted in ``dropped_bytes``). A candidate starts at ``START``; it is
    rejected as soon as its type is not one of ``accept``, its length is not that type's length, or its CRC
    is wrong, or (with ``frame_timeout``) when it stays incomplete for that long. A rejected candidate drops
    only its start byte: scanning resumes at the next byte, so a frame hidden inside garbage or right after
    a truncated frame is still found.
    """

    accept: frozenset = HOST_TYPES
    frame_timeout: float | None = None  # seconds
    clock: callable = time.monotonic
    buf: bytearray = field(default_factory=bytearray)
    dropped_bytes: int = 0
    rejects: dict = field(default_factory=dict)
    frames_ok: int = 0
    _t_start: float = 0.0

    def _reject(self, out, code, detail, seq):
        out.append(Reject(code, detail, seq))
        self.rejects[code] = self.rejects.get(code, 0) + 1
        self.dropped_bytes += 1
        del self.buf[0]

    def feed(self, data: bytes = b"") -> list:
        """Consume bytes; return the frames and rejects found, in stream order."""
        out: list = []
        now = self.clock() if self.frame_timeout is not None else 0.0
        if self.buf and self.frame_timeout is not None and now - self._t_start > self.frame_timeout:
            b = self.buf
            self._reject(out, TRUNCATED, b[1] if len(b) > 1 else 0, b[2] if len(b) > 2 else 0)
            self._scan(out, now)
        if data and not self.buf:
            self._t_start = now  # a candidate may start with this chunk
        self.buf += data
        self._scan(out, now)
        return out

    def _scan(self, out, now):
        b = self.buf
        while b:
            if b[0] != START:
                i = b.find(START)
                n = len(b) if i < 0 else i
                self.dropped_bytes += n
                del b[:n]
                if not b:
                    return
                self._t_start = now
            if len(b) >= 2 and b[1] not in self.accept:
                self._reject(out, BAD_TYPE, b[1], b[2] if len(b) > 2 else 0)
                continue
            if len(b) >= 4 and b[3] != LENGTHS[b[1]]:
                self._reject(out, BAD_LENGTH, b[3], b[2])
                continue
            if len(b) < HEADER:
                return
            n = OVERHEAD + b[3]
            if len(b) < n:
                return
            if crc16(b[1:n - 2]) != int.from_bytes(b[n - 2:n], "big"):
                self._reject(out, BAD_CRC, b[2], b[2])
                continue
            out.append(Frame(b[1], b[2], bytes(b[4:n - 2])))
            self.frames_ok += 1
            del b[:n]
            self._t_start = now


def decode_all(data: bytes, accept=HOST_TYPES) -> list:
    """Frames and rejects in a complete byte string (an incomplete tail is left unreported)."""
    return Parser(accept=frozenset(accept)).feed(data)


# ---------------------------------------------------------------------------------------------- payloads
#: The wire's and the firmware's angle unit: tenths of a degree.
TENTHS_PER_DEG = 10


def to_tenths(deg) -> np.ndarray:
    """Degrees to the nearest whole tenths (int64, any shape): the one conversion the host, the stand-in and the
    firmware's generated config share."""
    return np.rint(np.asarray(deg, np.float64) * TENTHS_PER_DEG).astype(np.int64)


def from_tenths(tenths) -> np.ndarray:
    """Tenths of a degree to degrees (float64, any shape)."""
    return np.asarray(tenths, np.float64) / TENTHS_PER_DEG


def parse_tenths(payload: bytes) -> np.ndarray:
    """The ``(8,)`` u16 tenths of a SET_ANGLES payload (int64)."""
    return np.frombuffer(payload, "<u2").astype(np.int64)


def angles_to_tenths(cmd) -> np.ndarray:
    """Servo commands (degrees, ``(8,)``) to the wire's u16 tenths, rounded; out-of-range values are an
    error here (the firmware clamps to the joint limits, but the wire cannot carry < 0 or > 6553.5)."""
    c = np.asarray(cmd, np.float64)
    if c.shape != (N_SERVOS,):
        raise ValueError(f"SET_ANGLES needs {N_SERVOS} angles (library order), got shape {c.shape}")
    if (~np.isfinite(c)).any() or (c < 0).any() or (c > 6553.5).any():
        i = int(np.argmax(~np.isfinite(c) | (c < 0) | (c > 6553.5)))
        raise ValueError(f"servo command {i} = {c[i]} deg is not a finite angle in [0, 6553.5]")
    return to_tenths(c).astype(np.uint16)


def set_angles_payload(cmd) -> bytes:
    return angles_to_tenths(cmd).astype("<u2").tobytes()


def parse_angles(payload: bytes) -> np.ndarray:
    """Degrees ``(8,)`` of a SET_ANGLES payload."""
    return from_tenths(parse_tenths(payload))


@dataclass(frozen=True)
class Hello:
    """The device's HELLO_REPLY: what the firmware is and which limits it enforces (degrees)."""

    protocol: int
    firmware: tuple[int, int]
    n_servos: int
    watchdog_ms: int
    slew_deg_s: int
    flipped: tuple[bool, ...]
    neutral_deg: float
    limits_deg: tuple[tuple[float, float], ...]
    offsets_deg: tuple[float, ...]

    _FMT = "<BBBBHHBH16H8h"

    def pack(self) -> bytes:
        mask = sum(1 << i for i, f in enumerate(self.flipped) if f)
        lim = to_tenths(self.limits_deg).ravel().tolist()
        off = to_tenths(self.offsets_deg).tolist()
        return struct.pack(self._FMT, self.protocol, *self.firmware, self.n_servos, self.watchdog_ms,
                           self.slew_deg_s, mask, int(to_tenths(self.neutral_deg)), *lim, *off)

    @classmethod
    def unpack(cls, payload: bytes) -> "Hello":
        v = struct.unpack(cls._FMT, payload)
        n = v[3]
        lim = v[8:24]
        return cls(protocol=v[0], firmware=(v[1], v[2]), n_servos=n, watchdog_ms=v[4], slew_deg_s=v[5],
                   flipped=tuple(bool(v[6] >> i & 1) for i in range(N_SERVOS)), neutral_deg=float(from_tenths(v[7])),
                   limits_deg=tuple(tuple(float(x) for x in from_tenths(lim[2 * i: 2 * i + 2])) for i in range(N_SERVOS)),
                   offsets_deg=tuple(float(x) for x in from_tenths(v[24:32])))


@dataclass(frozen=True)
class Status:
    """STATUS_REPLY: the receiver's counters, its state and the angles it is commanding now (degrees)."""

    frames_ok: int
    dropped_bytes: int
    bad_crc: int
    bad_length: int
    bad_type: int
    truncated: int
    watchdog_trips: int
    state: int
    flags: int
    angles_deg: tuple[float, ...]

    _FMT = "<IIHHHHHBB8H"

    def pack(self) -> bytes:
        return struct.pack(self._FMT, self.frames_ok, self.dropped_bytes, self.bad_crc, self.bad_length,
                           self.bad_type, self.truncated, self.watchdog_trips, self.state, self.flags,
                           *to_tenths(self.angles_deg).tolist())

    @classmethod
    def unpack(cls, payload: bytes) -> "Status":
        v = struct.unpack(cls._FMT, payload)
        return cls(*v[:9], angles_deg=tuple(float(x) for x in from_tenths(v[9:])))


def ack_payload(acked_type: int, flags: int, dropped: int) -> bytes:
    return struct.pack("<BBH", acked_type, flags, min(dropped, 0xFFFF))


def parse_ack(payload: bytes) -> tuple[int, int, int]:
    """``(acked_type, flags, bytes dropped since the previous ACK)``."""
    return struct.unpack("<BBH", payload)


def nack_payload(code: int, detail: int, acked_type: int = 0) -> bytes:
    return bytes((code, detail & 0xFF, acked_type & 0xFF))


def parse_nack(payload: bytes) -> tuple[int, int, int]:
    """``(code, detail, type of the refused frame or 0)``."""
    return payload[0], payload[1], payload[2]


def event_payload(code: int, detail: int, value: int) -> bytes:
    return struct.pack("<BBH", code, detail, min(value, 0xFFFF))


def parse_event(payload: bytes) -> tuple[int, int, int]:
    return struct.unpack("<BBH", payload)
