"""The flight software's side of the compiled step: one datagram -> the step's sensor frame (issue 12).

vamex-sim sends each lockstep step as one datagram (protocol/hot_encode.py): the sensor messages,
SENSOR_STEP, HIL_STATE_QUATERNION, ROPE_STATE. Message by message, the flight software decodes
each sensor message into a dict (protocol/codec.py) and protocol/sensor_messages.FrameAssembler
files them until the state closes the step (about 80 us per exchange). ``decode_step_into``
checks and decodes the whole datagram in one compiled call and writes the frame that
FrameAssembler would close. Given the origin's geodesy constants, it also decodes the two truth
messages into the 19 numbers the autopilot's controller reads (Autopilot._decode_into, bit for
bit); the light messages of the two stay for telemetry, built after the answer has gone.

It takes only the ordinary datagram: unsigned MAVLink 2 frames with good CRCs, all from the
vehicle's system, each sensor message at most once, then SENSOR_STEP listing exactly those, then
HIL_STATE_QUATERNION and ROPE_STATE, all of the same time, nothing else and nothing after, and
every value one the codec's decoders accept. Anything else (a lost or repeated message, a
re-send, a corrupt byte, a value the codec refuses, a message of another kind) returns a
negative status and the caller takes the message-by-message path, which then counts and
decides as before; nothing is consumed until the caller accepts the result
(FrameAssembler.close_whole_step). tests/test_protocol_hot_decode.py compares the frames with
FrameAssembler's over random steps and spoiled datagrams.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from protocol import codec
from protocol import sensor_frame as F
from protocol.hot_encode import (
    BR_COUNT, BR_IDS, BR_RANGES, BR_TIME, BR_VALID, DS_CUR, DS_MAX, DS_MIN, DS_MS, DS_QUALITY, HQ_ALT, HQ_LAT,
    HQ_LON, HQ_P, HQ_Q, HQ_Q0, HQ_R, HQ_TIME, HQ_VX, HS_BITS, HS_P, HS_TIME, HS_XACC, HS_XGYRO, MAX_ITEMS,
    N_SLOTS, OF_DIST, OF_DT, OF_QUALITY, OF_TIME, OF_X, OF_Y, RN_CHI, RN_FLAGS, RN_GAMMA, RN_TENSION, RN_TIME,
    RS_TIME, RS_X, S_BEACONS, S_DISTANCE, S_FLOW, S_HIL_SENSOR, S_HIL_STATE, S_ROPE_SENSOR, S_ROPE_STATE,
    S_SENSOR_STEP, SLOT_BITS, SLOT_TABLE, SS_COUNT, SS_MESSAGES, SS_TIME, TYPE_TABLE, _F32_PI, _ROPE_ANGLES,
    _ROPE_BITS, _ROPE_SAT, _ROPE_TENSION, _x25,
)
from protocol.hot_codec import LAYOUTS
from protocol.sensor_messages import ALL_BITS, CLOSED

_OF_GYRO = LAYOUTS[SLOT_TABLE[S_FLOW, 0]].names.index("integrated_xgyro")
_HS_PALT = LAYOUTS[SLOT_TABLE[S_HIL_SENSOR, 0]].names.index("pressure_alt")
_HS_TEMP = LAYOUTS[SLOT_TABLE[S_HIL_SENSOR, 0]].names.index("temperature")
_ALLOWED = codec.HIL_SENSOR_ALLOWED_BITS
_ACC_BITS, _GYRO_BITS = codec.HIL_SENSOR_ACCEL_BITS, codec.HIL_SENSOR_GYRO_BITS
_P_BIT, _PALT_BIT, _TEMP_BIT = (codec.HIL_SENSOR_PRESSURE_BIT, codec.HIL_SENSOR_PRESSURE_ALT_BIT,
                                codec.HIL_SENSOR_TEMPERATURE_BIT)
_Q_INVALID = codec.DISTANCE_QUALITY_INVALID
_VALID_WORDS = (F.F_IMU_VALID, F.F_BARO_VALID, F.F_ALT_VALID, F.F_FLOW_VALID, F.F_ROPE_FLAGS, F.F_BEACON_COUNT)

# info[] written by decode_step_into
I_TIME, I_SENSOR_MESSAGES, I_FRAMES, I_STATE_POS, I_IMU_DROPPED, I_TRUTH, N_INFO = range(7)
# truth[] written by decode_step_into: navigation state 13 (r, v, q, omega), balloon relative state 6
N_TRUTH = 19
# why a datagram went the message-by-message way (negative statuses)
NOT_ORDINARY, CODEC_DECIDES = -1, -2


@njit(cache=True)
def _slot_of(msg_id):
    for s in range(N_SLOTS):
        if SLOT_TABLE[s, 0] == msg_id:
            return s
    return -1


@njit(cache=True)
def _unpack(data, start, plen, slot, vals, f32bits):
    """The payload at data[start:start + plen] (zero-extended to its full size) into vals, wire
    order, as pymavlink unpacks it: integers as themselves, floats as float32 values."""
    n = SLOT_TABLE[slot, 2]
    p = 0
    u32 = f32bits.view(np.uint32)
    for i in range(n):
        code = TYPE_TABLE[slot, i]
        size = 4 if code == 9 else 1 if code <= 2 else 2 if code <= 4 else 4 if code <= 6 else 8
        w = np.int64(0)
        for k in range(size):
            b = data[start + p + k] if p + k < plen else 0
            w |= np.int64(b) << (8 * k)
        p += size
        if code == 9:
            u32[0] = np.uint32(w)
            vals[i] = float(f32bits[0])
        elif code == 2 or code == 4 or code == 6:      # signed: sign-extend
            bits = 8 * size
            if w >= np.int64(1) << (bits - 1):
                w -= np.int64(1) << bits
            vals[i] = float(w)
        else:
            vals[i] = float(w)


@njit(cache=True)
def _hil_sensor(v, f):
    """codec.decode_hil_sensor + FrameAssembler._fill; False where the codec refuses."""
    bits = np.int64(v[HS_BITS])
    if bits & ~_ALLOWED:
        return False
    acc = bits & _ACC_BITS
    gyr = bits & _GYRO_BITS
    if (acc and acc != _ACC_BITS) or (gyr and gyr != _GYRO_BITS):
        return False
    for i in range(3):
        if (acc and not math.isfinite(v[HS_XACC + i])) or (gyr and not math.isfinite(v[HS_XGYRO + i])):
            return False
    if bits & _P_BIT and not (math.isfinite(v[HS_P]) and v[HS_P] > 0.0):
        return False
    if (bits & _PALT_BIT and not math.isfinite(v[_HS_PALT])) or (bits & _TEMP_BIT and not math.isfinite(v[_HS_TEMP])):
        return False
    if acc and gyr:                 # F_IMU_DT once the step's time is known (decode_step_into)
        for i in range(3):
            f[F.F_ACC + i] = v[HS_XACC + i]
            f[F.F_GYR + i] = v[HS_XGYRO + i]
        f[F.F_IMU_VALID] = 1.0
    if bits & _P_BIT:
        f[F.F_BARO_VALID] = 1.0
        f[F.F_BARO_P] = v[HS_P] * 100.0
    return True


@njit(cache=True)
def _distance(v, f):
    """codec.decode_distance_sensor + _fill."""
    lo, hi, cur = v[DS_MIN], v[DS_MAX], v[DS_CUR]
    if lo > hi:
        return False
    if lo <= cur <= hi and v[DS_QUALITY] != _Q_INVALID:
        f[F.F_ALT_VALID] = 1.0
        f[F.F_ALT_RANGE] = cur / 100.0
    return True


@njit(cache=True)
def _flow(v, f):
    """codec.decode_hil_optical_flow + _fill."""
    q, dt = v[OF_QUALITY], v[OF_DT]
    if q > 0:
        if dt == 0 or not (math.isfinite(v[OF_X]) and math.isfinite(v[OF_Y])):
            return False
    for i in range(3):
        if not math.isfinite(v[_OF_GYRO + i]):
            return False
    d = v[OF_DIST]
    if not math.isfinite(d):
        return False
    f[F.F_FLOW_DT] = dt * 1e-6
    f[F.F_FLOW_QUALITY] = q
    f[F.F_FLOW_DIST] = math.nan if d < 0.0 else d
    if q > 0:
        f[F.F_FLOW_VALID] = 1.0
        f[F.F_FLOW_X] = v[OF_X]
        f[F.F_FLOW_Y] = v[OF_Y]
    return True


@njit(cache=True)
def _beacons(v, f):
    """codec.decode_beacon_ranges + _fill."""
    n = np.int64(v[BR_COUNT])
    valid = np.int64(v[BR_VALID])
    if n > F.MAX_BEACONS or valid >> n:
        return False
    for i in range(n):
        for j in range(i):
            if v[BR_IDS + i] == v[BR_IDS + j]:
                return False
        r = v[BR_RANGES + i]
        if valid >> i & 1 and not (math.isfinite(r) and r >= 0.0):
            return False
    f[F.F_BEACON_COUNT] = n
    for i in range(n):
        f[F.F_BEACON + 2 * i] = v[BR_IDS + i]
        f[F.F_BEACON + 2 * i + 1] = v[BR_RANGES + i] if valid >> i & 1 else math.nan
    return True


@njit(cache=True)
def _rope_sensor(v, f):
    """codec.decode_rope_sensor + _fill."""
    flags = np.int64(v[RN_FLAGS])
    if flags & ~_ROPE_BITS or (flags & _ROPE_SAT and not flags & _ROPE_TENSION):
        return False
    g, c, t = v[RN_GAMMA], v[RN_CHI], v[RN_TENSION]
    if flags & _ROPE_ANGLES and not (math.isfinite(g) and math.isfinite(c) and abs(g) <= _F32_PI
                                     and abs(c) <= _F32_PI):
        return False
    if flags & _ROPE_TENSION and not math.isfinite(t):
        return False
    f[F.F_ROPE_FLAGS] = flags
    if flags & _ROPE_ANGLES:
        f[F.F_ROPE_GAMMA] = g
        f[F.F_ROPE_CHI] = c
    if flags & _ROPE_TENSION:
        f[F.F_ROPE_TENSION] = t
    return True


@njit(cache=True)
def _time_of(slot, v):
    if slot == S_DISTANCE:
        return np.int64(v[DS_MS]) * 1000
    if slot == S_HIL_SENSOR:
        return np.int64(v[HS_TIME])
    if slot == S_FLOW:
        return np.int64(v[OF_TIME])
    if slot == S_BEACONS:
        return np.int64(v[BR_TIME])
    if slot == S_ROPE_SENSOR:
        return np.int64(v[RN_TIME])
    if slot == S_SENSOR_STEP:
        return np.int64(v[SS_TIME])
    if slot == S_HIL_STATE:
        return np.int64(v[HQ_TIME])
    return np.int64(v[RS_TIME])


@njit(cache=True)
def imu_interval_us(t, period_us, last_closed, period_seen):
    """FrameAssembler._close's length of the IMU mean of step t, -1 for none (-1 arguments: None)."""
    if period_us >= 0:
        return period_us
    if last_closed >= 0:
        return t - last_closed
    return period_seen if t > 0 else -1


@njit(cache=True)
def geodetic_to_ned_into(lat_deg, lon_deg, h_m, g, out):
    """protocol/geodesy.geodetic_to_ned (geodetic_to_ecef, then ecef_to_ned) with the same
    operations in the same order, into out[0:3]; g = hot_encode.geodesy_constants(origin)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    a, e2 = g[12], g[13]
    sl, cl = math.sin(lat), math.cos(lat)
    n = a / math.sqrt(1.0 - e2 * sl * sl)
    x = (n + h_m) * cl * math.cos(lon)
    y = (n + h_m) * cl * math.sin(lon)
    z = (n * (1.0 - e2) + h_m) * sl
    dx, dy, dz = x - g[0], y - g[1], z - g[2]
    out[0] = g[3] * dx + g[4] * dy + g[5] * dz
    out[1] = g[6] * dx + g[7] * dy + g[8] * dz
    out[2] = g[9] * dx + g[10] * dy + g[11] * dz


@njit(cache=True)
def _nav_truth(v, g, truth):
    """HIL_STATE_QUATERNION's wire values -> truth[0:13] as Autopilot._decode_into computes them;
    False where it would name a fault (then its Python decides and says why)."""
    q0, q1, q2, q3 = v[HQ_Q0], v[HQ_Q0 + 1], v[HQ_Q0 + 2], v[HQ_Q0 + 3]
    wx, wy, wz = v[HQ_P], v[HQ_Q], v[HQ_R]
    lat, lon = v[HQ_LAT], v[HQ_LON]
    if not math.isfinite(q0 + q1 + q2 + q3 + wx + wy + wz):
        return False
    if not (-900_000_000 <= lat <= 900_000_000 and -1_800_000_000 <= lon <= 1_800_000_000):
        return False
    qn = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    if not 0.81 < qn < 1.21:
        return False
    geodetic_to_ned_into(lat / 1e7, lon / 1e7, v[HQ_ALT] / 1e3, g, truth)
    for i in range(3):
        truth[3 + i] = v[HQ_VX + i] / 100.0
    truth[6], truth[7], truth[8], truth[9] = q0, q1, q2, q3
    truth[10], truth[11], truth[12] = wx, wy, wz
    return True


@njit(cache=True)
def _rope_truth(v, truth):
    """ROPE_STATE's wire values -> truth[13:19] (x, y, z, vx, vy, vz), with _decode_into's checks."""
    s = 0.0
    for i in range(6):
        s += v[RS_X + i]
    if not math.isfinite(s + v[RS_X + 6] + v[RS_X + 7] + v[RS_X + 8] + v[RS_X + 9]):
        return False
    if v[RS_X + 6] < 0.0:
        return False
    for i in range(6):
        truth[13 + i] = v[RS_X + i]
    return True


@njit(cache=True)
def decode_step_into(data, sysid, period_us, last_closed, period_seen, frame, info, g, truth):
    """One ordinary step datagram (module docstring) -> frame (filled as FrameAssembler closes
    it after a step closed at last_closed, with its period_us and period_seen; -1 for None) and
    info: [time, sensor messages, frames, offset of HIL_STATE_QUATERNION, IMU mean dropped, truth
    decoded]. With g (geodesy_constants; an empty array: not asked) the two truth messages go into
    truth[0:19] and info[I_TRUTH] = 1, or 0 where Autopilot._decode_into would name a fault.
    Returns 0, or NOT_ORDINARY / CODEC_DECIDES (frame and info are then garbage)."""
    n = data.shape[0]
    vals = np.empty(MAX_ITEMS)
    f32bits = np.zeros(1, np.float32)
    for i in range(F.N_FRAME):
        frame[i] = math.nan
    for k in _VALID_WORDS:
        frame[k] = 0.0
    frame[F.F_IMU_DT] = 0.0
    info[I_IMU_DROPPED] = 0
    want_truth = g.shape[0] > 0
    truth_ok = want_truth
    pos = 0
    seen = 0              # slots seen, as bits
    stage = 0             # 0: sensor messages, 1: after SENSOR_STEP, 2: after the state, 3: after ROPE_STATE
    t = np.int64(-1)
    frames = 0
    sensor_bits = 0
    n_sensor = 0
    while pos < n:
        if n - pos < 12 or data[pos] != 0xFD or data[pos + 2] != 0 or data[pos + 5] != sysid:
            return NOT_ORDINARY       # not MAVLink 2, truncated, signed or incompatible, another system
        plen = data[pos + 1]
        end = pos + 10 + plen
        if end + 2 > n:
            return NOT_ORDINARY
        msg_id = np.int64(data[pos + 7]) | (np.int64(data[pos + 8]) << 8) | (np.int64(data[pos + 9]) << 16)
        slot = _slot_of(msg_id)
        if slot < 0 or plen > SLOT_TABLE[slot, 3]:
            return NOT_ORDINARY
        crc = _x25(data, pos + 1, end, SLOT_TABLE[slot, 1])
        if data[end] != crc & 0xFF or data[end + 1] != crc >> 8:
            return NOT_ORDINARY
        if seen >> slot & 1:
            return NOT_ORDINARY       # a message twice
        seen |= 1 << slot
        _unpack(data, pos + 10, plen, slot, vals, f32bits)
        ts = _time_of(slot, vals)
        if t < 0:
            t = ts
        elif ts != t:
            return NOT_ORDINARY
        if slot < S_SENSOR_STEP:
            if stage != 0:
                return NOT_ORDINARY
            if slot == S_HIL_SENSOR:
                ok = _hil_sensor(vals, frame)
            elif slot == S_DISTANCE:
                ok = _distance(vals, frame)
            elif slot == S_FLOW:
                ok = _flow(vals, frame)
            elif slot == S_BEACONS:
                ok = _beacons(vals, frame)
            else:
                ok = _rope_sensor(vals, frame)
            if not ok:
                return CODEC_DECIDES
            sensor_bits |= SLOT_BITS[slot]
            n_sensor += 1
        elif slot == S_SENSOR_STEP:
            if stage != 0:
                return NOT_ORDINARY
            mask, count = np.int64(vals[SS_MESSAGES]), np.int64(vals[SS_COUNT])
            if mask & ~ALL_BITS:
                return CODEC_DECIDES
            pop = 0
            for b in range(8):
                pop += mask >> b & 1
            if count != pop:
                return CODEC_DECIDES
            if mask != sensor_bits:
                return NOT_ORDINARY   # a message missing, or one not announced
            stage = 1
        elif slot == S_HIL_STATE:
            if stage != 1:
                return NOT_ORDINARY
            info[I_STATE_POS] = pos
            if truth_ok:
                truth_ok = _nav_truth(vals, g, truth)
            stage = 2
        else:
            if stage != 2:
                return NOT_ORDINARY
            if truth_ok:
                truth_ok = _rope_truth(vals, truth)
            stage = 3
        frames += 1
        pos = end + 2
    if stage != 3:
        return NOT_ORDINARY
    if frame[F.F_IMU_VALID] == 1.0:
        dt = imu_interval_us(t, period_us, last_closed, period_seen)
        if dt < 0:                  # no interval yet: the mean is dropped (counted by the caller)
            for i in range(3):
                frame[F.F_ACC + i] = math.nan
                frame[F.F_GYR + i] = math.nan
            frame[F.F_IMU_VALID] = 0.0
            info[I_IMU_DROPPED] = 1
        else:
            frame[F.F_IMU_DT] = dt * 1e-6
    frame[F.F_TIME] = t
    info[I_TIME] = t
    info[I_SENSOR_MESSAGES] = n_sensor
    info[I_FRAMES] = frames
    info[I_TRUTH] = 1 if truth_ok else 0
    return 0


def close_whole_step(fa, data: bytes, sysid: int):
    """FrameAssembler.decode_whole_step's work: decode, then the assembler's state as if the
    datagram's messages had been fed one by one. With fa.truth_geodesy set, the truth numbers
    go into fa.truth and fa.truth_ok says whether they are there."""
    args = whole_step_inputs(fa, data)
    if args is None:
        return None
    data_u8, period, last, seen = args
    frame = np.empty(F.N_FRAME)
    info = fa._whole_info
    fa.truth_ok = False
    if decode_step_into(data_u8, sysid, period, last, seen, frame, info, fa.truth_geodesy, fa.truth) != 0:
        return None
    return whole_step_closed(fa, frame, info)


def whole_step_inputs(fa, data: bytes):
    """decode_step_into's arguments from the assembler's state: (data as uint8, period_us,
    last_closed, period_seen), each -1 for None; None where only the messages can decide."""
    if fa._t is not None:                 # a step half assembled: only the messages can finish it
        return None
    last, seen, period = fa.last_closed, fa._period_seen, fa.period_us
    # int64 arguments only: a time past that (a garbage state's uint64) would make numba compile
    # another version of decode_step_into, for seconds, in the middle of the lockstep
    for v in (last, seen, period):
        if v is not None and not -_INT62 < v < _INT62:
            return None
    if type(data) is not bytes:           # a writable buffer is another numba type: another compile
        data = bytes(data)
    return np.frombuffer(data, np.uint8), _opt(period), _opt(last), _opt(seen)


def whole_step_closed(fa, frame, info):
    """The assembler's state after a datagram decode_step_into decoded (status 0): (frame,
    offset of HIL_STATE_QUATERNION, frames), or None (a re-send, or a restarted simulator: the
    messages decide), with nothing changed."""
    last = fa.last_closed
    t = int(info[I_TIME])
    if last is not None and t <= last:
        return None
    c = fa.counters
    fa.sensors_seen = fa.announced = True
    if fa.period_us is None and last is not None:
        fa._period_seen = t - last
    if info[I_IMU_DROPPED]:
        c.imu_without_dt += 1
    c.sensor_messages += int(info[I_SENSOR_MESSAGES])
    c.frames += 1
    fa.last_closed = t
    fa.status = CLOSED
    fa.truth_ok = bool(info[I_TRUTH])
    return frame, int(info[I_STATE_POS]), int(info[I_FRAMES])


_INT62 = 1 << 62


def _opt(v) -> int:
    return -1 if v is None else v
