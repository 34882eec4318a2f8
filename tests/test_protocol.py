"""The serial protocol: round trips, every single-byte corruption and truncation rejected, resynchronisation
after garbage (exhaustive where it can be, property-based with hypothesis elsewhere)."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cpgjax.robot import protocol as P

SETTINGS = settings(max_examples=300, derandomize=True, deadline=None)


def host_frames():
    return [
        P.encode(P.HELLO, 0, bytes([P.PROTOCOL_VERSION])),
        P.encode(P.SET_ANGLES, 17, P.set_angles_payload([45, 20, 80, 135.5, 0, 180, 30.1, 60])),
        P.encode(P.PING, 255, b"\x01\x02\x03\x04"),
        P.encode(P.STOP, 3),
        P.encode(P.STATUS, 200),
    ]


def frames_of(items):
    return [x for x in items if isinstance(x, P.Frame)]


def test_crc_check_value_and_layout():
    assert P.crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE
    f = P.encode(P.SET_ANGLES, 7, P.set_angles_payload([45.0] * 8))
    assert f[0] == P.START and f[1] == P.SET_ANGLES and f[2] == 7 and f[3] == 16 and len(f) == 22
    assert int.from_bytes(f[-2:], "big") == P.crc16(f[1:-2])
    assert np.frombuffer(f[4:20], "<u2").tolist() == [450] * 8


def test_round_trip_every_type():
    payloads = {t: bytes(range(n)) for t, n in P.LENGTHS.items()}
    stream = b"".join(P.encode(t, i, payloads[t]) for i, t in enumerate(P.LENGTHS))
    got = P.Parser(accept=P.HOST_TYPES | P.DEVICE_TYPES).feed(stream)
    assert got == [P.Frame(t, i, payloads[t]) for i, t in enumerate(P.LENGTHS)]


def test_encode_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown"):
        P.encode(0x7F, 0)
    with pytest.raises(ValueError, match="seq"):
        P.encode(P.STOP, 256)
    with pytest.raises(ValueError, match="16 bytes"):
        P.encode(P.SET_ANGLES, 0, b"\x00" * 15)
    with pytest.raises(ValueError, match="8 angles"):
        P.set_angles_payload([45] * 7)
    with pytest.raises(ValueError, match="servo command 3"):
        P.set_angles_payload([45, 45, 45, np.nan, 45, 45, 45, 45])
    with pytest.raises(ValueError, match="servo command 0"):
        P.set_angles_payload([-1, 45, 45, 45, 45, 45, 45, 45])


def test_angles_tenths():
    a = np.array([0, 0.04, 0.05, 45.0, 90.16, 179.95, 180, 6553.5])
    assert P.angles_to_tenths(a).tolist() == [0, 0, 0, 450, 902, 1800, 1800, 65535]
    assert np.allclose(P.parse_angles(P.set_angles_payload([12.3] * 8)), 12.3)


@pytest.mark.parametrize("k", range(5))
def test_every_single_byte_corruption_is_rejected(k):
    """Each byte of each frame type replaced by each of its 255 other values: never decoded as a frame;
    and the next, intact frame is always recovered (exhaustive: 22 bytes x 255 for SET_ANGLES)."""
    frame = host_frames()[k]
    good = P.encode(P.PING, 99, b"OK!!")
    n_cases = 0
    for pos in range(len(frame)):
        for v in range(256):
            if v == frame[pos]:
                continue
            bad = bytearray(frame)
            bad[pos] = v
            out = P.Parser().feed(bytes(bad) + good)
            fr = frames_of(out)
            assert fr[-1:] == [P.Frame(P.PING, 99, b"OK!!")], (pos, v, out)
            assert len(fr) == 1, (pos, v, out)  # nothing from the corrupted frame
            n_cases += 1
    assert n_cases == 255 * len(frame)


@pytest.mark.parametrize("k", range(5))
def test_every_truncation_is_rejected(k):
    """Every prefix of every frame type: never decoded. Followed by a stream of good frames, all of those
    come out (the truncated candidate swallows some of their bytes until its CRC fails, then the scan
    resumes inside it). Followed by one good frame and silence, the frame timeout drops the candidate
    (TRUNCATED) and the good frame comes out. (A truncated frame thus delays the next one by up to the
    frame timeout, 50 ms, when nothing follows it.)"""
    frame = host_frames()[k]
    goods = [P.encode(P.STOP, i) for i in range(5)]  # 30 bytes: more than any candidate can swallow
    want = [P.Frame(P.STOP, i, b"") for i in range(5)]
    for n in range(1, len(frame)):
        assert frames_of(P.Parser().feed(frame[:n])) == []
        out = P.Parser().feed(frame[:n] + b"".join(goods))
        assert frames_of(out) == want, (n, out)
        now = [0.0]
        p = P.Parser(frame_timeout=0.05, clock=lambda: now[0])
        out = p.feed(frame[:n] + goods[0])
        now[0] = 0.2
        out += p.feed(b"")
        assert any(isinstance(r, P.Reject) for r in out), (n, out)  # TRUNCATED, or BAD_* if the next frame
        # made the candidate fail first
        assert frames_of(out) == want[:1], (n, out)


def test_reject_codes_and_counters():
    p = P.Parser()
    f = bytearray(P.encode(P.SET_ANGLES, 5, P.set_angles_payload([45] * 8)))
    f[-1] ^= 1
    assert p.feed(bytes(f)) == [P.Reject(P.BAD_CRC, 5, 5)]
    assert p.feed(bytes([P.START, 0x42])) == [P.Reject(P.BAD_TYPE, 0x42, 0)]
    assert p.feed(bytes([P.START, P.STOP, 9, 3])) == [P.Reject(P.BAD_LENGTH, 3, 9)]
    assert p.rejects == {P.BAD_CRC: 1, P.BAD_TYPE: 1, P.BAD_LENGTH: 1}
    # the device-direction parser refuses host types and vice versa
    assert P.Parser(accept=P.DEVICE_TYPES).feed(P.encode(P.STOP, 0))[0].code == P.BAD_TYPE
    assert P.Parser().feed(P.encode(P.ACK, 0, b"\0" * 4))[0].code == P.BAD_TYPE


def test_garbage_bytes_are_counted():
    p = P.Parser()
    garbage = bytes([1, 2, 3, P.START, 0x55, 7, 8])  # 7 bytes, one false start
    out = p.feed(garbage + P.encode(P.STOP, 4))
    assert frames_of(out) == [P.Frame(P.STOP, 4, b"")]
    assert p.dropped_bytes == len(garbage)


def test_payload_structs_round_trip():
    h = P.Hello(1, (1, 2), 8, 250, 600, (False, True, True, False, True, False, True, False), 45.0,
                tuple((0.0 + i, 180.0 - i) for i in range(8)), tuple(-3.5 + i for i in range(8)))
    assert len(h.pack()) == P.LENGTHS[P.HELLO_REPLY] and P.Hello.unpack(h.pack()) == h
    s = P.Status(10, 3, 1, 2, 3, 4, 5, P.ST_WATCHDOG, 1, tuple(45.0 + i for i in range(8)))
    assert len(s.pack()) == P.LENGTHS[P.STATUS_REPLY] and P.Status.unpack(s.pack()) == s
    assert P.parse_ack(P.ack_payload(P.SET_ANGLES, 3, 70000)) == (P.SET_ANGLES, 3, 0xFFFF)
    assert P.parse_nack(P.nack_payload(P.BAD_CRC, 300, 2)) == (P.BAD_CRC, 300 & 0xFF, 2)


frame_st = st.one_of(
    st.builds(lambda s, a: P.encode(P.SET_ANGLES, s, P.set_angles_payload(a)), st.integers(0, 255),
              st.lists(st.floats(0, 180), min_size=8, max_size=8)),
    st.builds(lambda s: P.encode(P.STOP, s), st.integers(0, 255)),
    st.builds(lambda s, b: P.encode(P.PING, s, b), st.integers(0, 255), st.binary(min_size=4, max_size=4)),
    st.builds(lambda s: P.encode(P.HELLO, s, bytes([1])), st.integers(0, 255)),
)


@SETTINGS
@given(st.lists(st.tuples(st.binary(max_size=40), frame_st), min_size=1, max_size=8), st.integers(1, 23))
def test_frames_survive_garbage_and_any_chunking(items, chunk):
    """Frames separated by random garbage, fed in chunks of any size: every frame comes out, in order."""
    stream = b"".join(g + f for g, f in items)
    p = P.Parser()
    out = []
    for i in range(0, len(stream), chunk):
        out += p.feed(stream[i:i + chunk])
    want = [P.decode_all(f)[0] for _, f in items]
    got = frames_of(out)
    # garbage may by chance hold a valid frame (~2^-16 per false start): the real ones are a subsequence
    it = iter(got)
    assert all(any(w == g for g in it) for w in want), (want, got)


@SETTINGS
@given(frame_st, st.integers(0, 10_000), st.integers(1, 255))
def test_random_single_byte_corruption(frame, pos, xor):
    bad = bytearray(frame)
    bad[pos % len(frame)] ^= xor
    assert frames_of(P.Parser().feed(bytes(bad))) == []


@SETTINGS
@given(frame_st, st.integers(0, 10_000), st.integers(1, 2**16 - 1))
def test_random_two_byte_burst_corruption(frame, pos, xor):
    """CRC-16 catches every burst of up to 16 bits: two adjacent bytes flipped."""
    bad = bytearray(frame)
    i = pos % (len(frame) - 1)
    bad[i] ^= xor >> 8
    bad[i + 1] ^= xor & 0xFF
    assert frames_of(P.Parser().feed(bytes(bad))) == [] or bytes(bad) == frame
