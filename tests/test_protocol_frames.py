import numpy as np
import pytest

from protocol import mavlink_vamex as mv
from protocol.frames import FrameParser, count_frames, split_frames

_sender = mv.MAVLink(None, srcSystem=7, srcComponent=1)


def heartbeat() -> bytes:
    return mv.MAVLink_heartbeat_message(mv.MAV_TYPE_HEXAROTOR, mv.MAV_AUTOPILOT_GENERIC, 0, 0, 4, 3).pack(_sender)


def rope(t: int = 1) -> bytes:
    return mv.MAVLink_rope_state_message(t, 1, 2, -20, 0.1, 0.2, 0.3, 20.0, 1.0, 1.4, 0.5).pack(_sender)


def parser() -> FrameParser:
    return FrameParser(mv.MAVLink(None))


def test_split_and_count_frames():
    a, b = heartbeat(), rope()
    assert split_frames(a + b) == [a, b]
    assert count_frames(a + b) == 2
    assert count_frames(a + b[:-1]) == 1
    with pytest.raises(ValueError):
        split_frames(a + b[:-1])


def test_several_frames_in_one_chunk_give_several_messages():
    p = parser()
    msgs = p.feed(heartbeat() + rope(1) + rope(2), end_of_datagram=True)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "ROPE_STATE", "ROPE_STATE"]
    assert [m.time_usec for m in msgs[1:]] == [1, 2]
    assert p.counters.rx_frames == 3 and p.counters.rx_bad_crc == 0


def test_stream_bytes_one_at_a_time():
    p = parser()
    data = heartbeat() + rope(5)
    out = []
    for k in range(len(data)):
        out += p.feed(data[k : k + 1])
    assert [m.get_type() for m in out] == ["HEARTBEAT", "ROPE_STATE"]


@pytest.mark.parametrize("end_of_datagram", [True, False])
def test_flipped_payload_byte_is_dropped_counted_and_next_frame_survives(end_of_datagram):
    bad = bytearray(rope(1))
    bad[14] ^= 0x40  # inside the payload: only the CRC can tell
    p = parser()
    msgs = p.feed(bytes(bad) + rope(2), end_of_datagram=end_of_datagram)
    assert [(m.get_type(), m.time_usec) for m in msgs] == [("ROPE_STATE", 2)]
    assert p.counters.rx_bad_crc == 1
    assert p.counters.rx_bad_bytes == len(bad)


def test_corrupt_length_byte_costs_only_its_own_frame_in_a_datagram():
    bad = bytearray(rope(1))
    bad[1] = 200  # claims a longer payload than the datagram holds
    p = parser()
    msgs = p.feed(bytes(bad) + rope(2) + heartbeat(), end_of_datagram=True)
    assert [m.get_type() for m in msgs] == ["ROPE_STATE", "HEARTBEAT"]
    assert msgs[0].time_usec == 2
    assert p.counters.rx_truncated == 1


def test_truncated_datagram_does_not_eat_the_next_datagram():
    p = parser()
    assert p.feed(rope(1)[:20], end_of_datagram=True) == []
    msgs = p.feed(rope(2), end_of_datagram=True)
    assert [m.time_usec for m in msgs] == [2]
    assert p.counters.rx_truncated == 1


def test_random_garbage_never_raises_and_is_counted():
    rng = np.random.default_rng(3)
    p = parser()
    for _ in range(300):
        junk = rng.integers(0, 256, rng.integers(1, 300), dtype=np.uint8).tobytes()
        # sprinkle magic bytes so that the parser tries plenty of candidate frames
        junk = junk.replace(b"\x00", b"\xfd")
        assert p.feed(junk, end_of_datagram=True) == []
    assert p.counters.rx_bad_bytes > 0
    assert p.counters.rx_frames == 0
    msgs = p.feed(heartbeat(), end_of_datagram=True)  # and it still works afterwards
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]


def test_unknown_message_id_is_counted_not_passed_on():
    frame = bytearray(heartbeat())
    frame[7] = 0x99  # message id 0x00EE99 = 61081: not in the dialect
    frame[8] = 0xEE
    frame[9] = 0x00
    p = parser()
    assert p.feed(bytes(frame) + rope(3), end_of_datagram=True)[0].time_usec == 3
    assert p.counters.rx_unknown == 1


def test_false_frame_start_inside_a_corrupt_frame_does_not_stall_a_stream():
    bad = bytearray(rope(1))
    bad[14], bad[15] = 0xFD, 0xC8  # corrupt payload that looks like the header of a 212-byte frame
    p = parser()
    msgs = p.feed(bytes(bad) + rope(2), end_of_datagram=False)  # TCP: more bytes might follow
    assert [m.time_usec for m in msgs] == [2]
    assert p.counters.rx_bad_crc == 1
