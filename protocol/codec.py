"""Codec: numbers <-> MAVLink messages of the vamex dialect. Pure functions, no physics, no I/O.

Lockstep needs the flight software to get the SAME numbers whether it runs in-process or behind
a socket. Messages quantise (HIL_STATE_QUATERNION carries lat/lon in 1e-7 deg ~ 6 mm on Mars,
altitude in mm, velocity in cm/s, acceleration in mG, and float32 elsewhere), so the rule is:

* The controller always consumes DECODED values. An in-process loop runs the vehicle state
  "through the codec": ``decode_hil_state(encode_hil_state(...))``, and gets bit-identical
  inputs to what the flight-software process decodes from the wire. ``encode_*`` stores in the
  message exactly what the wire will carry (integers, float32-rounded floats), so decoding the
  message object or its packed-and-parsed copy gives the same result.
* decode(encode(x)) is a fixed point: encoding decoded values again gives identical bytes.
* The balloon's relative state needs more than cm resolution, so ROPE_STATE carries it as
  float32 (the precise path); commands go as float32 normalised rotor commands.

Rotor commands: controls[i] = (omega_c,i / omega_max)^2, the one definition is the dialect's
(protocol/dialect/vamex.xml). The codec knows no vehicle: every encode/decode of commands takes
the caller's omega_max (the flight software's from vehicles/controller.toml, the simulator's
from its vehicle file); HIL_ACTUATOR_SCALE carries the simulator's to the flight software,
which compares it with its own (scales_agree) before it arms.

Sensor messages (issue 11; not sent yet, docs/processes.md "Sensor messages"): HIL_SENSOR,
DISTANCE_SENSOR, HIL_OPTICAL_FLOW and the dialect's BEACON_RANGES and ROPE_SENSOR, at the end of
this file; a missing reading goes out as each message defines it, and decodes to None.

Units on the wire follow the MAVLink definitions (cited per field below). One deliberate choice:
MAVLink's "mG" is milli-g of the standard 9.80665 m/s^2, not of Mars gravity (3.717 m/s^2); we
keep the standard so that stock tools (QGroundControl, MAVProxy, mavlogdump) read the numbers
right. Decoding rejects NaN/inf and out-of-range values with CodecError instead of passing them on.
"""

from __future__ import annotations

import math
import operator
import struct
from typing import Sequence

import numpy as np

from protocol import mavlink_vamex as mavlink
from protocol.geodesy import MARS_ORIGIN, GeodeticOrigin, geodetic_to_ned, ned_to_geodetic

G_STANDARD = 9.80665  # m/s^2; MAVLink "mG" = 1e-3 of this (standard gravity), NOT Mars g
M_S2_PER_MG = G_STANDARD * 1e-3
RPM_TO_RAD_S = 2.0 * math.pi / 60.0  # a unit conversion; no rotor speed is known here
N_ROTORS = 6
N_CONTROLS = 16  # HIL_ACTUATOR_CONTROLS.controls is float[16]
LOCKSTEP_FLAG = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP  # flags bit 0 (value 1)

_INT16 = (-32768, 32767)
_UINT16 = (0, 65535)
_INT32 = (-(2**31), 2**31 - 1)


class CodecError(ValueError):
    """A value cannot be encoded, or a received message carries values that must not be used."""


# --- helpers ---------------------------------------------------------------------------------
def to_float32(x) -> np.ndarray:
    """Round to float32 and back to float64: what a float field of a MAVLink message carries.

    The in-process loop applies this where the wire would, to stay bit-identical with it.
    (numpy's cast and struct.pack('<f') both round to nearest even.)
    """
    a = np.asarray(x, dtype=np.float64)
    with np.errstate(over="ignore"):
        return a.astype(np.float32).astype(np.float64)


def _time(time_usec) -> int:
    try:
        t = operator.index(time_usec)  # integer microseconds only: no float drift, no truncation
    except TypeError:
        raise CodecError(f"time_usec must be an integer number of microseconds, got {time_usec!r}") from None
    if not 0 <= t < 2**64:
        raise CodecError(f"time_usec {t} does not fit uint64")
    return t


# plain Python on 3-4 element vectors: numpy's per-call overhead would triple the encode cost
def _finite_vec(x, n: int, name: str) -> tuple[float, ...]:
    try:
        vals = tuple(map(float, x))
    except (TypeError, ValueError):
        raise CodecError(f"{name} must be {n} numbers, got {x!r}") from None
    if len(vals) != n:
        raise CodecError(f"{name} must have {n} elements, got {len(vals)}")
    if not all(map(math.isfinite, vals)):
        raise CodecError(f"{name} is not finite: {vals}")
    return vals


_F32_STRUCTS = {n: struct.Struct(f"<{n}f") for n in range(1, 17)}


def _f32_fields(values: Sequence[float], name: str) -> list[float]:
    """float32-rounded Python floats (same rounding as to_float32 and as pack), rejecting overflow."""
    st = _F32_STRUCTS.get(len(values)) or struct.Struct(f"<{len(values)}f")
    try:
        return list(st.unpack(st.pack(*values)))
    except OverflowError:
        raise CodecError(f"{name} overflows float32: {values}") from None


def _saturate(value: float, limits: tuple[int, int]) -> int:
    """Round to the integer unit and clamp: a field at its limit, never a wrapped sign."""
    return min(max(round(value), limits[0]), limits[1])


def _check_type(msg, name: str) -> None:
    get_type = getattr(msg, "get_type", None)
    if get_type is None or get_type() != name:
        raise CodecError(f"expected {name}, got {get_type() if get_type else type(msg).__name__}")


def _finite_tuple(values, name: str, msg_name: str) -> tuple[float, ...]:
    """_finite_floats as a tuple of Python floats, without numpy (the sensor decoders run for
    every message of every lockstep step)."""
    vals = tuple(map(float, values))
    if not all(map(math.isfinite, vals)):
        raise CodecError(f"{msg_name}.{name} is not finite: {list(vals)}")
    return vals


def _finite_scalar(value, name: str, msg_name: str) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise CodecError(f"{msg_name}.{name} is not finite: {v}")
    return v


def _finite_floats(values, name: str, msg_name: str) -> np.ndarray:
    """_finite_tuple as a float64 array (the decoders that return arrays)."""
    return np.array(_finite_tuple(values, name, msg_name))


# --- HIL_STATE_QUATERNION (#115): simulator -> flight software -------------------------------
def encode_hil_state(
    time_usec: int,
    pos_ned: Sequence[float],
    vel_ned: Sequence[float],
    quat_wxyz: Sequence[float],
    omega_body: Sequence[float],
    accel_body: Sequence[float],
    origin: GeodeticOrigin = MARS_ORIGIN,
    *,
    ind_airspeed: float = 0.0,
    true_airspeed: float = 0.0,
) -> mavlink.MAVLink_hil_state_quaternion_message:
    """Vehicle state -> HIL_STATE_QUATERNION.

    pos_ned: position in the I-frame (NED at ``origin``), m -> lat/lon degE7, alt mm (height
      above the Mars ellipsoid; Mars has no sea level, the field's "MSL" reads as ellipsoid).
    vel_ned: velocity in NED, m/s -> vx/vy/vz cm/s, int16, saturated at +-327.67 m/s.
    quat_wxyz: attitude B -> NED, scalar first (MAVLink: w, x, y, z), float32.
    omega_body: body rates, rad/s -> rollspeed/pitchspeed/yawspeed (rad/s, float32).
    accel_body: specific force in B (what an accelerometer reads), m/s^2 -> xacc.. mG (int16).
    ind_airspeed, true_airspeed: m/s -> cm/s (uint16, saturated).
    """
    t = _time(time_usec)
    # every exchange of the lockstep passes here: one conversion and one finiteness test for all
    # 18 numbers; only when they fail does the per-vector validation below name the culprit
    try:
        pos, vel, quat, omega, acc = (tuple(map(float, pos_ned)), tuple(map(float, vel_ned)),
                                      tuple(map(float, quat_wxyz)), tuple(map(float, omega_body)),
                                      tuple(map(float, accel_body)))
        airspeeds = (float(ind_airspeed), float(true_airspeed))
        ok = ((len(pos), len(vel), len(quat), len(omega), len(acc)) == (3, 3, 4, 3, 3)
              and all(map(math.isfinite, pos + vel + quat + omega + acc + airspeeds)))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        pos = _finite_vec(pos_ned, 3, "pos_ned")
        vel = _finite_vec(vel_ned, 3, "vel_ned")
        quat = _finite_vec(quat_wxyz, 4, "quat_wxyz")
        omega = _finite_vec(omega_body, 3, "omega_body")
        acc = _finite_vec(accel_body, 3, "accel_body")
        airspeeds = _finite_vec((ind_airspeed, true_airspeed), 2, "airspeed")
    try:
        q0, q1, q2, q3, p, q, r = _F32_STRUCTS[7].unpack(_F32_STRUCTS[7].pack(*quat, *omega))
    except OverflowError:
        _f32_fields(quat, "quat_wxyz")
        _f32_fields(omega, "omega_body")
        raise

    lat_deg, lon_deg, h_m = ned_to_geodetic(pos, origin)
    lat = round(lat_deg * 1e7)  # degE7
    lon = round(lon_deg * 1e7)  # degE7 (geodesy returns [-180, 180], fits int32)
    alt = round(h_m * 1e3)  # mm
    if not _INT32[0] <= alt <= _INT32[1]:
        raise CodecError(f"height {h_m} m does not fit HIL_STATE_QUATERNION.alt (int32 mm)")
    # round to the unit (cm/s, mG), then clamp to the field as _saturate does, written out:
    # this is the lockstep's hottest Python
    vx, vy, vz = round(vel[0] * 100.0), round(vel[1] * 100.0), round(vel[2] * 100.0)
    xacc, yacc, zacc = round(acc[0] / M_S2_PER_MG), round(acc[1] / M_S2_PER_MG), round(acc[2] / M_S2_PER_MG)
    ias, tas = round(airspeeds[0] * 100.0), round(airspeeds[1] * 100.0)
    if not (-32768 <= vx <= 32767 and -32768 <= vy <= 32767 and -32768 <= vz <= 32767
            and -32768 <= xacc <= 32767 and -32768 <= yacc <= 32767 and -32768 <= zacc <= 32767):
        vx, vy, vz, xacc, yacc, zacc = (min(max(v, -32768), 32767) for v in (vx, vy, vz, xacc, yacc, zacc))
    if not (0 <= ias <= 65535 and 0 <= tas <= 65535):
        ias, tas = (min(max(v, 0), 65535) for v in (ias, tas))
    return mavlink.MAVLink_hil_state_quaternion_message(
        t, [q0, q1, q2, q3], p, q, r, lat, lon, alt, vx, vy, vz, ias, tas, xacc, yacc, zacc
    )


def decode_hil_state(msg, origin: GeodeticOrigin = MARS_ORIGIN) -> dict:
    """HIL_STATE_QUATERNION -> dict of time_usec (int) and float64 arrays/values in SI units:
    pos_ned (via the inverse geodesy), vel_ned, quat_wxyz, omega_body, accel_body, ind_airspeed,
    true_airspeed. The quaternion is passed as received (not renormalised), so that encoding it
    again gives the same bytes."""
    _check_type(msg, "HIL_STATE_QUATERNION")
    quat = _finite_floats(msg.attitude_quaternion, "attitude_quaternion", "HIL_STATE_QUATERNION")
    omega = _finite_floats((msg.rollspeed, msg.pitchspeed, msg.yawspeed), "rollspeed..", "HIL_STATE_QUATERNION")
    if not (-900_000_000 <= msg.lat <= 900_000_000 and -1_800_000_000 <= msg.lon <= 1_800_000_000):
        raise CodecError(f"HIL_STATE_QUATERNION lat/lon out of range: {msg.lat}, {msg.lon}")
    pos = geodetic_to_ned(msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3, origin)
    return {
        "time_usec": int(msg.time_usec),
        "pos_ned": pos,
        "vel_ned": np.array((msg.vx, msg.vy, msg.vz), dtype=np.float64) / 100.0,
        "quat_wxyz": quat,
        "omega_body": omega,
        "accel_body": np.array((msg.xacc, msg.yacc, msg.zacc), dtype=np.float64) * M_S2_PER_MG,
        "ind_airspeed": msg.ind_airspeed / 100.0,
        "true_airspeed": msg.true_airspeed / 100.0,
    }


# --- ROPE_STATE (#61000, vamex dialect): simulator -> flight software ------------------------
def encode_rope_state(
    time_usec: int,
    r_rel_ned: Sequence[float],
    v_rel_ned: Sequence[float],
    length: float,
    tension: float,
    gamma: float,
    chi: float,
) -> mavlink.MAVLink_rope_state_message:
    """Rope/balloon state -> ROPE_STATE, every float field float32.

    Argument order is simulator.plant.rope_outputs' (r_RQ_ned m, v_RQ_ned m/s, length m,
    tension N, gamma rad, chi rad; eq. 15), so ``encode_rope_state(t, *rope_outputs(x, p))``.
    """
    t = _time(time_usec)
    try:
        r, v = tuple(map(float, r_rel_ned)), tuple(map(float, v_rel_ned))
        rest = (float(length), float(tension), float(gamma), float(chi))
        ok = len(r) == 3 and len(v) == 3 and all(map(math.isfinite, r + v + rest))
    except (TypeError, ValueError):
        ok = False
    if not ok:       # name the culprit
        r = _finite_vec(r_rel_ned, 3, "r_rel_ned")
        v = _finite_vec(v_rel_ned, 3, "v_rel_ned")
        rest = _finite_vec((length, tension, gamma, chi), 4, "length/tension/gamma/chi")
    f = _f32_fields(r + v + rest, "ROPE_STATE")
    return mavlink.MAVLink_rope_state_message(t, *f)


def decode_rope_state(msg) -> dict:
    """ROPE_STATE -> dict: time_usec, r_rel_ned (m), v_rel_ned (m/s), length (m), tension (N),
    gamma (rad), chi (rad), all float64 holding the float32 values."""
    _check_type(msg, "ROPE_STATE")
    a = _finite_floats(
        (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.length, msg.tension, msg.gamma, msg.chi),
        "fields",
        "ROPE_STATE",
    )
    if a[6] < 0.0:
        raise CodecError(f"ROPE_STATE.length is negative: {a[6]}")
    return {
        "time_usec": int(msg.time_usec),
        "r_rel_ned": a[0:3].copy(),
        "v_rel_ned": a[3:6].copy(),
        "length": float(a[6]),
        "tension": float(a[7]),
        "gamma": float(a[8]),
        "chi": float(a[9]),
    }


# --- HIL_ACTUATOR_CONTROLS (#93): flight software -> simulator -------------------------------
def _omega_max_sq(omega_max: float) -> float:
    w = float(omega_max)
    if not (math.isfinite(w) and w > 0.0):
        raise CodecError(f"omega_max must be a positive rad/s value, got {omega_max!r}")
    return w * w


def _controls_to_u(controls: np.ndarray, w2: float) -> np.ndarray:
    # the one place where normalised commands become omega_c^2: decode and quantize share it
    return controls * w2


def _normalised_commands(u_c, w2: float) -> np.ndarray:
    a = np.asarray(u_c, dtype=np.float64)
    if a.shape != (N_ROTORS,):
        raise CodecError(f"u_c must have shape ({N_ROTORS},), got {a.shape}")
    c = to_float32(a / w2)
    if not np.all(np.isfinite(c)) or np.any(c < 0.0) or np.any(c > 1.0):
        raise CodecError(f"rotor commands outside [0, omega_max^2]: u_c = {a}")
    return c


def quantize_rotor_commands(u_c, omega_max: float) -> np.ndarray:
    """omega_c,i^2 after the trip through HIL_ACTUATOR_CONTROLS (float32 normalised commands).

    Equals decode_actuator_controls(encode_actuator_controls(t, u_c, ...))['u_c'] bit for bit;
    the in-process loop holds these values over the step, as the simulator process does.
    """
    w2 = _omega_max_sq(omega_max)
    return _controls_to_u(_normalised_commands(u_c, w2), w2)


def encode_actuator_controls(
    time_usec: int,
    u_c: Sequence[float],
    *,
    armed: bool,
    lockstep: bool = True,
    omega_max: float,
) -> mavlink.MAVLink_hil_actuator_controls_message:
    """Commanded squared rotor speeds omega_c,i^2 (rad^2/s^2, paper eq. 1) -> HIL_ACTUATOR_CONTROLS.

    controls[0..5] = omega_c,i^2 / omega_max^2 in [0, 1] (rotors 1..6; omega_max [rad/s] is the
    sender's rated maximum rotor speed, the dialect's definition), controls[6..15] = 0;
    mode = MAV_MODE_FLAG_SAFETY_ARMED when armed; flags = HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    (value 1) in lockstep. time_usec echoes the state it answers. Out-of-range commands raise
    CodecError (the allocation must saturate; the codec does not clip silently).
    """
    t = _time(time_usec)
    c = _normalised_commands(u_c, _omega_max_sq(omega_max))
    controls = [float(v) for v in c] + [0.0] * (N_CONTROLS - N_ROTORS)
    mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    flags = LOCKSTEP_FLAG if lockstep else 0
    return mavlink.MAVLink_hil_actuator_controls_message(t, controls, mode, flags)


def decode_actuator_controls(msg, omega_max: float) -> dict:
    """HIL_ACTUATOR_CONTROLS -> dict: time_usec, u_c (float64[6], rad^2/s^2), controls
    (float64[6], normalised), armed, lockstep. controls[6..15] are not used by this vehicle and
    ignored; NaN/inf or values outside [0, 1] in controls[0..5] raise CodecError."""
    u_c, armed = decode_rotor_commands(msg, omega_max)
    return {
        "time_usec": int(msg.time_usec),
        "u_c": np.array(u_c),
        "controls": np.array(msg.controls[:N_ROTORS], dtype=np.float64),
        "armed": armed,
        "lockstep": bool(msg.flags & LOCKSTEP_FLAG),
    }


def decode_rotor_commands(msg, omega_max: float) -> tuple[tuple[float, ...], bool]:
    """What the simulator takes from HIL_ACTUATOR_CONTROLS on every exchange: (u_c, armed), u_c
    the six omega_c,i^2 (rad^2/s^2) as floats, the numbers of decode_actuator_controls without
    its arrays (the same float64 products). The same CodecError for controls[0..5] outside [0, 1]."""
    _check_type(msg, "HIL_ACTUATOR_CONTROLS")
    return rotor_commands(msg.controls, msg.mode, omega_max)


def rotor_commands(controls, mode: int, omega_max: float) -> tuple[tuple[float, ...], bool]:
    """decode_rotor_commands on HIL_ACTUATOR_CONTROLS' controls and mode fields themselves
    (the simulator's decode of a raw answer, simulator/lockstep.Lockstep.take_answer)."""
    w2 = _omega_max_sq(omega_max)
    c = controls[:N_ROTORS]
    try:
        ok = len(c) == N_ROTORS and all(0.0 <= v <= 1.0 for v in c)       # NaN fails the test too
    except TypeError:
        ok = False
    if not ok:
        raise CodecError(f"HIL_ACTUATOR_CONTROLS.controls[0..5] not in [0, 1]: {list(c)}")
    return tuple(float(v) * w2 for v in c), bool(mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


# --- HIL_ACTUATOR_SCALE (#61010, vamex dialect): simulator -> flight software -> ground station
SCALE_SOURCE_LEN = 50  # HIL_ACTUATOR_SCALE.source is char[50]
# float32 carries rpm_max: two values are the same scale when they agree to float32 rounding
SCALE_RTOL = 2.0 ** -23


def _source_field(source: str) -> bytes:
    raw = str(source).encode("utf-8", "replace")
    return raw if len(raw) <= SCALE_SOURCE_LEN else b"..." + raw[-(SCALE_SOURCE_LEN - 3):]


def encode_actuator_scale(time_usec: int, rpm_max: float, rotor_count: int = N_ROTORS,
                          source: str = "") -> mavlink.MAVLink_hil_actuator_scale_message:
    """The scaling of HIL_ACTUATOR_CONTROLS.controls the sender uses: controls[i] = 1 is rpm_max
    [rpm] (controls[i] = (omega_c,i / omega_max)^2). source (file and key) is cut to its last
    50 bytes."""
    t = _time(time_usec)
    (rpm,) = _f32_fields(_finite_vec((rpm_max,), 1, "rpm_max"), "rpm_max")
    if not rpm > 0.0:
        raise CodecError(f"rpm_max must be positive, got {rpm_max!r}")
    n = operator.index(rotor_count)
    if not 1 <= n <= N_CONTROLS:
        raise CodecError(f"rotor_count {n} not in 1..{N_CONTROLS}")
    return mavlink.MAVLink_hil_actuator_scale_message(t, rpm, n, _source_field(source))


def decode_actuator_scale(msg) -> dict:
    """HIL_ACTUATOR_SCALE -> dict: time_usec, rpm_max (rpm), omega_max (rad/s), rotor_count,
    source (str). A non-positive or non-finite rpm_max raises CodecError."""
    _check_type(msg, "HIL_ACTUATOR_SCALE")
    rpm = float(msg.rpm_max)
    if not (math.isfinite(rpm) and rpm > 0.0):
        raise CodecError(f"HIL_ACTUATOR_SCALE.rpm_max must be positive and finite, got {rpm}")
    src = msg.source
    if isinstance(src, (bytes, bytearray)):
        src = bytes(src).split(b"\0", 1)[0].decode("utf-8", "replace")
    return {"time_usec": int(msg.time_usec), "rpm_max": rpm, "omega_max": rpm * RPM_TO_RAD_S,
            "rotor_count": int(msg.rotor_count), "source": str(src)}


def scales_agree(rpm_max_a: float, rpm_max_b: float, rotor_count_a: int = N_ROTORS,
                 rotor_count_b: int = N_ROTORS) -> bool:
    """True if two ends normalise rotor commands alike: the same rotor count and rpm_max equal to
    float32 rounding (the value a HIL_ACTUATOR_SCALE carries)."""
    a, b = float(rpm_max_a), float(rpm_max_b)
    return (int(rotor_count_a) == int(rotor_count_b) and math.isfinite(a) and math.isfinite(b)
            and abs(a - b) <= SCALE_RTOL * max(abs(a), abs(b)))


# --- sensor messages (issue 11): simulator -> flight software --------------------------------
# Units are the MAVLink fields' (cited per function). No sensor model is known here: ranges,
# limits and noise figures come from the caller (the sensor's parameter file). Encoders refuse
# NaN/inf where a value is required and never clip; a missing measurement goes out as the message
# defines it (a cleared fields_updated bit, quality 0, signal_quality 1, a clear validity bit).
_UINT8 = (0, 255)
_UINT32 = (0, 2**32 - 1)
_F32_PI = float(to_float32(math.pi))  # float32 rounds pi up: a wrapped angle may read this


def _uint(value, limits: tuple[int, int], name: str) -> int:
    try:
        v = operator.index(value)
    except TypeError:
        raise CodecError(f"{name} must be an integer, got {value!r}") from None
    if not limits[0] <= v <= limits[1]:
        raise CodecError(f"{name} {v} not in {limits[0]}..{limits[1]}")
    return v


def _finite(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise CodecError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise CodecError(f"{name} is not finite: {v}")
    return v


def _missing(value) -> bool:
    """None or NaN: the measurement is absent (sensor models write NaN for no reading)."""
    return value is None or (isinstance(value, (float, np.floating)) and math.isnan(value))


# HIL_SENSOR (#107). fields_updated bits (HIL_SENSOR_UPDATED_FLAGS): only those of the sensors
# this vehicle has. Bits 6-8 (magnetometer: none on Mars) and 10 (differential pressure: no
# airspeed sensor) are never set, and their fields are 0.
HIL_SENSOR_ACCEL_BITS = (mavlink.HIL_SENSOR_UPDATED_XACC | mavlink.HIL_SENSOR_UPDATED_YACC
                         | mavlink.HIL_SENSOR_UPDATED_ZACC)  # bits 0-2
HIL_SENSOR_GYRO_BITS = (mavlink.HIL_SENSOR_UPDATED_XGYRO | mavlink.HIL_SENSOR_UPDATED_YGYRO
                        | mavlink.HIL_SENSOR_UPDATED_ZGYRO)  # bits 3-5
HIL_SENSOR_PRESSURE_BIT = mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE  # bit 9
HIL_SENSOR_PRESSURE_ALT_BIT = mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT  # bit 11
HIL_SENSOR_TEMPERATURE_BIT = mavlink.HIL_SENSOR_UPDATED_TEMPERATURE  # bit 12
HIL_SENSOR_ALLOWED_BITS = (HIL_SENSOR_ACCEL_BITS | HIL_SENSOR_GYRO_BITS | HIL_SENSOR_PRESSURE_BIT
                           | HIL_SENSOR_PRESSURE_ALT_BIT | HIL_SENSOR_TEMPERATURE_BIT)
PA_PER_HPA = 100.0  # a unit conversion (abs_pressure is in hPa on the wire)


def encode_hil_sensor(
    time_usec: int,
    accel_body: Sequence[float] | None = None,
    gyro_body: Sequence[float] | None = None,
    abs_pressure_pa: float | None = None,
    pressure_alt: float | None = None,
    temperature: float | None = None,
    *,
    sensor_id: int = 0,
) -> mavlink.MAVLink_hil_sensor_message:
    """IMU and barometer samples of one step -> HIL_SENSOR, fields_updated naming exactly the
    arguments given (None = not sampled in this message: field 0, bit clear).

    accel_body: specific force in the sensor frame (FRD = B), m/s^2 -> xacc.. (m/s/s, float32),
      bits 0-2. gyro_body: body rates, rad/s -> xgyro.. (float32), bits 3-5.
    abs_pressure_pa: static pressure, Pa -> abs_pressure hPa (Pa / 100, float32), bit 9; > 0.
    pressure_alt: barometric height, m (float32), bit 11. temperature: degC (float32), bit 12.
    xmag/ymag/zmag and diff_pressure are 0, bits 6-8 and 10 never set (no magnetometer on Mars,
    no airspeed sensor).
    """
    t = _time(time_usec)
    bits = 0
    acc = gyro = (0.0, 0.0, 0.0)
    p_hpa = alt = temp = 0.0
    if accel_body is not None:
        acc = tuple(_f32_fields(_finite_vec(accel_body, 3, "accel_body"), "accel_body"))
        bits |= HIL_SENSOR_ACCEL_BITS
    if gyro_body is not None:
        gyro = tuple(_f32_fields(_finite_vec(gyro_body, 3, "gyro_body"), "gyro_body"))
        bits |= HIL_SENSOR_GYRO_BITS
    if abs_pressure_pa is not None:
        p = _finite(abs_pressure_pa, "abs_pressure_pa")
        if not p > 0.0:
            raise CodecError(f"abs_pressure_pa must be positive, got {p}")
        (p_hpa,) = _f32_fields((p / PA_PER_HPA,), "abs_pressure")
        bits |= HIL_SENSOR_PRESSURE_BIT
    if pressure_alt is not None:
        (alt,) = _f32_fields((_finite(pressure_alt, "pressure_alt"),), "pressure_alt")
        bits |= HIL_SENSOR_PRESSURE_ALT_BIT
    if temperature is not None:
        (temp,) = _f32_fields((_finite(temperature, "temperature"),), "temperature")
        bits |= HIL_SENSOR_TEMPERATURE_BIT
    sid = _uint(sensor_id, _UINT8, "sensor_id")
    return mavlink.MAVLink_hil_sensor_message(
        t, *acc, *gyro, 0.0, 0.0, 0.0, p_hpa, 0.0, alt, temp, bits, sid
    )


def _vec_group(msg, bits: int, group: int, names: tuple[str, ...], what: str):
    have = bits & group
    if not have:
        return None
    if have != group:
        raise CodecError(f"HIL_SENSOR.fields_updated sets only part of the {what} bits: {bits:#x}")
    return _finite_tuple([getattr(msg, n) for n in names], what, "HIL_SENSOR")


def _scalar_field(msg, bits: int, bit: int, name: str) -> float | None:
    if not bits & bit:
        return None
    return _finite_scalar(getattr(msg, name), name, "HIL_SENSOR")


def decode_hil_sensor(msg) -> dict:
    """HIL_SENSOR -> dict: time_usec, fields_updated, sensor_id, and per sensor its value or None
    when its bits are clear: accel_body (3 floats, m/s^2), gyro_body (3 floats, rad/s),
    abs_pressure_pa (Pa), abs_pressure_hpa (hPa, as received), pressure_alt (m), temperature
    (degC). Only fields whose bits are set are read; those must be finite (abs_pressure > 0).
    Refused with CodecError: magnetometer, differential-pressure or unknown bits, or a part of
    the three accelerometer (gyro) bits."""
    _check_type(msg, "HIL_SENSOR")
    bits = int(msg.fields_updated)
    if bits & ~HIL_SENSOR_ALLOWED_BITS:
        raise CodecError(f"HIL_SENSOR.fields_updated {bits:#x} sets bits of sensors this vehicle has not "
                         f"(allowed {HIL_SENSOR_ALLOWED_BITS:#x}: accel, gyro, abs_pressure, pressure_alt, temperature)")
    hpa = _scalar_field(msg, bits, HIL_SENSOR_PRESSURE_BIT, "abs_pressure")
    if hpa is not None and not hpa > 0.0:
        raise CodecError(f"HIL_SENSOR.abs_pressure must be positive, got {hpa}")
    return {
        "time_usec": int(msg.time_usec),
        "fields_updated": bits,
        "sensor_id": int(msg.id),
        "accel_body": _vec_group(msg, bits, HIL_SENSOR_ACCEL_BITS, ("xacc", "yacc", "zacc"), "accel"),
        "gyro_body": _vec_group(msg, bits, HIL_SENSOR_GYRO_BITS, ("xgyro", "ygyro", "zgyro"), "gyro"),
        "abs_pressure_pa": None if hpa is None else hpa * PA_PER_HPA,
        "abs_pressure_hpa": hpa,
        "pressure_alt": _scalar_field(msg, bits, HIL_SENSOR_PRESSURE_ALT_BIT, "pressure_alt"),
        "temperature": _scalar_field(msg, bits, HIL_SENSOR_TEMPERATURE_BIT, "temperature"),
    }


# DISTANCE_SENSOR (#132): the downward laser altimeter.
DISTANCE_ORIENTATION_DOWN = mavlink.MAV_SENSOR_ROTATION_PITCH_270  # 25, "downward-facing"
DISTANCE_QUALITY_UNKNOWN = 0  # MAVLink: 0 = unknown/unset signal quality
DISTANCE_QUALITY_INVALID = 1  # MAVLink: 1 = invalid signal (PX4 maps it to its signal_quality 0)
DISTANCE_QUALITY_VALID = 100  # 100 = perfect signal
DISTANCE_COVARIANCE_UNKNOWN = 255  # UINT8_MAX
_UINT16_MAX = 65535


def _cm(value_m: float, name: str) -> int:
    return _uint(round(_finite(value_m, name) * 100.0), (0, _UINT16_MAX - 1), f"{name} [cm]")


def encode_distance_sensor(
    time_usec: int,
    distance_m: float | None,
    min_distance_m: float,
    max_distance_m: float,
    *,
    sigma_m: float | None = None,
    sensor_id: int = 0,
    sensor_type: int = mavlink.MAV_DISTANCE_SENSOR_LASER,
    orientation: int = DISTANCE_ORIENTATION_DOWN,
    fov_rad: float = 0.0,
) -> mavlink.MAVLink_distance_sensor_message:
    """Rangefinder reading -> DISTANCE_SENSOR.

    time_boot_ms = time_usec // 1000 (the lockstep's grid is whole ms). distances m -> cm
    (uint16, rounded); min/max are the sensor's limits (its parameter file), min <= max.
    distance_m None or NaN (the altimeter model's invalid reading): current_distance =
    max_distance + 1 cm (outside min..max, which PX4 treats as out of range) and signal_quality 1
    ("invalid signal"; PX4 maps it to quality 0 and EKF2 ignores the sample). A valid reading
    must round into [min, max] (no clipping; CodecError otherwise) and gets signal_quality 100.
    sigma_m: 1-sigma noise -> covariance cm^2 (uint8, rounded; > 254 cm^2 refused), None ->
    255 "unknown". orientation defaults to MAV_SENSOR_ROTATION_PITCH_270 (downward), type to
    MAV_DISTANCE_SENSOR_LASER; fov_rad goes to horizontal_fov and vertical_fov (0 = unknown).
    """
    t = _time(time_usec)
    ms = t // 1000
    if ms > _UINT32[1]:
        raise CodecError(f"time_usec {t} does not fit DISTANCE_SENSOR.time_boot_ms (uint32 ms)")
    lo, hi = _cm(min_distance_m, "min_distance"), _cm(max_distance_m, "max_distance")
    if lo > hi:
        raise CodecError(f"min_distance {min_distance_m} m > max_distance {max_distance_m} m")
    if _missing(distance_m):
        cur, quality = hi + 1, DISTANCE_QUALITY_INVALID
    else:
        d = _finite(distance_m, "distance_m")
        cur = round(d * 100.0)
        if not lo <= cur <= hi:
            raise CodecError(f"distance {d} m outside the sensor's {lo}..{hi} cm (send NaN for no reading)")
        quality = DISTANCE_QUALITY_VALID
    if sigma_m is None:
        cov = DISTANCE_COVARIANCE_UNKNOWN
    else:
        s = _finite(sigma_m, "sigma_m")
        if s < 0.0:
            raise CodecError(f"sigma_m must be >= 0, got {s}")
        cov = round((s * 100.0) ** 2)
        if cov >= DISTANCE_COVARIANCE_UNKNOWN:
            raise CodecError(f"variance {(s * 100.0) ** 2} cm^2 does not fit DISTANCE_SENSOR.covariance (<= 254)")
    (fov,) = _f32_fields((_finite(fov_rad, "fov_rad"),), "fov_rad")
    return mavlink.MAVLink_distance_sensor_message(
        ms, lo, hi, cur, _uint(sensor_type, _UINT8, "sensor_type"), _uint(sensor_id, _UINT8, "sensor_id"),
        _uint(orientation, _UINT8, "orientation"), cov, fov, fov, [0.0, 0.0, 0.0, 0.0], quality,
    )


def decode_distance_sensor(msg) -> dict:
    """DISTANCE_SENSOR -> dict: time_boot_ms, time_usec (= ms * 1000), distance_m (m, or None when
    invalid), valid, min_distance_m, max_distance_m, sigma_m (m, None when unknown), orientation,
    type, sensor_id, signal_quality. Valid = current_distance within [min, max] and
    signal_quality != 1; min > max raises CodecError."""
    _check_type(msg, "DISTANCE_SENSOR")
    lo, hi, cur = int(msg.min_distance), int(msg.max_distance), int(msg.current_distance)
    if lo > hi:
        raise CodecError(f"DISTANCE_SENSOR min_distance {lo} cm > max_distance {hi} cm")
    quality = int(msg.signal_quality)
    valid = lo <= cur <= hi and quality != DISTANCE_QUALITY_INVALID
    cov = int(msg.covariance)
    return {
        "time_boot_ms": int(msg.time_boot_ms),
        "time_usec": int(msg.time_boot_ms) * 1000,
        "distance_m": cur / 100.0 if valid else None,
        "valid": valid,
        "min_distance_m": lo / 100.0,
        "max_distance_m": hi / 100.0,
        "sigma_m": None if cov == DISTANCE_COVARIANCE_UNKNOWN else math.sqrt(cov) / 100.0,
        "orientation": int(msg.orientation),
        "type": int(msg.type),
        "sensor_id": int(msg.id),
        "signal_quality": quality,
    }


# HIL_OPTICAL_FLOW (#114): the navigation camera as a flow sensor.
def encode_hil_optical_flow(
    time_usec: int,
    integration_time_us: int,
    flow_xy: Sequence[float] | None,
    quality: int,
    distance_m: float | None = None,
    *,
    gyro_xyz: Sequence[float] = (0.0, 0.0, 0.0),
    time_delta_distance_us: int = 0,
    sensor_id: int = 0,
    temperature_cdeg: int = 0,
) -> mavlink.MAVLink_hil_optical_flow_message:
    """One camera frame -> HIL_OPTICAL_FLOW.

    flow_xy: integrated flow about x_B and y_B over integration_time_us, rad (float32), in
      MAVLink's sign convention, which is the camera model's (docs/sensors_nav.md): RH rotation
      about X gives positive integrated_x, motion along +Y negative; motion along +X positive
      integrated_y. Passed as is: the codec changes no sign (PX4's EKF2 negates on input).
    quality: 0..255; 0 = lost frame, then flow_xy may be None/NaN and goes out as 0 (a frame
      with quality > 0 needs a finite flow).
    distance_m: distance to the centre of the flow field, m (float32, >= 0); None/NaN -> -1.0,
      MAVLink's "unknown". gyro_xyz: integrated gyro over the same interval, rad (0 until the
      IMU provides it). time_delta_distance_us: age of the distance sample.
    """
    t = _time(time_usec)
    dt = _uint(integration_time_us, _UINT32, "integration_time_us")
    q = _uint(quality, _UINT8, "quality")
    if q == 0 and (flow_xy is None or all(_missing(v) for v in flow_xy)):
        flow = (0.0, 0.0)
    else:
        if flow_xy is None:
            raise CodecError(f"quality {q} > 0 needs a flow")
        flow = tuple(_f32_fields(_finite_vec(flow_xy, 2, "flow_xy"), "flow_xy"))
    if q > 0 and dt == 0:
        raise CodecError("a valid flow frame needs integration_time_us > 0")
    gyro = _f32_fields(_finite_vec(gyro_xyz, 3, "gyro_xyz"), "gyro_xyz")
    if _missing(distance_m):
        dist = -1.0
    else:
        dist = _finite(distance_m, "distance_m")
        if dist < 0.0:
            raise CodecError(f"distance_m must be >= 0 (None for unknown), got {dist}")
        (dist,) = _f32_fields((dist,), "distance_m")
    return mavlink.MAVLink_hil_optical_flow_message(
        t, _uint(sensor_id, _UINT8, "sensor_id"), dt, flow[0], flow[1], *gyro,
        _uint(temperature_cdeg, _INT16, "temperature_cdeg"), q,
        _uint(time_delta_distance_us, _UINT32, "time_delta_distance_us"), dist,
    )


def decode_hil_optical_flow(msg) -> dict:
    """HIL_OPTICAL_FLOW -> dict: time_usec, integration_time_us, flow_xy (2 floats, rad; None
    when quality is 0), gyro_xyz (3 floats, rad), quality, distance_m (m; None when negative =
    unknown), time_delta_distance_us, sensor_id, temperature_cdeg. Refused: NaN/inf in the gyro
    integrals or the distance, NaN/inf flow or zero integration time in a frame with quality > 0."""
    _check_type(msg, "HIL_OPTICAL_FLOW")
    q = int(msg.quality)
    dt = int(msg.integration_time_us)
    flow = None
    if q > 0:
        if dt == 0:
            raise CodecError("HIL_OPTICAL_FLOW with quality > 0 and integration_time_us 0")
        flow = _finite_tuple((msg.integrated_x, msg.integrated_y), "integrated_x/y", "HIL_OPTICAL_FLOW")
    gyro = _finite_tuple((msg.integrated_xgyro, msg.integrated_ygyro, msg.integrated_zgyro), "integrated_*gyro",
                         "HIL_OPTICAL_FLOW")
    dist = _finite_scalar(msg.distance, "distance", "HIL_OPTICAL_FLOW")
    return {
        "time_usec": int(msg.time_usec),
        "integration_time_us": dt,
        "flow_xy": flow,
        "gyro_xyz": gyro,
        "quality": q,
        "distance_m": dist if dist >= 0.0 else None,
        "time_delta_distance_us": int(msg.time_delta_distance_us),
        "sensor_id": int(msg.sensor_id),
        "temperature_cdeg": int(msg.temperature),
    }


# BEACON_RANGES (#61001, vamex dialect).
BEACON_SLOTS = 16  # BEACON_RANGES.ids is uint8[16], ranges float[16]


def encode_beacon_ranges(time_usec: int, ids: Sequence[int],
                         ranges_m: Sequence[float]) -> mavlink.MAVLink_beacon_ranges_message:
    """One ranging round -> BEACON_RANGES: ids[i] (0..255, distinct) and ranges_m[i] (m, float32,
    >= 0; NaN or None = not received, bit i of valid clear), in the order of simulator.sensors
    .beacons.Beacons.ids and its sample. At most 16 beacons; unused slots carry id 0 and NaN."""
    t = _time(time_usec)
    ids = [_uint(i, _UINT8, "beacon id") for i in ids]
    ranges = list(ranges_m)
    n = len(ids)
    if len(ranges) != n:
        raise CodecError(f"{n} beacon ids but {len(ranges)} ranges")
    if n > BEACON_SLOTS:
        raise CodecError(f"{n} beacons do not fit BEACON_RANGES ({BEACON_SLOTS} slots)")
    if len(set(ids)) != n:
        raise CodecError(f"beacon ids are not distinct: {ids}")
    valid = 0
    out = [math.nan] * BEACON_SLOTS
    for i, r in enumerate(ranges):
        if _missing(r):
            continue
        v = _finite(r, f"range of beacon {ids[i]}")
        if v < 0.0:
            raise CodecError(f"range of beacon {ids[i]} is negative: {v}")
        (out[i],) = _f32_fields((v,), "range")
        valid |= 1 << i
    return mavlink.MAVLink_beacon_ranges_message(t, n, valid, ids + [0] * (BEACON_SLOTS - n), out)


def decode_beacon_ranges(msg) -> dict:
    """BEACON_RANGES -> dict: time_usec, ids (tuple of count ints), ranges_m (tuple of count
    floats, m; None where not received), valid (the bitmask). Refused: count > 16, valid bits at
    or above count, a valid range that is NaN/inf or negative, repeated ids."""
    _check_type(msg, "BEACON_RANGES")
    n, valid = int(msg.count), int(msg.valid)
    if n > BEACON_SLOTS:
        raise CodecError(f"BEACON_RANGES.count {n} > {BEACON_SLOTS}")
    if valid >> n:
        raise CodecError(f"BEACON_RANGES.valid {valid:#x} sets bits at or above count {n}")
    ids = tuple(int(i) for i in msg.ids[:n])
    if len(set(ids)) != n:
        raise CodecError(f"BEACON_RANGES ids are not distinct: {ids}")
    ranges = []
    for i in range(n):
        if not valid >> i & 1:
            ranges.append(None)
            continue
        r = float(msg.ranges[i])
        if not (math.isfinite(r) and r >= 0.0):
            raise CodecError(f"BEACON_RANGES.ranges[{i}] (beacon {ids[i]}) flagged valid but is {r}")
        ranges.append(r)
    return {"time_usec": int(msg.time_usec), "ids": ids, "ranges_m": tuple(ranges), "valid": valid}


# ROPE_SENSOR (#61002, vamex dialect).
ROPE_SENSOR_ANGLES_VALID = mavlink.ROPE_SENSOR_ANGLES_VALID  # 1
ROPE_SENSOR_TENSION_VALID = mavlink.ROPE_SENSOR_TENSION_VALID  # 2
ROPE_SENSOR_TENSION_SATURATED = mavlink.ROPE_SENSOR_TENSION_SATURATED  # 4
_ROPE_SENSOR_BITS = ROPE_SENSOR_ANGLES_VALID | ROPE_SENSOR_TENSION_VALID | ROPE_SENSOR_TENSION_SATURATED


def _check_angles(gamma: float, chi: float, where: str) -> None:
    # a measured gamma may pass pi/2 by offset and noise, so only |gamma| <= pi is required
    if not (abs(gamma) <= _F32_PI and abs(chi) <= _F32_PI):
        raise CodecError(f"{where} angles out of [-pi, pi]: gamma {gamma}, chi {chi}")


def encode_rope_sensor(time_usec: int, gamma: float, chi: float, tension: float,
                       flags: int) -> mavlink.MAVLink_rope_sensor_message:
    """Rope encoder and load-cell sample -> ROPE_SENSOR, argument order simulator.sensors
    .rope_sensors' output [gamma, chi, tension, flags] (rad, rad, N, bits), so
    ``encode_rope_sensor(t, *out)`` with int(flags). A quantity whose valid bit is clear goes out
    as NaN whatever is passed; one whose bit is set must be finite (angles in [-pi, pi]).
    Saturated without tension valid, or unknown bits, are refused."""
    t = _time(time_usec)
    if isinstance(flags, float):  # the model's output array is float64
        if not (math.isfinite(flags) and flags == int(flags)):
            raise CodecError(f"flags must be an integer, got {flags!r}")
        flags = int(flags)
    f = _uint(flags, _UINT8, "flags")
    if f & ~_ROPE_SENSOR_BITS:
        raise CodecError(f"ROPE_SENSOR flags {f} has unknown bits")
    if f & ROPE_SENSOR_TENSION_SATURATED and not f & ROPE_SENSOR_TENSION_VALID:
        raise CodecError("ROPE_SENSOR tension saturated but not valid")
    g = c = tt = math.nan
    if f & ROPE_SENSOR_ANGLES_VALID:
        g, c = _f32_fields(_finite_vec((gamma, chi), 2, "gamma/chi"), "gamma/chi")
        _check_angles(g, c, "ROPE_SENSOR")
    if f & ROPE_SENSOR_TENSION_VALID:
        (tt,) = _f32_fields((_finite(tension, "tension"),), "tension")
    return mavlink.MAVLink_rope_sensor_message(t, g, c, tt, f)


def decode_rope_sensor(msg) -> dict:
    """ROPE_SENSOR -> dict: time_usec, gamma, chi (rad; None when ROPE_SENSOR_ANGLES_VALID is
    clear), tension (N; None when ROPE_SENSOR_TENSION_VALID is clear), tension_saturated, flags.
    Refused: unknown bits, saturated without valid, NaN/inf or |angle| > pi in a valid field."""
    _check_type(msg, "ROPE_SENSOR")
    f = int(msg.flags)
    if f & ~_ROPE_SENSOR_BITS:
        raise CodecError(f"ROPE_SENSOR.flags {f} has unknown bits")
    if f & ROPE_SENSOR_TENSION_SATURATED and not f & ROPE_SENSOR_TENSION_VALID:
        raise CodecError("ROPE_SENSOR tension saturated but not valid")
    gamma = chi = tension = None
    if f & ROPE_SENSOR_ANGLES_VALID:
        gamma, chi = _finite_tuple((msg.gamma, msg.chi), "gamma/chi", "ROPE_SENSOR")
        _check_angles(gamma, chi, "ROPE_SENSOR")
    if f & ROPE_SENSOR_TENSION_VALID:
        tension = _finite_scalar(msg.tension, "tension", "ROPE_SENSOR")
    return {"time_usec": int(msg.time_usec), "gamma": gamma, "chi": chi, "tension": tension,
            "tension_saturated": bool(f & ROPE_SENSOR_TENSION_SATURATED), "flags": f}
