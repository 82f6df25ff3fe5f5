"""The simulator's step messages compiled: plant outputs and sensor frame -> one datagram (issue 12).

Every lockstep exchange the simulator sends the sensor messages of the step (HIL_SENSOR,
DISTANCE_SENSOR, HIL_OPTICAL_FLOW, BEACON_RANGES, ROPE_SENSOR, then SENSOR_STEP) and
HIL_STATE_QUATERNION + ROPE_STATE. Through protocol/codec.py that is a pymavlink object per
message, built and packed by Python (about 150 us per exchange). ``encode_step_into`` does the
same in one compiled call into a preallocated buffer: the numbers of codec.encode_* (the same
quantisation, float32 rounding and geodesy), framed as hot_codec.encode_frame frames them
(MAVLink 2 header, trailing zeros dropped, x25 CRC with crc_extra). tests/test_protocol_hot_encode.py
compares the bytes with codec + pymavlink over random states and frames.

It takes only the ordinary case. Whenever the codec would refuse a number (NaN where a value is
required, float32 overflow, a field out of range, a malformed sensor frame) it returns a negative
count and the caller takes the codec path, which raises or encodes exactly as before: the compiled
path never decides a refusal, so the codec stays the one numbers policy.

Bit-exactness needs two things numba does not give by itself: CPython's math.hypot (a corrected
sum of squares, Modules/mathmodule.c vector_norm, not the C library's hypot, which differs in the
last bit for 1 in 200 inputs) and the geodesy's order of operations (protocol/geodesy.py), both
written out below. Wire order, types and crc_extra come from hot_codec.LAYOUTS (pymavlink's
generated classes), not from this file.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from protocol import codec
from protocol import mavlink_vamex as mv
from protocol import sensor_frame as F
from protocol.geodesy import GeodeticOrigin
from protocol.hot_codec import LAYOUTS
from protocol.sensor_messages import MESSAGE_BITS, WireSettings

# --- the message table: wire types per item, from pymavlink's classes ---------------------------
_TYPE_CODES = {"uint8_t": 1, "int8_t": 2, "uint16_t": 3, "int16_t": 4, "uint32_t": 5, "int32_t": 6,
               "uint64_t": 7, "int64_t": 8, "float": 9, "double": 10}
# slots in the order of the datagram (sensor messages in codec order, SENSOR_STEP, state)
SLOT_MSG_IDS = (mv.MAVLINK_MSG_ID_HIL_SENSOR, mv.MAVLINK_MSG_ID_DISTANCE_SENSOR,
                mv.MAVLINK_MSG_ID_HIL_OPTICAL_FLOW, mv.MAVLINK_MSG_ID_BEACON_RANGES,
                mv.MAVLINK_MSG_ID_ROPE_SENSOR, mv.MAVLINK_MSG_ID_SENSOR_STEP,
                mv.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mv.MAVLINK_MSG_ID_ROPE_STATE)
(S_HIL_SENSOR, S_DISTANCE, S_FLOW, S_BEACONS, S_ROPE_SENSOR, S_SENSOR_STEP, S_HIL_STATE,
 S_ROPE_STATE) = range(len(SLOT_MSG_IDS))
N_SLOTS = len(SLOT_MSG_IDS)
MAX_ITEMS = max(len(LAYOUTS[i].names) for i in SLOT_MSG_IDS)
SLOT_TABLE = np.zeros((N_SLOTS, 4), dtype=np.int64)        # msg_id, crc_extra, items, payload bytes
TYPE_TABLE = np.zeros((N_SLOTS, MAX_ITEMS), dtype=np.int64)
for _s, _mid in enumerate(SLOT_MSG_IDS):
    _lay = LAYOUTS[_mid]
    SLOT_TABLE[_s] = (_mid, _lay.crc_extra, len(_lay.names), _lay.size)
    TYPE_TABLE[_s, :len(_lay.types)] = [_TYPE_CODES[t] for t in _lay.types]
SLOT_BITS = np.array([MESSAGE_BITS.get(m, 0) for m in SLOT_MSG_IDS], dtype=np.int64)
BUFFER_BYTES = 2048      # one datagram: at most 8 frames of at most 12 + 91 bytes


def _ix(msg_id: int, name: str) -> int:
    return LAYOUTS[msg_id].names.index(name)


_HQ = mv.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
HQ_TIME, HQ_Q0, HQ_P, HQ_Q, HQ_R = (_ix(_HQ, n) for n in ("time_usec", "attitude_quaternion[0]", "rollspeed",
                                                          "pitchspeed", "yawspeed"))
HQ_LAT, HQ_LON, HQ_ALT, HQ_VX, HQ_IAS, HQ_TAS, HQ_XACC = (
    _ix(_HQ, n) for n in ("lat", "lon", "alt", "vx", "ind_airspeed", "true_airspeed", "xacc"))
_RS = mv.MAVLINK_MSG_ID_ROPE_STATE
RS_TIME, RS_X = _ix(_RS, "time_usec"), _ix(_RS, "x")     # x, y, z, vx, vy, vz, length, tension, gamma, chi
_HS = mv.MAVLINK_MSG_ID_HIL_SENSOR
HS_TIME, HS_XACC, HS_XGYRO, HS_P, HS_BITS, HS_ID = (
    _ix(_HS, n) for n in ("time_usec", "xacc", "xgyro", "abs_pressure", "fields_updated", "id"))
_DS = mv.MAVLINK_MSG_ID_DISTANCE_SENSOR
DS_MS, DS_MIN, DS_MAX, DS_CUR, DS_TYPE, DS_ID, DS_ORIENT, DS_COV, DS_HFOV, DS_VFOV, DS_QUALITY = (
    _ix(_DS, n) for n in ("time_boot_ms", "min_distance", "max_distance", "current_distance", "type", "id",
                          "orientation", "covariance", "horizontal_fov", "vertical_fov", "signal_quality"))
_OF = mv.MAVLINK_MSG_ID_HIL_OPTICAL_FLOW
OF_TIME, OF_DT, OF_X, OF_Y, OF_DIST, OF_QUALITY = (
    _ix(_OF, n) for n in ("time_usec", "integration_time_us", "integrated_x", "integrated_y", "distance",
                          "quality"))
_BR = mv.MAVLINK_MSG_ID_BEACON_RANGES
BR_TIME, BR_RANGES, BR_VALID, BR_COUNT, BR_IDS = (
    _ix(_BR, n) for n in ("time_usec", "ranges[0]", "valid", "count", "ids[0]"))
_RN = mv.MAVLINK_MSG_ID_ROPE_SENSOR
RN_TIME, RN_GAMMA, RN_CHI, RN_TENSION, RN_FLAGS = (
    _ix(_RN, n) for n in ("time_usec", "gamma", "chi", "tension", "flags"))
_SS = mv.MAVLINK_MSG_ID_SENSOR_STEP
SS_TIME, SS_MESSAGES, SS_COUNT = (_ix(_SS, n) for n in ("time_usec", "messages", "count"))

_HIL_SENSOR_IMU_BITS = codec.HIL_SENSOR_ACCEL_BITS | codec.HIL_SENSOR_GYRO_BITS
_HIL_SENSOR_P_BIT = codec.HIL_SENSOR_PRESSURE_BIT
_M_S2_PER_MG = codec.M_S2_PER_MG
_F32_PI = float(np.float32(math.pi))
_ROPE_BITS = (codec.ROPE_SENSOR_ANGLES_VALID | codec.ROPE_SENSOR_TENSION_VALID
              | codec.ROPE_SENSOR_TENSION_SATURATED)
_ROPE_ANGLES, _ROPE_TENSION, _ROPE_SAT = (codec.ROPE_SENSOR_ANGLES_VALID, codec.ROPE_SENSOR_TENSION_VALID,
                                          codec.ROPE_SENSOR_TENSION_SATURATED)
_T_MAX = 2.0 ** 53       # times past this go the codec's way (float64 holds integers exactly below it)


# --- constants of one simulator, computed once by the codec's own Python ----------------------
def geodesy_constants(origin: GeodeticOrigin) -> np.ndarray:
    """[x0, y0, z0, north(3), east(3), down(3), a, e2, 2.0]: what geodesy.ned_to_geodetic uses.
    The 2.0 is the exponent of its one ``** 2``: a constant exponent would let LLVM turn C's
    pow(v, 2) into v * v, which differs from it in the last bit for 1 in 1,300 values."""
    return np.array([*origin._ecef, *(c for axis in origin._ned_axes for c in axis), origin.a, origin.e2, 2.0])


# wire constants of DISTANCE_SENSOR: [min cm, max cm, covariance below the band, above it, band m]
W_MIN, W_MAX, W_COV_NEAR, W_COV_FAR, W_BAND, N_WIRE = range(6)


def wire_constants(wire: WireSettings) -> np.ndarray | None:
    """DISTANCE_SENSOR's constant fields as encode_distance_sensor computes them (by calling it);
    None when the codec refuses these settings (then every step goes the codec's way)."""
    out = np.empty(N_WIRE)
    try:
        for k, sigma in ((W_COV_NEAR, wire.sigma_near_m), (W_COV_FAR, wire.sigma_far_m)):
            m = codec.encode_distance_sensor(0, None, wire.min_distance_m, wire.max_distance_m, sigma_m=sigma)
            out[k] = m.covariance
        out[W_MIN], out[W_MAX] = m.min_distance, m.max_distance
        if (m.type, m.id, m.orientation, m.horizontal_fov, m.vertical_fov) != (
                mv.MAV_DISTANCE_SENSOR_LASER, 0, codec.DISTANCE_ORIENTATION_DOWN, 0.0, 0.0):
            return None      # frame_to_messages sends the defaults; keep this file in step with it
    except codec.CodecError:
        return None
    out[W_BAND] = wire.sigma_band_m
    return out


# --- exact arithmetic ---------------------------------------------------------------------------
@njit(cache=True)
def _dl_split(x):
    t = x * 134217729.0           # Veltkamp: 2^27 + 1
    hi = t - (t - x)
    return hi, x - hi


@njit(cache=True)
def _dl_mul(x, y):
    """x * y as hi + lo exactly (Dekker's mul12), as CPython's dl_mul."""
    xh, xl = _dl_split(x)
    yh, yl = _dl_split(y)
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(cache=True)
def py_hypot(x, y):
    """CPython's math.hypot(x, y) bit for bit (mathmodule.c vector_norm, n = 2), finite input."""
    x, y = abs(x), abs(y)
    mx = max(x, y)
    if mx == 0.0:
        return mx
    _, max_e = math.frexp(mx)
    if max_e < -1023:
        return math.hypot(x, y)   # subnormal: never in a geodesy; the caller checks the result
    scale = math.ldexp(1.0, -max_e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x, y):
        v *= scale
        hi, lo = _dl_mul(v, v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _dl_mul(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    v = csum - 1.0 + (frac1 + frac2)
    h += v / (2.0 * h)
    return h / scale


@njit(cache=True)
def ned_to_geodetic_deg(n, e, d, g):
    """protocol/geodesy.ned_to_geodetic with the same operations in the same order: (lat deg,
    lon deg, height m); g = geodesy_constants(origin)."""
    x = g[0] + n * g[3] + e * g[6] + d * g[9]
    y = g[1] + n * g[4] + e * g[7] + d * g[10]
    z = g[2] + n * g[5] + e * g[8] + d * g[11]
    a, e2 = g[12], g[13]
    # ecef_to_geodetic (Heikkinen), line by line
    b2 = a * a * (1.0 - e2)
    ep2 = (a * a - b2) / b2
    p = py_hypot(x, y)
    f = 54.0 * b2 * z * z
    gg = p * p + (1.0 - e2) * z * z - e2 * (a * a - b2)
    c = e2 * e2 * f * p * p / (gg * gg * gg)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** (1.0 / 3.0)
    k = s + 1.0 + 1.0 / s
    pp = f / (3.0 * k * k * gg * gg)
    q = math.sqrt(1.0 + 2.0 * e2 * e2 * pp)
    r0 = -(pp * e2 * p) / (1.0 + q) + math.sqrt(
        0.5 * a * a * (1.0 + 1.0 / q) - pp * (1.0 - e2) * z * z / (q * (1.0 + q)) - 0.5 * pp * p * p)
    u = py_hypot(p - e2 * r0, z)
    v = math.sqrt((p - e2 * r0) ** g[14] + (1.0 - e2) * z * z)
    z0 = b2 * z / (a * v)
    h = u * (1.0 - b2 / (a * v))
    lat = math.atan2(z + ep2 * z0, p)
    lon = math.atan2(y, x)
    return math.degrees(lat), math.degrees(lon), h


@njit(cache=True)
def _f32(v):
    """struct.pack('<f') rounding of a finite v; NaN when it overflows (the codec refuses it)."""
    y = np.float32(v)
    if math.isinf(y):
        return math.nan
    return float(y)


@njit(cache=True)
def _clamp(v, lo, hi):
    return min(max(v, lo), hi)


# --- framing ------------------------------------------------------------------------------------
@njit(cache=True)
def _x25(buf, start, end, crc_extra):
    crc = 0xFFFF
    for i in range(start, end + 1):
        b = buf[i] if i < end else crc_extra
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(cache=True)
def frame_into(buf, pos, slot, vals, seq, sysid, compid, f32bits):
    """Write one MAVLink 2 frame of the slot's message holding vals (wire order, numbers as the
    fields take them) at buf[pos:]; returns the position after it (hot_codec.encode_frame's bytes)."""
    msg_id, crc_extra, n = SLOT_TABLE[slot, 0], SLOT_TABLE[slot, 1], SLOT_TABLE[slot, 2]
    p = pos + 10
    for i in range(n):
        code = TYPE_TABLE[slot, i]
        if code == 9:
            f32bits[0] = vals[i]
            w = np.int64(f32bits.view(np.uint32)[0])
            size = 4
        elif code == 10:
            raise ValueError("double fields are not in the step messages")
        else:
            w = np.int64(vals[i])
            size = 1 if code <= 2 else 2 if code <= 4 else 4 if code <= 6 else 8
        for k in range(size):
            buf[p] = (w >> (8 * k)) & 0xFF
            p += 1
    end = p
    while end > pos + 11 and buf[end - 1] == 0:     # MAVLink 2 drops trailing zeros, keeps one byte
        end -= 1
    buf[pos] = 0xFD
    buf[pos + 1] = end - pos - 10
    buf[pos + 2] = 0
    buf[pos + 3] = 0
    buf[pos + 4] = seq & 0xFF
    buf[pos + 5] = sysid
    buf[pos + 6] = compid
    buf[pos + 7] = msg_id & 0xFF
    buf[pos + 8] = (msg_id >> 8) & 0xFF
    buf[pos + 9] = (msg_id >> 16) & 0xFF
    crc = _x25(buf, pos + 1, end, crc_extra)
    buf[end] = crc & 0xFF
    buf[end + 1] = crc >> 8
    return end + 2


# --- the numbers of each message (codec.encode_*, ordinary case only: False = take the codec) ---
@njit(cache=True)
def hil_state_values(t_us, x, out, g, vals):
    """codec.encode_hil_state(t, r, v, q, omega, specific force, origin) with zero airspeeds."""
    for i in range(13):
        if not math.isfinite(x[i]):
            return False
    for i in range(3):
        if not math.isfinite(out[i]):
            return False
    vals[HQ_TIME] = t_us
    for i in range(4):
        vals[HQ_Q0 + i] = _f32(x[6 + i])
    vals[HQ_P], vals[HQ_Q], vals[HQ_R] = _f32(x[10]), _f32(x[11]), _f32(x[12])
    for i in range(7):
        if math.isnan(vals[HQ_Q0 + i]):
            return False
    lat_deg, lon_deg, h_m = ned_to_geodetic_deg(x[0], x[1], x[2], g)
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(h_m)):
        return False
    if not abs(h_m * 1e3) < 2147483647.0:
        return False
    alt = round(h_m * 1e3)
    vals[HQ_LAT] = round(lat_deg * 1e7)
    vals[HQ_LON] = round(lon_deg * 1e7)
    vals[HQ_ALT] = alt
    for i in range(3):
        # clamped before rounding too, which changes no result: round() of a huge float overflows
        vals[HQ_VX + i] = _clamp(round(_clamp(x[3 + i] * 100.0, -4e4, 4e4)), -32768, 32767)
        vals[HQ_XACC + i] = _clamp(round(_clamp(out[i] / _M_S2_PER_MG, -4e4, 4e4)), -32768, 32767)
    vals[HQ_IAS] = 0
    vals[HQ_TAS] = 0
    return True


@njit(cache=True)
def rope_state_values(t_us, out, vals):
    """codec.encode_rope_state(t, *rope outputs): every float field float32."""
    vals[RS_TIME] = t_us
    for i in range(10):
        v = out[3 + i]
        if not math.isfinite(v):
            return False
        vals[RS_X + i] = _f32(v)
        if math.isnan(vals[RS_X + i]):
            return False
    return True


@njit(cache=True)
def _zero(vals, n):
    for i in range(n):
        vals[i] = 0.0


@njit(cache=True)
def hil_sensor_values(t, f, vals):
    """codec.encode_hil_sensor(t, acc|None, gyro|None, p|None) as frame_to_messages calls it."""
    _zero(vals, SLOT_TABLE[S_HIL_SENSOR, 2])
    vals[HS_TIME] = t
    bits = 0
    if f[F.F_IMU_VALID] == 1.0:
        for i in range(3):
            a, w = f[F.F_ACC + i], f[F.F_GYR + i]
            if not (math.isfinite(a) and math.isfinite(w)):
                return False
            vals[HS_XACC + i] = _f32(a)
            vals[HS_XGYRO + i] = _f32(w)
            if math.isnan(vals[HS_XACC + i]) or math.isnan(vals[HS_XGYRO + i]):
                return False
        bits |= _HIL_SENSOR_IMU_BITS
    if f[F.F_BARO_VALID] == 1.0:
        p = f[F.F_BARO_P]
        if not (math.isfinite(p) and p > 0.0):
            return False
        vals[HS_P] = _f32(p / 100.0)
        if math.isnan(vals[HS_P]):
            return False
        bits |= _HIL_SENSOR_P_BIT
    vals[HS_BITS] = bits
    return True


@njit(cache=True)
def distance_values(t, f, w, vals):
    """codec.encode_distance_sensor as frame_to_messages calls it (w = wire_constants)."""
    _zero(vals, SLOT_TABLE[S_DISTANCE, 2])
    ms = t // 1000
    if ms > 4294967295:
        return False
    lo, hi = w[W_MIN], w[W_MAX]
    r = f[F.F_ALT_RANGE]
    if math.isnan(r):
        cur, quality = hi + 1, codec.DISTANCE_QUALITY_INVALID
    else:
        if math.isinf(r):
            return False
        cur = round(r * 100.0)
        if not lo <= cur <= hi:
            return False
        quality = codec.DISTANCE_QUALITY_VALID
    vals[DS_MS] = ms
    vals[DS_MIN], vals[DS_MAX], vals[DS_CUR] = lo, hi, cur
    vals[DS_TYPE] = mv.MAV_DISTANCE_SENSOR_LASER
    vals[DS_ORIENT] = codec.DISTANCE_ORIENTATION_DOWN
    vals[DS_COV] = w[W_COV_NEAR] if r < w[W_BAND] else w[W_COV_FAR]
    vals[DS_QUALITY] = quality
    return True


@njit(cache=True)
def flow_values(t, f, vals):
    """codec.encode_hil_optical_flow as frame_to_messages calls it (a camera frame closed)."""
    _zero(vals, SLOT_TABLE[S_FLOW, 2])
    dt_s = f[F.F_FLOW_DT]
    if not math.isfinite(dt_s):
        return False
    dt = round(dt_s * 1e6)
    if not 0 <= dt <= 4294967295:
        return False
    has_flow = f[F.F_FLOW_VALID] == 1.0
    q = 0
    if has_flow:
        qf = f[F.F_FLOW_QUALITY]
        if not -1.0 < qf < 256.0:
            return False
        q = int(qf)                       # int(): towards zero, as frame_to_messages
        fx, fy = f[F.F_FLOW_X], f[F.F_FLOW_Y]
        if q == 0 and math.isnan(fx) and math.isnan(fy):
            fx, fy = 0.0, 0.0
        elif not (math.isfinite(fx) and math.isfinite(fy)):
            return False
        vals[OF_X], vals[OF_Y] = _f32(fx), _f32(fy)
        if math.isnan(vals[OF_X]) or math.isnan(vals[OF_Y]):
            return False
    if q > 0 and dt == 0:
        return False
    d = f[F.F_FLOW_DIST]
    if math.isnan(d):
        dist = -1.0
    else:
        if not (math.isfinite(d) and d >= 0.0):
            return False
        dist = _f32(d)
        if math.isnan(dist):
            return False
    vals[OF_TIME] = t
    vals[OF_DT] = dt
    vals[OF_DIST] = dist
    vals[OF_QUALITY] = q
    return True


@njit(cache=True)
def beacon_values(t, f, vals):
    """codec.encode_beacon_ranges(t, ids, ranges) of the frame's beacon slots."""
    nf = f[F.F_BEACON_COUNT]
    if not 0.0 < nf < 17.0:
        return False
    n = int(nf)
    vals[BR_TIME] = t
    valid = 0
    for i in range(F.MAX_BEACONS):
        vals[BR_RANGES + i] = math.nan
        vals[BR_IDS + i] = 0
    for i in range(n):
        idf = f[F.F_BEACON + 2 * i]
        if not -1.0 < idf < 256.0:
            return False
        bid = int(idf)
        for j in range(i):
            if vals[BR_IDS + j] == bid:
                return False
        vals[BR_IDS + i] = bid
        r = f[F.F_BEACON + 2 * i + 1]
        if math.isnan(r):
            continue
        if not (math.isfinite(r) and r >= 0.0):
            return False
        vals[BR_RANGES + i] = _f32(r)
        if math.isnan(vals[BR_RANGES + i]):
            return False
        valid |= 1 << i
    vals[BR_VALID] = valid
    vals[BR_COUNT] = n
    return True


@njit(cache=True)
def rope_sensor_values(t, f, vals):
    """codec.encode_rope_sensor(t, gamma, chi, tension, int(flags))."""
    ff = f[F.F_ROPE_FLAGS]
    if not 0.0 < ff < 256.0:
        return False
    flags = int(ff)
    if flags & ~_ROPE_BITS or (flags & _ROPE_SAT and not flags & _ROPE_TENSION):
        return False
    vals[RN_TIME] = t
    g = c = tt = math.nan
    if flags & _ROPE_ANGLES:
        g, c = f[F.F_ROPE_GAMMA], f[F.F_ROPE_CHI]
        if not (math.isfinite(g) and math.isfinite(c)):
            return False
        g, c = _f32(g), _f32(c)
        if not (abs(g) <= _F32_PI and abs(c) <= _F32_PI):    # NaN (overflow) fails this too
            return False
    if flags & _ROPE_TENSION:
        tt = f[F.F_ROPE_TENSION]
        if not math.isfinite(tt):
            return False
        tt = _f32(tt)
        if math.isnan(tt):
            return False
    vals[RN_GAMMA], vals[RN_CHI], vals[RN_TENSION] = g, c, tt
    vals[RN_FLAGS] = flags
    return True


@njit(cache=True)
def _whole(c):
    """A count or bit word the codec's int() reads as itself (anything else: its judgement)."""
    return 0.0 < c < 256.0 and c == math.floor(c)


@njit(cache=True)
def encode_step_into(buf, t_us, x, out, g, sensed, frame, w, seq, sysid, compid, counts):
    """One step's datagram into buf: the sensor messages of frame and their SENSOR_STEP (when
    sensed), then HIL_STATE_QUATERNION and ROPE_STATE, with sequence numbers seq, seq + 1, ...
    Returns its length, and counts[0] = frames, counts[1] = sensor messages; -1 when some number
    needs the codec's judgement (nothing usable was written then).

    x: the plant state of docs/architecture.md (position 0:3, velocity 3:6, quaternion 6:10, body
    rates 10:13); out: simulator/lockstep.py's outputs (specific force 0:3, then rope_outputs:
    r^RQ 3:6, v^RQ 6:9, length, tension, gamma, chi); frame: protocol/sensor_frame.py."""
    if not 0 <= t_us < _T_MAX:
        return -1
    vals = np.empty(MAX_ITEMS)
    f32bits = np.empty(1, np.float32)
    pos = 0
    nf = 0
    ns = 0
    if sensed:
        tf = frame[F.F_TIME]
        if not 0.0 <= tf < _T_MAX:
            return -1
        t = np.int64(tf)
        if t != tf:
            return -1
        mask = 0
        for slot in range(S_SENSOR_STEP):
            if slot == S_HIL_SENSOR:
                if not (frame[F.F_IMU_VALID] == 1.0 or frame[F.F_BARO_VALID] == 1.0):
                    continue
                ok = hil_sensor_values(t, frame, vals)
            elif slot == S_DISTANCE:
                if frame[F.F_ALT_VALID] != 1.0:
                    continue
                if w[W_MIN] < 0.0:
                    return -1
                ok = distance_values(t, frame, w, vals)
            elif slot == S_FLOW:
                if math.isnan(frame[F.F_FLOW_QUALITY]):
                    continue
                ok = flow_values(t, frame, vals)
            elif slot == S_BEACONS:
                c = frame[F.F_BEACON_COUNT]
                if c == 0.0:
                    continue
                if not _whole(c):
                    return -1
                ok = beacon_values(t, frame, vals)
            else:
                c = frame[F.F_ROPE_FLAGS]
                if c == 0.0:
                    continue
                if not _whole(c):
                    return -1
                ok = rope_sensor_values(t, frame, vals)
            if not ok:
                return -1
            pos = frame_into(buf, pos, slot, vals, seq + nf, sysid, compid, f32bits)
            nf += 1
            mask |= SLOT_BITS[slot]
        ns = nf
        vals[SS_TIME], vals[SS_MESSAGES], vals[SS_COUNT] = t, mask, ns
        pos = frame_into(buf, pos, S_SENSOR_STEP, vals, seq + nf, sysid, compid, f32bits)
        nf += 1
    if not hil_state_values(t_us, x, out, g, vals):
        return -1
    pos = frame_into(buf, pos, S_HIL_STATE, vals, seq + nf, sysid, compid, f32bits)
    nf += 1
    if not rope_state_values(t_us, out, vals):
        return -1
    pos = frame_into(buf, pos, S_ROPE_STATE, vals, seq + nf, sysid, compid, f32bits)
    nf += 1
    counts[0] = nf
    counts[1] = ns
    return pos


class StepEncoder:
    """The simulator's preallocated buffers and constants around encode_step_into."""

    def __init__(self, origin: GeodeticOrigin, wire: WireSettings | None) -> None:
        self.g = geodesy_constants(origin)
        w = wire_constants(wire) if wire is not None else None
        # a negative min distance marks "the codec refused these settings": DISTANCE_SENSOR
        # then always goes the codec's way (and raises there, as before)
        self.w = w if w is not None else np.full(N_WIRE, -1.0)
        self.buf = np.zeros(BUFFER_BYTES, dtype=np.uint8)
        self.counts = np.zeros(2, dtype=np.int64)
        self.no_frame = np.zeros(F.N_FRAME)

    def encode(self, t_us: int, x, out, frame, seq: int, sysid: int, compid: int):
        """(datagram bytes, frames, sensor messages), or None: take the codec path."""
        sensed = frame is not None
        n = encode_step_into(self.buf, t_us, x, out, self.g, sensed, frame if sensed else self.no_frame,
                             self.w, seq, sysid, compid, self.counts)
        if n < 0:
            return None
        return self.buf[:n].tobytes(), int(self.counts[0]), int(self.counts[1])
