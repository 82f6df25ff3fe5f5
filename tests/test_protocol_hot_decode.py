"""The compiled step decoder (protocol/hot_decode.py) against FrameAssembler fed message by message."""
import copy
import math

import numpy as np

from protocol import codec, hot_encode
from protocol import mavlink_vamex as mv
from protocol import sensor_frame as F
from protocol.geodesy import MARS_ORIGIN
from protocol.sensor_messages import MESSAGE_BITS, FrameAssembler
from test_protocol_hot_encode import WIRE, random_frame, random_state

SYS = 1
# what vamex-fsw feeds its assembler (flightsw/process.py): the sensor messages, SENSOR_STEP and the state
FED = set(MESSAGE_BITS) | {mv.MAVLINK_MSG_ID_SENSOR_STEP, mv.MAVLINK_MSG_ID_HIL_STATE_QUATERNION}


def state_of(fa):
    return (fa.counters.as_dict(), fa.last_closed, fa._period_seen, fa.status, fa.announced, fa.sensors_seen,
            fa._t, dict(fa._pending), fa._mask, fa._announce, fa.first_error)


def by_messages(fa, data):
    """FrameAssembler as vamex-fsw fed it before: every message of the datagram, in order; the
    frame closed by HIL_STATE_QUATERNION (None if it did not close)."""
    mav = mv.MAVLink(None)
    mav.robust_parsing = True
    frame = None
    for m in mav.parse_buffer(data) or []:
        if m.get_type() == "BAD_DATA" or m.get_srcSystem() != SYS or m.get_msgId() not in FED:
            continue
        got = fa.feed(m)
        if m.get_msgId() == mv.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
            frame = got
    return frame


def check(fa, data):
    """The fast path gives FrameAssembler's frame and state, or declines with nothing changed."""
    ref = copy.deepcopy(fa)
    before = state_of(fa)
    fast = fa.decode_whole_step(data, SYS)
    if fast is None:
        assert state_of(fa) == before
        by_messages(fa, data)
        return False
    frame, state_pos, frames = fast
    want = by_messages(ref, data)
    assert want is not None and np.array_equal(frame, want, equal_nan=True)
    assert state_of(fa) == state_of(ref)
    assert data[state_pos + 7] == mv.MAVLINK_MSG_ID_HIL_STATE_QUATERNION and frames >= 3
    return True


def datagram(enc, rng, t_us, frame=None):
    x, out = random_state(rng)
    frame = random_frame(rng, t_us) if frame is None else frame
    data, _, _ = enc.encode(t_us, x, out, frame, int(rng.integers(0, 256)), SYS, 51)
    return data


def test_ordinary_steps_close_as_by_messages():
    rng = np.random.default_rng(3)
    enc = hot_encode.StepEncoder(MARS_ORIGIN, WIRE)
    for period in (None, 4000):
        fa = FrameAssembler(period_us=period)
        fast = 0
        for k in range(1500):
            fast += check(fa, datagram(enc, rng, 4000 * k))
        assert fast == 1500
        assert fa.counters.frames == 1500


def _frames_of(data):
    out, pos = [], 0
    while pos < len(data):
        n = data[pos + 1] + 12
        out.append(data[pos:pos + n])
        pos += n
    return out


def _wild_sensor_message(rng, t_us):
    """A sensor message with values the codec may refuse (NaN, bad bits, out of range)."""
    bad = lambda: float(rng.choice([math.nan, math.inf, 1.0, -1.0, 0.0, 4.0]))
    kind = int(rng.integers(0, 6))
    if kind == 0:
        return mv.MAVLink_hil_sensor_message(t_us, bad(), bad(), bad(), bad(), bad(), bad(), 0, 0, 0, bad(), 0,
                                             bad(), bad(), int(rng.integers(0, 1 << 14)), 0)
    if kind == 1:
        lo, hi = int(rng.integers(0, 500)), int(rng.integers(0, 500))
        return mv.MAVLink_distance_sensor_message(t_us // 1000, lo, hi, int(rng.integers(0, 600)), 0, 0, 25, 255,
                                                  0, 0, [0, 0, 0, 0], int(rng.integers(0, 3)) * 50)
    if kind == 2:
        return mv.MAVLink_hil_optical_flow_message(t_us, 0, int(rng.integers(0, 2)) * 40000, bad(), bad(), bad(),
                                                   0.0, 0.0, 0, int(rng.integers(0, 3)) * 100, 0, bad())
    if kind == 3:
        n = int(rng.integers(0, 20)) % 17
        return mv.MAVLink_beacon_ranges_message(t_us, n, int(rng.integers(0, 1 << 16)),
                                                [int(v) for v in rng.integers(0, 4, 16)], [bad() for _ in range(16)])
    if kind == 4:
        return mv.MAVLink_rope_sensor_message(t_us, bad(), float(rng.choice([0.1, 4.0, math.nan])), bad(),
                                              int(rng.integers(0, 9)))
    return mv.MAVLink_sensor_step_message(t_us, int(rng.integers(0, 64)), int(rng.integers(0, 6)))


def test_spoiled_datagrams_decline_or_agree():
    """Lost, repeated, reordered, corrupt, foreign and refused messages: the fast path declines
    (nothing changed) or gives exactly what the messages give."""
    rng = np.random.default_rng(4)
    enc = hot_encode.StepEncoder(MARS_ORIGIN, WIRE)
    pk = mv.MAVLink(None, srcSystem=SYS, srcComponent=51)
    fa = FrameAssembler()
    declined = agreed = 0
    t = 0
    for k in range(2500):
        t = max(0, t + int(rng.choice([4000, 0, -4000, -2_000_000], p=[0.85, 0.05, 0.05, 0.05])))
        clean = datagram(enc, rng, t)
        parts = _frames_of(clean)
        what = int(rng.integers(0, 8))
        if what == 0 and len(parts) > 3:
            del parts[int(rng.integers(0, len(parts)))]
        elif what == 1:
            i = int(rng.integers(0, len(parts)))
            parts.insert(i, parts[i])
        elif what == 2:
            rng.shuffle(parts)
        elif what == 3:
            b = bytearray(b"".join(parts))
            b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
            parts = [bytes(b)]
        elif what == 4:
            other = mv.MAVLink(None, srcSystem=SYS + 1, srcComponent=51)
            parts.insert(0, mv.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3).pack(other))
        elif what == 5:
            parts.insert(0, _wild_sensor_message(rng, t).pack(pk))
        elif what == 6:
            parts.append(b"\x00\x01")
        for data in (b"".join(parts), clean) if rng.random() < 0.5 else (b"".join(parts),):   # and the re-send
            if check(fa, data):
                agreed += 1
            else:
                declined += 1
    assert declined > 800 and agreed > 150      # both ways taken often


def test_refused_values_go_the_codecs_way():
    rng = np.random.default_rng(8)
    pk = mv.MAVLink(None, srcSystem=SYS, srcComponent=51)
    enc = hot_encode.StepEncoder(MARS_ORIGIN, WIRE)
    for k in range(300):
        t = 4000 * (k + 1)
        x, out = random_state(rng)
        m = _wild_sensor_message(rng, t)
        if m.get_type() == "SENSOR_STEP":
            continue
        bits = {mv.MAVLINK_MSG_ID_HIL_SENSOR: 1, mv.MAVLINK_MSG_ID_DISTANCE_SENSOR: 2,
                mv.MAVLINK_MSG_ID_HIL_OPTICAL_FLOW: 4, mv.MAVLINK_MSG_ID_BEACON_RANGES: 8,
                mv.MAVLINK_MSG_ID_ROPE_SENSOR: 16}[m.get_msgId()]
        empty = F.new_frame()
        empty[F.F_TIME] = t
        tail = _frames_of(enc.encode(t, x, out, empty, 0, SYS, 51)[0])[1:]     # HIL + ROPE
        data = m.pack(pk) + mv.MAVLink_sensor_step_message(t, bits, 1).pack(pk) + b"".join(tail)
        fa = FrameAssembler()
        try:
            decoded = {mv.MAVLINK_MSG_ID_HIL_SENSOR: codec.decode_hil_sensor,
                       mv.MAVLINK_MSG_ID_DISTANCE_SENSOR: codec.decode_distance_sensor,
                       mv.MAVLINK_MSG_ID_HIL_OPTICAL_FLOW: codec.decode_hil_optical_flow,
                       mv.MAVLINK_MSG_ID_BEACON_RANGES: codec.decode_beacon_ranges,
                       mv.MAVLINK_MSG_ID_ROPE_SENSOR: codec.decode_rope_sensor}[m.get_msgId()](
                mv.MAVLink(None).decode(bytearray(m.pack(pk))))
        except codec.CodecError:
            decoded = None
        fast = check(fa, data)
        assert fast == (decoded is not None)


def test_garbage_times_never_compile_another_version():
    """A garbage state's uint64 time closed by the messages must not reach the compiled decoder
    as an argument: numba would compile a uint64 version of it, for seconds, mid-lockstep (the
    fuzz test saw a ground-station command go unanswered for 3 s)."""
    from protocol import hot_decode
    rng = np.random.default_rng(12)
    enc = hot_encode.StepEncoder(MARS_ORIGIN, WIRE)
    fa = FrameAssembler()
    fa.decode_whole_step(datagram(enc, rng, 4000), SYS)
    before = len(hot_decode.decode_step_into.signatures)
    for huge in (2 ** 64 - 1, 2 ** 63, -(2 ** 63) - 1):
        fa = FrameAssembler()
        fa.last_closed = huge if huge > 0 else None
        fa._period_seen = huge
        assert fa.decode_whole_step(datagram(enc, rng, 8000), SYS) is None
    assert FrameAssembler().decode_whole_step(bytearray(datagram(enc, rng, 0)), SYS) is not None
    assert len(hot_decode.decode_step_into.signatures) == before


def _autopilot_truth(data, state_pos):
    """What the autopilot decodes from the step's two truth messages (Autopilot._decode_into):
    the 19 numbers, or None with the fault it names."""
    from flightsw.autopilot import Autopilot
    from flightsw.control.controller_params import load_controller_params
    from protocol.hot_codec import parse_frames
    ap = _autopilot_truth.ap = getattr(_autopilot_truth, "ap", None) or Autopilot(load_controller_params())
    hil, rope = parse_frames(data[state_pos:], None, light=True)[0]
    fault = ap._decode_into(hil, rope)
    return None if fault is not None else np.array(ap._nav + ap._rel)


def _truth_message(rng, t_us, x, out):
    """HIL_STATE_QUATERNION and ROPE_STATE with one value the autopilot refuses, or none."""
    hil = codec.encode_hil_state(t_us, x[0:3], x[3:6], x[6:10], x[10:13], out[0:3], MARS_ORIGIN)
    rope = codec.encode_rope_state(t_us, out[3:6], out[6:9], *out[9:13])
    what = int(rng.integers(0, 8))
    if what == 0:
        hil.attitude_quaternion = [math.nan, 0.0, 0.0, 0.0]
    elif what == 1:
        hil.yawspeed = math.inf
    elif what == 2:
        hil.attitude_quaternion = [q * float(rng.choice([0.85, 0.95, 1.05, 1.15])) for q in hil.attitude_quaternion]
    elif what == 3:
        hil.lat = int(rng.choice([900_000_001, -900_000_001, 899_999_999]))
    elif what == 4:
        hil.lon = int(rng.choice([1_800_000_001, -1_800_000_001, -1_799_999_999]))
    elif what == 5:
        rope.length = float(rng.choice([-0.5, 0.0, math.nan]))
    elif what == 6:
        setattr(rope, str(rng.choice(["vx", "tension", "chi"])), float(rng.choice([math.nan, -math.inf])))
    return hil, rope


def test_truth_numbers_are_the_autopilots():
    """The 19 truth numbers decoded in the compiled step are bit for bit what the autopilot's
    Python decodes from the two messages, and every state it refuses is left to it."""
    from protocol.hot_decode import N_TRUTH
    rng = np.random.default_rng(21)
    enc = hot_encode.StepEncoder(MARS_ORIGIN, WIRE)
    pk = mv.MAVLink(None, srcSystem=SYS, srcComponent=51)
    fa = FrameAssembler()
    fa.truth_geodesy = hot_encode.geodesy_constants(MARS_ORIGIN)
    ok = refused = 0
    for k in range(3000):
        t = 4000 * (k + 1)
        x, out = random_state(rng)
        data = datagram(enc, rng, t)
        if k % 3 == 0:        # the truth messages replaced: some of them refused
            parts = _frames_of(data)
            hil, rope = _truth_message(rng, t, x, out)
            data = b"".join(parts[:-2]) + hil.pack(pk) + rope.pack(pk)
        got = fa.decode_whole_step(data, SYS)
        assert got is not None
        want = _autopilot_truth(data, got[1])
        if want is None:
            assert not fa.truth_ok
            refused += 1
        else:
            assert fa.truth_ok and fa.truth.shape == (N_TRUTH,)
            assert np.array_equal(fa.truth, want), (k, fa.truth - want)
            ok += 1
    assert ok > 2000 and refused > 250


def test_truth_not_asked_is_not_decoded():
    rng = np.random.default_rng(22)
    enc = hot_encode.StepEncoder(MARS_ORIGIN, WIRE)
    fa = FrameAssembler()
    assert fa.decode_whole_step(datagram(enc, rng, 4000), SYS) is not None
    assert not fa.truth_ok
