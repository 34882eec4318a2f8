"""The host driver against the Python stand-in of the firmware on a pseudo-terminal pair: a 30 s stream at
50 Hz with nothing lost or reordered, garbage, bad CRCs, truncated frames, a silent board, an unplugged
port with reconnect, Ctrl-C, the dry run, port discovery and the ``cpgjax deploy`` command."""
import json
import os
import time
from types import SimpleNamespace

import numpy as np
import pytest

from cpgjax.cli.main import main
from cpgjax.robot import protocol as P
from cpgjax.robot.emulator import Emulator
from cpgjax.robot.serial import BoardNotFound, Driver, HandshakeError, LinkLost, find_port


class RandomSource:
    """Seeded random poses, one per tick; remembers what it produced."""

    def __init__(self, seed=0, n=None):
        self.rng, self.sent, self.n = np.random.default_rng(seed), [], n

    def next(self, dt):
        if self.n is not None and len(self.sent) >= self.n:
            raise StopIteration
        a = np.round(self.rng.uniform(0, 180, 8), 1)
        self.sent.append(a)
        return a

    def speed_up(self, f):
        pass

    def describe(self):
        return "random poses"


@pytest.fixture
def emu(tmp_path):
    e = Emulator(link=str(tmp_path / "ttyALLBOT")).start()
    yield e
    e.close()


def received_angles(emu):
    return [(f.seq, P.parse_angles(f.payload)) for _, f in emu.received(P.SET_ANGLES)]


def test_30s_stream_at_50hz_nothing_lost_or_reordered(emu, tmp_path):
    src = RandomSource(1)
    log = tmp_path / "frames.csv"
    with Driver(emu.port, log=str(log), out=None) as d:
        st = d.stream(src, 30.0)
        s = st.summary()
    got = received_angles(emu)
    assert st.sent == len(src.sent) == 1500 and st.acked == 1500 and st.lost == 0 and st.nacked == 0
    assert len(got) == 1500
    assert [s_ for s_, _ in got] == [(1 + i) & 0xFF for i in range(1500)]  # seq 0 was the HELLO
    assert all(np.allclose(a, b) for (_, a), b in zip(got, src.sent))
    assert st.wall_s == pytest.approx(30.0, abs=0.3)
    assert s["latency_ms_p99"] < 50 and st.reconnects == 0 and st.watchdog_events == 0
    rows = log.read_text().splitlines()
    assert sum(",tx,SET_ANGLES," in r for r in rows) == 1500 and sum(",rx,ACK," in r for r in rows) >= 1500
    print(f"\n30 s stream at 50 Hz through a pty: sent {st.sent}, acked {st.acked}, lost {st.lost}, "
          f"latency median {s['latency_ms_median']:.2f} ms, p99 {s['latency_ms_p99']:.2f} ms, max "
          f"{s['latency_ms_max']:.2f} ms; late ticks {st.late_ticks}, max lag {st.max_lag_ms:.1f} ms")


def test_stream_keeps_the_garbage_collector_off_the_heap_it_found(emu):
    """A full collection over a big heap stops every thread for ~0.1 s per million objects: during a stream the
    collector walks only what the stream allocates (the heap is frozen), and after it the heap is handed back."""
    import gc

    frozen = []
    with Driver(emu.port, out=None) as d:
        d.connect()
        before = gc.get_freeze_count()
        d.stream(RandomSource(3), 0.2, on_tick=lambda k, t, a: frozen.append(gc.get_freeze_count()))
        after = gc.get_freeze_count()
    assert before == 0 and after == 0
    assert len(frozen) == 10 and min(frozen) > 1000  # every object alive at the start (the test process: many)


def test_frozen_heap_makes_collections_cheap_and_leaves_a_frozen_heap_frozen():
    import gc
    import time

    from cpgjax.util.timing import frozen_heap

    junk = [[i, [i]] for i in range(300_000)]  # ~0.6 M tracked objects
    t = time.perf_counter()
    gc.collect()
    full = time.perf_counter() - t
    with frozen_heap():
        t = time.perf_counter()
        gc.collect()
        cheap = time.perf_counter() - t
    assert gc.get_freeze_count() == 0 and cheap < full / 10, (full, cheap)
    gc.freeze()
    unfrozen = []
    real_unfreeze = gc.unfreeze
    gc.unfreeze = lambda: unfrozen.append(1)  # a spy: the count itself drops whenever another thread frees a frozen object
    try:
        with frozen_heap():
            pass
        assert not unfrozen and gc.get_freeze_count() > 0  # someone else's freeze is not undone
    finally:
        gc.unfreeze = real_unfreeze
        gc.unfreeze()
    del junk


def test_garbage_bad_crc_and_truncated_frames_mid_stream(emu):
    src = RandomSource(2)
    with Driver(emu.port, out=None) as d:
        d.connect()

        def on_tick(k, t, a):
            if k == 20:
                d.link.ser.write(bytes([0x00, 0x13, 0x37, 0xFF] * 8))  # 32 bytes of garbage
            if k == 40:
                bad = bytearray(P.encode(P.SET_ANGLES, 200, P.set_angles_payload([170.0] * 8)))
                bad[-1] ^= 0xFF
                d.link.ser.write(bytes(bad))
            if k == 60:
                d.link.ser.write(P.encode(P.SET_ANGLES, 201, P.set_angles_payload([10.0] * 8))[:9])
        st = d.stream(src, 2.0, on_tick=on_tick)
        status = d.status()
    got = received_angles(emu)
    assert st.sent == 100 and st.acked == 100 and st.lost == 0
    assert [s for s, _ in got] == list(range(1, 101))  # every real frame, none of the bad ones
    assert all(np.allclose(a, b) for (_, a), b in zip(got, src.sent))
    assert not any(np.allclose(a, 170.0) or np.allclose(a, 10.0) for _, a in got)
    # the bad CRC, and the truncated frame (its CRC fails once the next frame's bytes fill it in)
    assert status.bad_crc + status.truncated == 2 and status.dropped_bytes >= 32 + 22 + 9
    assert st.device_dropped_bytes >= 32
    nacks = [e for e in d._events if e[0] == "nack"]
    assert any(code == P.BAD_CRC and detail == 200 for _, code, detail in nacks)


def test_garbage_from_the_board_is_rejected_by_the_host(emu):
    with Driver(emu.port, out=None) as d:
        d.connect()
        emu.inject(bytes([P.START, 0x82, 1, 4, 9, 9, 9, 9, 0, 0]) + os.urandom(50))
        st = d.stream(RandomSource(3), 1.0)
    assert st.acked == st.sent == 50 and st.host_rejects >= 1


def test_unplugged_board_is_detected_and_reconnected(emu):
    msgs = []

    class Out:
        def write(self, s):
            msgs.append(s)

        def flush(self):
            pass

    t_unplug = []
    with Driver(emu.port, out=Out(), reconnect_s=5.0) as d:
        def on_tick(k, t, a):
            if k == 25:
                t_unplug.append(time.monotonic())
                emu.unplug()
            if k == 26:
                time.sleep(0.0)
        import threading
        threading.Timer(1.5, emu.restart).start()
        st = d.stream(RandomSource(4), 3.0, on_tick=on_tick)
    t_fail, reason, msg = st.link_losses[0]
    assert reason == "closed" and "unplugged" in msg and emu.port in msg
    assert t_fail - t_unplug[0] < 0.5
    assert st.reconnects == 1 and any("reconnected" in m for m in msgs)
    after = received_angles(emu)  # the restarted board got the rest of the stream
    assert len(after) > 30 and st.sent == 150
    print(f"\nunplug detected after {1000 * (t_fail - t_unplug[0]):.0f} ms; reconnected")


def test_silent_board_is_detected_within_half_a_second(emu):
    t_silent = []
    with Driver(emu.port, out=None, reconnect_s=3.0) as d:
        def on_tick(k, t, a):
            if k == 10:
                t_silent.append(time.monotonic())
                emu.go_silent(True)
            if k == 11:
                import threading
                threading.Timer(1.0, emu.go_silent, (False,)).start()
        st = d.stream(RandomSource(5), 2.5, on_tick=on_tick)
    t_fail, reason, msg = st.link_losses[0]
    assert reason == "silent" and "silent" in msg
    delay = t_fail - t_silent[0]
    assert delay < 0.5 and st.reconnects == 1
    print(f"\nsilent board detected after {1000 * delay:.0f} ms")


def test_lost_board_without_reconnect_raises_a_clear_error(emu):
    with Driver(emu.port, out=None, reconnect_s=0) as d:
        d.connect()
        emu.unplug()
        with pytest.raises(LinkLost, match="closed"):
            d.stream(RandomSource(6), 1.0)


def test_ctrl_c_sends_stop_and_closes(emu):
    class Interrupting(RandomSource):
        def next(self, dt):
            if len(self.sent) == 10:
                raise KeyboardInterrupt
            return super().next(dt)

    d = Driver(emu.port, out=None)
    st = d.stream(Interrupting(7), 5.0)
    d.close()
    assert st.stopped_by == "Ctrl-C" and st.sent == 10
    assert emu.received(P.STOP) and emu.core.state == P.ST_STOPPED
    assert d.link is None


def test_request_stop_api(emu):
    d = Driver(emu.port, out=None)
    src = RandomSource(8)
    st = d.stream(src, 5.0, on_tick=lambda k, t, a: d.request_stop() if k == 4 else None)
    d.close()
    assert st.sent == 5 and st.stopped_by == "request"


def test_dry_run_logs_without_a_port(tmp_path):
    log = tmp_path / "dry.csv"
    with Driver(None, dry_run=True, log=str(log), out=None) as d:
        st = d.stream(RandomSource(9), 0.2)
    rows = log.read_text().splitlines()
    assert st.sent == 10 and sum(",dry,SET_ANGLES," in r for r in rows) == 10


def test_no_firmware_on_the_port_fails_the_handshake(tmp_path):
    m, s = os.openpty()  # a pty nobody answers on
    try:
        with pytest.raises(HandshakeError, match="no relay firmware answering"):
            Driver(os.ttyname(s), boot_s=0.5, out=None).connect()
    finally:
        os.close(m)
        os.close(s)
    with pytest.raises(LinkLost, match="cannot open serial port /nonexistent"):
        Driver("/nonexistent/ttyACM9", out=None).connect()


def test_find_port():
    mega = SimpleNamespace(device="/dev/ttyACM0", vid=0x2341, pid=0x0042, description="Arduino Mega 2560")
    clone = SimpleNamespace(device="/dev/ttyUSB0", vid=0x1A86, pid=0x7523, description="USB2.0-Serial")
    other = SimpleNamespace(device="/dev/ttyS0", vid=None, pid=None, description="n/a")
    assert find_port([other, mega]) == "/dev/ttyACM0"
    assert find_port([other, clone], warn=None) == "/dev/ttyUSB0"
    with pytest.raises(BoardNotFound, match="2 Arduino Megas"):
        find_port([mega, SimpleNamespace(**{**vars(mega), "device": "/dev/ttyACM1"})])
    with pytest.raises(BoardNotFound, match="no Arduino Mega found.*ttyS0"):
        find_port([other])


def test_deploy_command_simulated(tmp_path, capsys):
    rc = main(["deploy", "walk", "--simulate", "--seconds", "2", "--no-render", "--out", str(tmp_path)])
    assert rc == 0
    summ = json.loads((tmp_path / "deploy.json").read_text())
    assert summ["stream"]["sent"] == 100 and summ["stream"]["lost"] == 0
    assert summ["metrics"]["fell"] is False and summ["hello"]["protocol"] == P.PROTOCOL_VERSION
    assert (tmp_path / "frames.csv").exists()


def test_deploy_command_errors(tmp_path, capsys):
    assert main(["deploy", "moonwalk", "--dry-run", "--out", str(tmp_path)]) == 2
    assert "expected a gait" in capsys.readouterr().err
    assert main(["deploy", "walk", "--port", "/nonexistent/tty", "--seconds", "1", "--out", str(tmp_path)]) == 3
    assert "cannot open serial port /nonexistent/tty" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,a,b,c,d,e,f,g,h\n0,45,45,45,45,45,45,45,45\n0.02,45,45,45,45,45,45,45,400\n")
    assert main(["deploy", str(bad), "--dry-run", "--out", str(tmp_path)]) == 2
    assert "row 1, servo 7" in capsys.readouterr().err


def test_terminal_keys_change_speed_and_stop(emu):
    """Keys typed in a terminal (here a pty): '+' speeds the gait up by 10 %, '-' slows it, 'q' stops."""
    from cpgjax.robot.serial import KeyReader
    from cpgjax.live.sources import GaitSource

    m, s = os.openpty()
    term = os.fdopen(s, "r", buffering=1)
    try:
        kr = KeyReader(term)
        assert kr.active
        src = GaitSource("walk", 1.6)

        def on_tick(k, t, a):
            if k == 5:
                os.write(m, b"++")
            if k == 15:
                os.write(m, b"-")
            if k == 25:
                os.write(m, b"q")

        with Driver(emu.port, out=None) as d:
            st = d.stream(src, 5.0, on_tick=on_tick, keys=kr)
        kr.close()
    finally:
        term.close()
        os.close(m)
    assert st.stopped_by == "key" and 26 <= st.sent <= 28
    assert src.period_s == pytest.approx(1.6 / 1.1)
