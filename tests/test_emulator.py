"""The firmware's logic in the Python stand-in (RelayCore), with an injected clock."""
import numpy as np
import pytest

from cpgjax.robot import allbot, protocol as P, servo
from cpgjax.robot.emulator import RelayConfig, RelayCore

def fresh(cfg=RelayConfig()):
    core = RelayCore(cfg)
    core._flush()  # the boot EVENT
    return core


def replies(data):
    return [x for x in P.Parser(accept=P.DEVICE_TYPES).feed(data)]


def hello(core, now=0.0, seq=0):
    r = replies(core.receive(P.encode(P.HELLO, seq, bytes([P.PROTOCOL_VERSION])), now))
    assert r[-1].type == P.HELLO_REPLY
    return P.Hello.unpack(r[-1].payload)


def set_angles(core, a, now, seq=1):
    return replies(core.receive(P.encode(P.SET_ANGLES, seq, P.set_angles_payload(a)), now))


def test_boot_event_and_hello_contents():
    core = RelayCore()
    boot = replies(core._flush())
    assert boot[0].type == P.EVENT and P.parse_event(boot[0].payload)[:2] == (P.EV_BOOT, allbot.FIRMWARE_VERSION[0])
    h = hello(core)
    assert h.protocol == P.PROTOCOL_VERSION and h.n_servos == 8 and h.watchdog_ms == allbot.WATCHDOG_MS
    assert h.slew_deg_s == allbot.SLEW_DEG_S and h.flipped == tuple(bool(f) for f in allbot.FLIPPED)
    assert h.limits_deg == tuple(tuple(x) for x in allbot.JOINT_LIMITS_DEG) and h.neutral_deg == 45.0


def test_session_required_and_version_checked():
    core = fresh()
    r = set_angles(core, [60] * 8, 0.0)
    assert r[0].type == P.NACK and P.parse_nack(r[0].payload)[0] == P.NO_SESSION
    r = replies(core.receive(P.encode(P.HELLO, 3, bytes([P.PROTOCOL_VERSION + 1])), 0.0))
    assert r[0].type == P.NACK and P.parse_nack(r[0].payload)[:2] == (P.BAD_VERSION, P.PROTOCOL_VERSION)
    assert (core.target == 450).all()


def test_clamp_flag_and_slew_per_servo_frame():
    cfg = RelayConfig(limits_deg=((10.0, 100.0),) * 8)
    core = fresh(cfg)
    hello(core)
    r = set_angles(core, [5, 150, 45, 45, 45, 45, 45, 45], 0.0)
    acked, flags, _ = P.parse_ack(r[0].payload)
    assert r[0].type == P.ACK and acked == P.SET_ANGLES and flags & P.ACK_CLAMPED
    assert core.target.tolist()[:2] == [100, 1000]
    _, frames = core.tick(0.2)  # 10 servo frames: at once (the frame lock starts the stream), 0.03, ..., 0.19
    a = np.array([x for _, x in frames])
    step = allbot.SLEW_DEG_S * allbot.SERVO_FRAME_MS / 1000
    assert np.abs(np.diff(a, axis=0)).max() <= step + 1e-9
    assert a[0, 1] == 45 + step and a[-1, 1] == 100 and a[-1, 0] == 10


def test_watchdog_goes_neutral_reports_and_resumes():
    core = fresh()
    hello(core)
    set_angles(core, [90] * 8, 0.0)
    out, _ = core.tick(0.249)
    assert out == b"" and (core.target == 900).all()
    out, _ = core.tick(0.252)
    ev = replies(out)
    assert ev[0].type == P.EVENT and P.parse_event(ev[0].payload)[0] == P.EV_WATCHDOG
    assert (core.target == 450).all() and core.state == P.ST_WATCHDOG and core.watchdog_trips == 1
    r = set_angles(core, [60] * 8, 0.5, seq=2)
    assert P.parse_ack(r[0].payload)[1] & P.ACK_RESUMED and core.state == P.ST_RUNNING


def test_stop_latches_until_hello():
    core = fresh()
    hello(core)
    set_angles(core, [90] * 8, 0.0)
    r = replies(core.receive(P.encode(P.STOP, 5), 0.01))
    assert r[0].type == P.ACK and (core.target == 450).all()
    r = set_angles(core, [90] * 8, 0.02, seq=6)
    assert r[0].type == P.NACK and P.parse_nack(r[0].payload)[0] == P.STOPPED and (core.target == 450).all()
    hello(core, 0.03, seq=7)
    assert set_angles(core, [90] * 8, 0.04, seq=8)[0].type == P.ACK


def test_bad_frames_are_nacked_never_acted_on_and_dropped_bytes_reported():
    core = fresh()
    hello(core)
    bad = bytearray(P.encode(P.SET_ANGLES, 9, P.set_angles_payload([120] * 8)))
    bad[6] ^= 0x10
    r = replies(core.receive(bytes(bad), 0.0))
    assert [x.type for x in r] == [P.NACK] and P.parse_nack(r[0].payload)[0] == P.BAD_CRC and r[0].seq == 9
    assert (core.target == 450).all()
    garbage = bytes([0x00, 0x11, 0x22, 0x33])
    ref = P.Parser()
    ref.feed(bytes(bad))
    r = set_angles(core, [50] * 8, 0.01, seq=10)
    assert P.parse_ack(r[0].payload)[2] == ref.dropped_bytes == len(bad)  # reported in the next ACK
    r = replies(core.receive(garbage, 0.02)) + set_angles(core, [50] * 8, 0.03, seq=11)
    assert r[-1].type == P.ACK and P.parse_ack(r[-1].payload)[2] == len(garbage)
    st = core.status()
    assert st.bad_crc == 1 and st.dropped_bytes == len(bad) + len(garbage) and (core.target == 500).all()


def test_truncated_frame_timeout_is_reported():
    core = fresh()
    hello(core)
    f = P.encode(P.SET_ANGLES, 12, P.set_angles_payload([100] * 8))
    assert core.receive(f[:10], 0.0) == b""
    out, _ = core.tick(0.1)
    r = replies(out)
    assert r[0].type == P.NACK and P.parse_nack(r[0].payload)[0] == P.TRUNCATED
    assert (core.target == 450).all() and core.status().truncated == 1


def test_pulses_follow_the_shared_servo_semantics():
    core = fresh()
    hello(core)
    cmd = np.array([30, 60, 90, 120, 10, 170, 45, 100.0])
    for k in range(5):  # streamed every 0.1 s for 0.5 s: the slew (<= 12 deg per 20 ms) has arrived
        set_angles(core, cmd, 0.1 * k, seq=k + 1)
        core.tick(0.1 * k + 0.09)
    assert np.allclose(core.pulses_us(), servo.pulse_us(servo.written_angles(cmd)))


def test_status_reply():
    core = fresh()
    hello(core)
    r = replies(core.receive(P.encode(P.STATUS, 4), 0.0))
    s = P.Status.unpack(r[0].payload)
    assert s.frames_ok == 2 and s.state == P.ST_IDLE and s.angles_deg == (45.0,) * 8


@pytest.mark.parametrize("ftype", [P.ACK, 0x00, 0x7E])
def test_device_types_and_unknown_types_are_refused(ftype):
    core = fresh()
    raw = bytes([P.START, ftype, 1, 4, 0, 0, 0, 0, 0, 0])
    r = replies(core.receive(raw, 0.0))
    assert r[0].type == P.NACK and P.parse_nack(r[0].payload)[:2] == (P.BAD_TYPE, ftype)


def _lock_run(core, rng, lock=True, hiccups=None):
    """Streams at 10 phases of the servo frame (2 ms apart) and two slow sweeps through every phase (+-0.07 ms per
    frame), each with +-2 ms of host jitter. ``hiccups``: ``(share, lo_ms, hi_ms)``, that share of the judged
    frames leaves the host U(lo, hi) ms late, each on its own. Returns the frames off the constant-latency ideal,
    per stream (with hiccups: only those more than 2 frames from one)."""
    from frames import LEAD, best_fit, send_times, slips, triangle

    if not lock:
        core._lock_on_frame = lambda now: None
    bad = []
    streams = [(0.020, 50)] * 10 + [(0.02007, 300), (0.01993, 300)]
    starts = 1.0 + 1.6 * np.arange(10) + 0.002 * np.arange(10)  # stream s lands 2s ms after a free-running update
    starts = list(starts) + [starts[-1] + 1.6, starts[-1] + 8.4]
    for (period, n), t in zip(streams, starts):
        cmds = triangle(n)
        times = send_times(len(cmds), t, period, 0.002, rng)
        late = np.zeros(len(cmds), bool)
        if hiccups:
            late[LEAD:] = rng.random(n) < hiccups[0]
            times = times + np.where(late, rng.uniform(hiccups[1], hiccups[2], len(cmds)) / 1e3, 0.0)
        out = []
        for k, (ts, c) in enumerate(zip(times, cmds)):
            out += core.tick(ts)[1]
            set_angles(core, c, ts, seq=k & 0xFF)
        out += core.tick(times[-1] + 0.2)[1]  # a gap: the watchdog moves the servos to neutral
        vals = np.array([a for _, a in out])
        if not hiccups:
            bad.append(sum(slips(vals[:, i], cmds[:, i])[0] for i in range(8)))
            continue
        near = np.zeros(n, bool)
        for j in np.flatnonzero(late[LEAD:]):
            near[max(0, j - 2):j + 3] = True
        bad.append(sum(int((best_fit(vals[:, i], cmds[LEAD:, i])[1] & ~near).sum()) for i in range(8)))
    return bad


def test_one_late_frame_does_not_move_the_frame_lock():
    """Host hiccups: 3% of the frames leave 6-10 ms late, each on its own. The lock re-centres only on a second
    late frame in a row (``LOCK_LATE_RUN``): no servo frame more than 2 frames from a hiccup leaves the
    constant-latency ideal. Re-centring on every late frame (the lock before) slipped 1429 of 7552 such frames:
    it put the frames after a hiccup early, where the slow shrink takes ~75 frames back."""
    from cpgjax.robot import emulator

    core = fresh()
    hello(core)
    bad = _lock_run(core, np.random.default_rng(0), hiccups=(0.03, 6.0, 10.0))
    assert bad == [0] * 12, bad
    import pathlib  # the firmware's constant is the emulator's
    import re

    src = (pathlib.Path(__file__).parents[1] / "firmware" / "allbot_relay" / "allbot_relay.ino").read_text()
    assert int(re.search(r"#define LOCK_LATE_RUN (\d+)", src).group(1)) == emulator.LOCK_LATE_RUN
    old = emulator.LOCK_LATE_RUN
    try:  # the negative control: re-centre on every late frame
        emulator.LOCK_LATE_RUN = 1
        core = fresh()
        hello(core)
        assert sum(_lock_run(core, np.random.default_rng(0), hiccups=(0.03, 6.0, 10.0))) > 500
    finally:
        emulator.LOCK_LATE_RUN = old


def test_frame_lock_keeps_every_frame_at_one_latency():
    """Frames that land near a servo frame's update race it: with host jitter, two land in one servo frame and
    none in the next, and the servos play a command one frame late. The frame lock puts every frame half a frame
    before an update, whatever the phase a stream starts at and while the host's rate is 0.35% off: no servo
    frame leaves the constant-latency ideal. Without it (the negative control) the same streams slip."""
    core = fresh()
    hello(core)
    bad = _lock_run(core, np.random.default_rng(0))
    assert bad == [0] * 12, bad
    core = fresh()
    hello(core)
    unlocked = _lock_run(core, np.random.default_rng(0), lock=False)
    assert sum(x > 0 for x in unlocked) >= 3, unlocked
