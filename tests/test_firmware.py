"""The relay firmware itself, compiled with arduino-mk and run on simavr's ATmega2560, driven through the real
host driver: pulse widths against the commanded angles (+-1 degree after flips and offsets), the clamp, the
slew limit, the watchdog, bad frames. Also: the generated headers and the Mega pin map.

``.ci/run`` installs the AVR tools and sets CPGJAX_REQUIRE_FIRMWARE=1, so there these tests cannot skip."""
import os
import pathlib
import re
import time

import numpy as np
import pytest

from cpgjax.robot import allbot, firmware, protocol as P, servo, simavr
from cpgjax.robot.serial import Driver

MISSING = simavr.missing_tools()
if MISSING and os.environ.get("CPGJAX_REQUIRE_FIRMWARE"):
    raise RuntimeError(f"CPGJAX_REQUIRE_FIRMWARE is set but these are missing: {MISSING}")
needs_tools = pytest.mark.skipif(bool(MISSING), reason=f"AVR/simavr tools missing: {MISSING}")
US_PER_DEG = (allbot.PULSE_US[1] - allbot.PULSE_US[0]) / 180.0


def test_generated_headers_are_up_to_date():
    for path, text in firmware.generated().items():
        assert path.read_text() == text, f"{path} is stale: run python -m cpgjax.robot.firmware"


def test_mega_pin_map_matches_the_arduino_core():
    f = pathlib.Path("/usr/share/arduino/hardware/arduino/avr/variants/mega/pins_arduino.h")
    if not f.exists():
        pytest.skip("arduino-core-avr not installed")
    text = f.read_text()
    ports = re.findall(r"\bP([A-L])\s*,\s*// P[A-L] ?\d ?\*\* (\d+) \*\*", text)
    bits = re.findall(r"_BV\(\s*(\d)\s*\)\s*,\s*// P[A-L] ?\d ?\*\* (\d+) \*\*", text)
    port_of = {int(pin): p for p, pin in ports}
    bit_of = {int(pin): int(b) for b, pin in bits}
    assert len(port_of) >= 54 and len(bit_of) >= 54
    for pin, (p, b) in firmware.MEGA_PIN_PORTS.items():
        assert (port_of[pin], bit_of[pin]) == (p, b), pin


@pytest.fixture(scope="module")
def board():
    if MISSING:
        pytest.skip(f"AVR/simavr tools missing: {MISSING}")
    b = simavr.SimAVR()
    yield b
    b.close()


@pytest.fixture
def drv(board):
    d = Driver(board.port, out=None, reconnect_s=0)
    d.connect()
    yield d
    d.close()


class Const:
    def __init__(self, a):
        self.a = np.asarray(a, np.float64)

    def next(self, dt):
        return self.a

    def speed_up(self, f):
        pass

    def describe(self):
        return "constant"


def pulses_of(board, since_us):
    p = board.snapshot()
    return p[p[:, 1] >= since_us]


@needs_tools
def test_hello_reports_the_built_configuration(drv):
    h = drv.hello
    assert h.protocol == P.PROTOCOL_VERSION and h.firmware == allbot.FIRMWARE_VERSION and h.n_servos == 8
    assert h.watchdog_ms == allbot.WATCHDOG_MS and h.slew_deg_s == allbot.SLEW_DEG_S
    assert h.flipped == tuple(bool(f) for f in allbot.FLIPPED) and h.neutral_deg == allbot.NEUTRAL_DEG
    assert h.limits_deg == tuple(tuple(x) for x in allbot.JOINT_LIMITS_DEG)


@needs_tools
def test_pulse_widths_match_the_commanded_angles(board, drv):
    rng = np.random.default_rng(0)
    poses = [np.full(8, 45.0), np.array([30, 60, 90, 120, 10, 170, 45, 100.0])] + \
        [np.round(rng.uniform(0, 180, 8), 1) for _ in range(3)] + [np.zeros(8), np.full(8, 180.0)]
    errs = []
    for pose in poses:
        st = drv.stream(Const(pose), 0.45)  # the slew (600 deg/s) covers 180 degrees in 0.3 s
        board.settle(drv.link)
        assert st.acked == st.sent
        want = servo.pulse_us(servo.written_angles(pose))
        got = board.widths_us()
        errs.append((got - want) / US_PER_DEG)
    errs = np.array(errs)
    print(f"\nfirmware pulse-width error over {len(poses)} poses x 8 servos: max |err| "
          f"{np.abs(errs).max():.3f} deg, mean {errs.mean():+.3f} deg")
    assert np.abs(errs).max() <= 1.0


@needs_tools
def test_clamp_to_joint_limits(board, drv):
    cmd = np.array([250.0, 250.0, 45, 45, 45, 45, 45, 6000.0])
    acks = []
    drv.link.on_ack = lambda seq, t, ts, ta, flags, dropped: acks.append(flags)
    drv.stream(Const(cmd), 0.45)
    board.settle(drv.link)
    lim = np.array(allbot.JOINT_LIMITS_DEG)
    want = servo.pulse_us(servo.written_angles(np.clip(cmd, lim[:, 0], lim[:, 1])))
    assert np.abs(board.widths_us() - want).max() / US_PER_DEG <= 1.0
    assert acks and all(f & P.ACK_CLAMPED for f in acks)


@needs_tools
def test_slew_limit(board, drv):
    drv.stream(Const(np.full(8, 45.0)), 0.45)
    board.settle(drv.link)
    t0 = board.now_us() - 100e3  # the harness's pulse reports lag a little: start well inside the hold
    drv.stream(Const([135.0] + [45.0] * 7), 0.5)
    board.settle(drv.link)
    p = pulses_of(board, t0)
    w0 = p[p[:, 0] == 0]
    a = (w0[:, 2] - allbot.PULSE_US[0]) / US_PER_DEG  # hip FL is not flipped: written = command
    step = allbot.SLEW_DEG_S * allbot.SERVO_FRAME_MS / 1000.0
    d = np.diff(a)
    assert d.max() <= step + 1.0 and d.min() >= -1.0, np.round(a, 2)  # +-1 deg: pulse timing jitter
    assert abs(a[0] - 45.0) < 0.5
    moving = np.nonzero(a > 45.5)[0][0]
    arrived = np.nonzero(a > 134.5)[0][0]
    t_move = (w0[arrived, 1] - w0[moving - 1, 1]) / 1000.0
    frames = int(arrived - moving + 1)
    print(f"\nslew: 90 degrees in {frames} servo frames, {t_move:.0f} ms (600 deg/s: 7.5 frames of 20 ms, 150 ms), "
          f"largest step {d.max():.2f} deg per frame")
    # the limit is per servo frame: 12 deg each, so 90 deg take 8 (7.5); the frame lock may stretch a frame (a new
    # stream's restart, a re-centre: measured 163 ms idle, 193 ms once under the full suite), so time is no measure
    assert 7 <= frames <= 9 and 130 <= t_move <= 250, (frames, t_move)


@needs_tools
def test_watchdog_moves_to_neutral_and_reports(board, drv):
    """The watchdog trips 250 ms after the last frame on the firmware's clock, every time; the host sees its
    EVENT 230-350 ms after its last send. The host's figure also holds a stall of this machine (seen: 688 ms
    once under the full suite), so a try off it is made again, at most twice, each try printed."""
    tries = []
    for _ in range(3):
        events = []
        drv.link.on_event = lambda code, detail, value: events.append((time.monotonic(), code, value))
        sent = []
        drv.stream(Const(np.full(8, 100.0)), 0.5, on_tick=lambda k, t, a: sent.append(time.monotonic()))
        t_last = sent[-1]
        assert np.abs(board.widths_us() - servo.pulse_us(servo.written_angles(np.full(8, 100.0)))).max() < 10
        time.sleep(0.8)
        ev = [e for e in events if e[1] == P.EV_WATCHDOG]
        assert len(ev) == 1
        host_delay = ev[0][0] - t_last
        fw_ms = ev[0][2]
        print(f"\nwatchdog: tripped {fw_ms} ms after the last frame (firmware clock), EVENT seen by the host "
              f"{1000 * host_delay:.0f} ms after the last send")
        assert 250 <= fw_ms <= 260 and host_delay >= 0.23
        tries.append(host_delay)
        if host_delay <= 0.35:
            break
    assert min(tries) <= 0.35, tries
    want = servo.pulse_us(servo.written_angles(np.full(8, allbot.NEUTRAL_DEG)))
    assert np.abs(board.widths_us() - want).max() / US_PER_DEG <= 1.0
    st = drv.status()
    assert st.state == P.ST_WATCHDOG and st.watchdog_trips >= 1
    acks = []
    drv.link.on_ack = lambda seq, t, ts, ta, flags, dropped: acks.append(flags)
    drv.stream(Const(np.full(8, 60.0)), 0.1)
    assert acks[0] & P.ACK_RESUMED


@needs_tools
def test_bad_frames_are_never_acted_on(board, drv):
    drv.stream(Const(np.full(8, 45.0)), 0.3)
    before = drv.status()
    nacks = []
    drv.link.on_nack = lambda seq, code, detail, t: nacks.append((code, detail))
    bad = bytearray(P.encode(P.SET_ANGLES, 77, P.set_angles_payload([170.0] * 8)))
    bad[10] ^= 0x01
    drv.link.ser.write(bytes(bad))
    drv.link.ser.write(bytes([0x11, 0x22, P.START, 0x99, 0x33]))
    drv.link.ser.write(P.encode(P.SET_ANGLES, 78, P.set_angles_payload([170.0] * 8))[:12])
    time.sleep(0.3)  # the truncated frame times out (50 ms)
    after = drv.status()
    assert (P.BAD_CRC, 77) in nacks and any(c == P.BAD_TYPE for c, _ in nacks)
    assert any(c == P.TRUNCATED for c, _ in nacks)
    assert after.bad_crc == before.bad_crc + 1 and after.truncated == before.truncated + 1
    assert after.dropped_bytes - before.dropped_bytes == len(bad) + 5 + 12
    want = servo.pulse_us(servo.written_angles(np.full(8, 45.0)))
    assert np.abs(board.widths_us() - want).max() / US_PER_DEG <= 1.0  # still neutral


@needs_tools
def test_stop_holds_neutral_until_hello(board, drv):
    drv.stream(Const(np.full(8, 120.0)), 0.3)
    assert drv.stop()
    r = drv.link.request(P.SET_ANGLES, P.set_angles_payload([120.0] * 8))
    assert r.type == P.NACK and P.parse_nack(r.payload)[0] == P.STOPPED
    time.sleep(0.3)
    want = servo.pulse_us(servo.written_angles(np.full(8, allbot.NEUTRAL_DEG)))
    assert np.abs(board.widths_us() - want).max() / US_PER_DEG <= 1.0
    drv.connect()  # a new HELLO clears the latch
    assert drv.link.request(P.SET_ANGLES, P.set_angles_payload([120.0] * 8)).type == P.ACK


VARIANT = dict(offsets_deg=[5.0, -5.0, 3.5, 0.0, -2.0, 4.0, 0.0, 1.5], limits_deg=[(10.0, 150.0)] * 4 + [(20.0, 160.0)] * 4)


@pytest.fixture(scope="module")
def variant_board(tmp_path_factory):
    """The firmware built with calibration offsets and narrower joint limits (a config.h of its own)."""
    if MISSING:
        pytest.skip(f"AVR/simavr tools missing: {MISSING}")
    elf = simavr.build_variant(tmp_path_factory.mktemp("fw"), **VARIANT)
    b = simavr.SimAVR(elf=elf)
    yield b
    b.close()


@needs_tools
def test_offsets_and_joint_limits_of_a_configured_build(variant_board):
    lim = np.array(VARIANT["limits_deg"])
    off = np.array(VARIANT["offsets_deg"])
    with Driver(variant_board.port, out=None, reconnect_s=0) as d:
        d.connect()
        h = d.hello
        assert h.offsets_deg == tuple(off) and h.limits_deg == tuple(map(tuple, lim))
        errs = []
        for pose in (np.full(8, 45.0), np.array([30, 60, 90, 120, 40, 100, 70, 140.0]),
                     np.array([0, 180, 5, 175, 0, 180, 10, 170.0])):  # the last one is clamped
            flags = []
            d.link.on_ack = lambda seq, t, ts, ta, f, dr: flags.append(f)
            d.stream(Const(pose), 0.45)
            want = servo.pulse_us(servo.written_angles(np.clip(pose, lim[:, 0], lim[:, 1]), offsets=off))
            errs.append((variant_board.widths_us() - want) / US_PER_DEG)
            clamped = bool(((pose < lim[:, 0]) | (pose > lim[:, 1])).any())
            assert all(bool(f & P.ACK_CLAMPED) == clamped for f in flags)
    errs = np.array(errs)
    print(f"\nconfigured build (offsets, limits): max |pulse error| {np.abs(errs).max():.3f} deg")
    assert np.abs(errs).max() <= 1.0


def test_simavr_helper_names_missing_firmware(tmp_path, capsys):
    """From an installed package (no checkout beside it) the helper says where it looked and how to point it."""
    rc = simavr.main(["--firmware", str(tmp_path / "nowhere")])
    err = capsys.readouterr().err
    assert rc == 2 and "the firmware sources in" in err and "--firmware DIR" in err
    simavr.use_firmware(simavr.ROOT / "firmware")  # back to the checkout for the other tests


@needs_tools
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_signals_end_the_simavr_helper_and_its_harness(sig):
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen([sys.executable, "-m", "cpgjax.robot.simavr"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert "serial port" in line, p.stderr.read()
        harness = [pid for pid in os.listdir("/proc") if pid.isdigit() and _ppid(pid) == p.pid
                   and _cmd(pid).startswith(str(simavr.HARNESS))]  # its own child, not another test's board
        assert harness, "no harness child found"
        p.send_signal(getattr(signal, sig))
        assert p.wait(timeout=15) == 0
        time.sleep(0.5)
        assert not [pid for pid in harness if os.path.exists(f"/proc/{pid}") and _cmd(pid)], "harness left running"
    finally:
        if p.poll() is None:
            p.kill()


def _ppid(pid) -> int:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return -1


def _cmd(pid) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _phase_streams(rng, streams, stall=None, elf=None):
    """Stream ``streams`` ``[(period_s, n_frames)]`` of triangle commands to the firmware on simavr (each
    starting 2 ms later on the host's grid than the one before, with +-2 ms of jitter per frame, 0.2 s apart);
    ``stall``: ``(frame, seconds)``, the host holds every stream from that frame on back by that long. The
    frames reach the UART at exactly these designed times (``SimAVR(schedule=...)``), so what is judged is the
    firmware's answer to the design, whatever the load of the machine that runs the test. Returns, per stream,
    the judge of ``frames.segment_slips`` summed over the 8 servos (the stall put in, if any, its one break),
    after checking that the firmware took the handshake and acknowledged every frame once, in order."""
    from frames import frame_arrivals, segment_slips, send_times, triangle

    hello = P.encode(P.HELLO, 0, bytes((P.PROTOCOL_VERSION,)))
    sched, plan, seq = [(0.1e6, hello)], [], 1  # seq 0: the HELLO
    t = 0.3
    for s, (period, n) in enumerate(streams):
        cmds = triangle(n)
        late = np.zeros(len(cmds))
        if stall:
            late[stall[0]:] = stall[1]
        due = send_times(len(cmds), t + 0.002 * s, period, 0.002, rng) + late
        seqs = []
        for ts, c in zip(due, cmds):
            sched.append((ts * 1e6, P.encode(P.SET_ANGLES, seq, P.set_angles_payload(c))))
            seqs.append(seq)
            seq = (seq + 1) & 0xFF or 1
        plan.append((cmds, due, len(sched) - len(cmds), seqs))
        t = due[-1] + 0.2
    with simavr.SimAVR(schedule=sched, until_us=(t + 0.1) * 1e6, realtime=False, elf=elf) as board:
        board.wait()
    frames = [f for f in P.Parser(accept=P.DEVICE_TYPES).feed(b"".join(b for _, b in board.sent))
              if isinstance(f, P.Frame)]
    assert any(f.type == P.HELLO_REPLY for f in frames), "no HELLO_REPLY: the firmware did not take the handshake"
    answers = [(f.type, f.seq) for f in frames if f.type in (P.ACK, P.NACK)]  # in order, one per SET_ANGLES
    assert answers == [(P.ACK, q) for *_, seqs in plan for q in seqs], "every frame acknowledged once, in order"
    p = board.snapshot()
    out = []
    for cmds, due, first, seqs in plan:
        arr = frame_arrivals(board.received[first:first + len(cmds)], len(sched[first][1]), len(cmds))
        # each frame entered the UART when it was designed to (the harness polls every ~32 us)
        assert np.all(np.abs(arr - due * 1e6) < 200), np.max(np.abs(arr - due * 1e6))
        brk = [stall[0]] if stall else []  # the stall put in: a break by design
        tot = dict(bad=0, excused=0, judged=0, near=0, latency=[], stalls=brk, off_at=set(),
                   gaps_ms=np.diff(arr) / 1e3)
        for i in range(8):
            q = p[p[:, 0] == i]
            w = (q[:, 2] - allbot.PULSE_US[0]) / US_PER_DEG
            r = segment_slips(q[:, 1], 180.0 - w if allbot.FLIPPED[i] else w, arr, cmds[:, i], brk)
            for k in ("bad", "excused", "judged", "near"):
                tot[k] += r[k]
            tot["latency"].append(r["latency"])
            tot["off_at"].update(r["off_at"])
        out.append(tot)
    return out


def _report(name, res):
    for k, r in enumerate(res):
        if r["stalls"]:
            print(f"\n{name} {k}: stall put in at frame {r['stalls']}: {r['excused']} of {r['judged']} servo frames "
                  "excused")
        for f in sorted(r["off_at"])[:5]:
            print(f"{name} {k}: frame {f} off; arrival gaps (ms) around it: {np.round(r['gaps_ms'][max(0, f - 4):f + 3], 1)}")
    return [r["bad"] for r in res]


def test_byte_arrivals_count_the_uart_time_within_a_chunk():
    chunks = [(1000.0, 22), (5000.0, 44), (9000.0, 10)]  # a bunched pair of frames in the second chunk
    got = simavr.byte_arrivals_us(chunks, [22, 44, 66, 76], byte_us=simavr.BYTE_US)
    assert np.allclose(got, [1000 + 22 * 86.8056, 5000 + 22 * 86.8056, 5000 + 44 * 86.8056, 9000 + 10 * 86.8056],
                       atol=0.01)
    assert np.array_equal(simavr.byte_arrivals_us(chunks, [1, 23, 67]), [1000.0, 5000.0, 9000.0])
    with pytest.raises(ValueError, match="76 bytes reached the board, byte 77"):
        simavr.byte_arrivals_us(chunks, [77])


def test_a_schedule_out_of_order_or_oversized_is_refused():
    with pytest.raises(ValueError, match="at 100 us before the one at 200 us"):
        simavr.SimAVR(schedule=[(200, b"x"), (100, b"y")], do_build=False)
    with pytest.raises(ValueError, match="300 bytes"):
        simavr.SimAVR(schedule=[(0, bytes(300))], do_build=False)


@needs_tools
def test_frames_at_every_phase_of_the_servo_frame_keep_one_latency():
    """The firmware on simavr gets streams that land at 10 phases of its servo frame (2 ms apart) and two that
    sweep through every phase (the host 0.35% slow, then fast), with +-2 ms of host jitter, at exactly the
    designed times. Every servo pulse shows the commands at one constant latency: none repeats a frame, none
    skips one (a slew step off, before the frame lock), and every frame is acknowledged once."""
    res = _phase_streams(np.random.default_rng(0), [(0.020, 50)] * 10 + [(0.02007, 300), (0.01993, 300)])
    bad = _report("stream", res)
    print(f"\nframe lock: pulses off the constant-latency ideal per stream: {bad}")
    assert bad == [0] * 12, bad
    assert [r["judged"] for r in res] == [8 * 50] * 10 + [8 * 300] * 2


@needs_tools
def test_a_host_stall_moves_the_latency_once():
    """The host holds the stream back by 45 ms at frame 60 (a machine's stall, a break of the judge's by
    design): the servo frames show the commands at one latency from their arrival before it and at one after it
    (the same, or one servo frame apart: the lock re-centres), no frame repeated or skipped in either."""
    from frames import LEAD

    (r,) = _phase_streams(np.random.default_rng(1), [(0.020, 120)], stall=(LEAD + 60, 0.045))
    print(f"\nhost stall of 45 ms: latencies per servo {r['latency']}, {r['excused']} excused, {r['bad']} off")
    assert all(len(lat) == 2 and abs(lat[1] - lat[0]) <= 1 for lat in r["latency"]), r["latency"]
    assert r["bad"] == 0 and r["excused"] <= 8 * 4


@needs_tools
def test_without_the_frame_lock_the_phase_sweeps_slip(tmp_path_factory):
    """The negative control: the same firmware built without its frame lock (``FRAME_LOCK 0``) slips in both
    sweeps, where frames cross the servo frame's update (the sweeps of the lock's test, at their designed times)."""
    elf = simavr.build_variant(tmp_path_factory.mktemp("fw-nolock"), frame_lock=False)
    bad = _report("no-lock sweep", _phase_streams(np.random.default_rng(0), [(0.02007, 300), (0.01993, 300)], elf=elf))
    print(f"\nno frame lock: pulses off the constant-latency ideal per sweep: {bad}")
    assert all(x > 0 for x in bad), bad
