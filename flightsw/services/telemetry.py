"""Telemetry to the ground stations: message builders and stream intervals (pure: no I/O).

Two clocks, as a HIL autopilot needs them:
* state messages (ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, POSITION_TARGET_LOCAL_NED,
  ROPE_STATE, the navigator's ESTIMATOR_STATUS and ODOMETRY, flightsw/services/nav_telemetry.py,
  and the rotor commands ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW, ESC_STATUS,
  flightsw/services/rotor_telemetry.py) carry the state and are scheduled in SIMULATED time: decimated in the
  lockstep loop (one integer compare per exchange), so a run faster than real time sends them
  faster in wall time but never more often per simulated second. ATTITUDE, LOCAL_POSITION_NED
  and GLOBAL_POSITION_INT give what the controller flies on (the autopilot's measurement): the
  truth of HIL_STATE_QUATERNION with navigation = truth, the navigator's estimate with
  navigation = estimator; ROPE_STATE and HIL_STATE_QUATERNION are always the simulator's truth,
  forwarded as received (so a ground station's tlog holds truth and estimate);
* status messages (SYS_STATUS, EXTENDED_SYS_STATE, MISSION_CURRENT, HOME_POSITION, and the fixed
  1 Hz HEARTBEAT) run on the WALL clock, so a ground station sees the vehicle, its mode and the
  loss of the simulator even when simulated time stands still.

SET_MESSAGE_INTERVAL (MAV_CMD 511) changes an interval (in microseconds of that stream's clock;
-1 off, 0 default); one table for all ground-station links.
"""
from __future__ import annotations

import math

from protocol import codec
from protocol import mavlink_vamex as mav
from protocol.geodesy import ned_to_geodetic

from ..control import controller as C
from .. import modes as M
from . import rotor_telemetry as RT
from .nav_telemetry import NavTelemetry

SIM = 0
WALL = 1

ID_HEARTBEAT = mav.MAVLINK_MSG_ID_HEARTBEAT
ID_SYS_STATUS = mav.MAVLINK_MSG_ID_SYS_STATUS
ID_ATTITUDE = mav.MAVLINK_MSG_ID_ATTITUDE
ID_LOCAL_POSITION_NED = mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ID_GLOBAL_POSITION_INT = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
ID_POSITION_TARGET_LOCAL_NED = mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
ID_ROPE_STATE = mav.MAVLINK_MSG_ID_ROPE_STATE
ID_EXTENDED_SYS_STATE = mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
ID_MISSION_CURRENT = mav.MAVLINK_MSG_ID_MISSION_CURRENT
ID_HOME_POSITION = mav.MAVLINK_MSG_ID_HOME_POSITION
ID_AUTOPILOT_VERSION = mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
ID_ACTUATOR_SCALE = mav.MAVLINK_MSG_ID_HIL_ACTUATOR_SCALE
ID_ESTIMATOR_STATUS = mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS
ID_HIL_STATE_QUATERNION = mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
ID_ODOMETRY = mav.MAVLINK_MSG_ID_ODOMETRY
ID_ACTUATOR_OUTPUT_STATUS = mav.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS
ID_SERVO_OUTPUT_RAW = mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW
ID_ESC_STATUS = mav.MAVLINK_MSG_ID_ESC_STATUS

# msg id -> (clock, default interval in us of that clock)
DEFAULT_STREAMS = {
    ID_ATTITUDE: (SIM, 100_000),
    ID_LOCAL_POSITION_NED: (SIM, 100_000),
    ID_GLOBAL_POSITION_INT: (SIM, 100_000),
    ID_POSITION_TARGET_LOCAL_NED: (SIM, 100_000),
    ID_ROPE_STATE: (SIM, 100_000),
    ID_HIL_STATE_QUATERNION: (SIM, 100_000),   # the simulator's truth, as received (PX4's ground-truth stream)
    ID_ESTIMATOR_STATUS: (SIM, 500_000),     # 2 Hz and
    ID_ODOMETRY: (SIM, 100_000),             # 10 Hz: within PX4's defaults (1-5 Hz, 10-30 Hz)
    ID_ACTUATOR_OUTPUT_STATUS: (SIM, 100_000),   # the rotor commands, 10 Hz (issue 13, item 3)
    ID_SERVO_OUTPUT_RAW: (SIM, 100_000),
    ID_ESC_STATUS: (SIM, 100_000),               # two messages per period (4 ESCs each)
    ID_SYS_STATUS: (WALL, 1_000_000),
    ID_EXTENDED_SYS_STATE: (WALL, 1_000_000),
    ID_MISSION_CURRENT: (WALL, 1_000_000),
    ID_HOME_POSITION: (WALL, 5_000_000),
    ID_ACTUATOR_SCALE: (WALL, 5_000_000),   # our controls scaling, for logs and plots
}
# messages REQUEST_MESSAGE (512) can ask for once: the streams plus these
ONE_SHOT = frozenset(DEFAULT_STREAMS) | {ID_AUTOPILOT_VERSION, ID_HEARTBEAT}
HEARTBEAT_INTERVAL_S = 1.0
INT32_MAX = 2 ** 31 - 1

CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | mav.FIRMWARE_VERSION_TYPE_DEV   # 0.1.0 dev

_SENSORS_HIL = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | mav.MAV_SYS_STATUS_SENSOR_GPS)
_CONTROL = (mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_TARGET_MASK = (mav.POSITION_TARGET_TYPEMASK_AX_IGNORE | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
                | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
_AUTO_FLAGS = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
               | mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
               | mav.MAV_MODE_FLAG_HIL_ENABLED)
STATUSTEXT_LEN = 50


class Streams:
    """Intervals and next due times of the periodic messages, per clock."""

    def __init__(self):
        self.interval = {mid: iv for mid, (_, iv) in DEFAULT_STREAMS.items()}
        self.clock = {mid: c for mid, (c, _) in DEFAULT_STREAMS.items()}
        self._next = {mid: 0 for mid in DEFAULT_STREAMS}
        self.next_sim_due = 0      # earliest due time of any SIM stream (the hot-path check)
        self._update_sim_due()

    def _update_sim_due(self) -> None:
        due = [self._next[m] for m, c in self.clock.items() if c == SIM and self.interval[m] > 0]
        self.next_sim_due = min(due) if due else 2 ** 63

    def supports(self, msg_id: int) -> bool:
        return msg_id in self.interval

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 off, 0 default, > 0 interval in us. False: refused."""
        if msg_id not in self.interval or not math.isfinite(interval_us):
            return False
        iv = int(interval_us)
        if iv == 0:
            iv = DEFAULT_STREAMS[msg_id][1]
        elif iv < 0:
            if iv != -1:
                return False
            iv = -1
        elif iv < 1000 or iv > INT32_MAX:   # faster than 1 kHz, or beyond MESSAGE_INTERVAL's int32: refused
            return False
        self.interval[msg_id] = iv
        self._next[msg_id] = 0
        self._update_sim_due()
        return True

    def get_interval(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 off, 0 not available."""
        return self.interval.get(msg_id, 0)

    def due(self, clock: int, now_us: int) -> list[int]:
        """Streams of this clock due at now_us; their next times are advanced."""
        out = []
        nxt = self._next
        for mid, c in self.clock.items():
            iv = self.interval[mid]
            if c != clock or iv <= 0 or now_us < nxt[mid]:
                continue
            out.append(mid)
            n = nxt[mid] + iv
            nxt[mid] = n if n > now_us else now_us + iv
        if clock == SIM:
            self._update_sim_due()
        return out

    def reset_sim(self) -> None:
        """Simulated time restarted: every SIM stream is due at once."""
        for mid, c in self.clock.items():
            if c == SIM:
                self._next[mid] = 0
        self._update_sim_due()


def euler_zyx(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of a quaternion B -> NED, scalar first."""
    q0, q1, q2, q3 = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    roll = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    s = 2.0 * (q0 * q2 - q3 * q1)
    pitch = math.asin(max(-1.0, min(1.0, s)))
    yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


def statustext(severity: int, text: str, chunk_id: int = 0) -> list:
    """STATUSTEXT message(s): texts over 50 characters go in chunks (MAVLink 2 id/chunk_seq)."""
    raw = text.encode("utf-8", "replace")
    if len(raw) <= STATUSTEXT_LEN:
        return [mav.MAVLink_statustext_message(severity, raw)]
    raw = raw[:4 * STATUSTEXT_LEN - 1]
    chunks = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
    cid = chunk_id or 1
    return [mav.MAVLink_statustext_message(severity, c, cid, k) for k, c in enumerate(chunks)]


class Telemetry:
    """Builds the messages of one vehicle from an Autopilot (flightsw/autopilot.py)."""

    def __init__(self, autopilot, system_id: int):
        self.ap = autopilot
        self.system_id = system_id
        self.hil_fresh = False          # told by the shell (wall clock)
        self.errors_comm = 0            # malformed/unknown messages (told by the shell)
        h = autopilot.home
        self._home = (int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), int(round(h.alt_m * 1000.0)))
        self._builders = {
            ID_HEARTBEAT: self.heartbeat, ID_SYS_STATUS: self.sys_status, ID_ATTITUDE: self.attitude,
            ID_LOCAL_POSITION_NED: self.local_position, ID_GLOBAL_POSITION_INT: self.global_position,
            ID_POSITION_TARGET_LOCAL_NED: self.position_target, ID_ROPE_STATE: self.rope_state,
            ID_EXTENDED_SYS_STATE: self.extended_sys_state, ID_MISSION_CURRENT: self.mission_current,
            ID_HOME_POSITION: self.home_position, ID_AUTOPILOT_VERSION: self.autopilot_version,
            ID_ACTUATOR_SCALE: self.actuator_scale, ID_HIL_STATE_QUATERNION: self.hil_state,
            ID_ACTUATOR_OUTPUT_STATUS: self.actuator_output_status, ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            ID_ESC_STATUS: self.esc_status,
        }
        nav = getattr(autopilot, "navigator", None)
        self.nav = NavTelemetry(nav) if nav is not None else None
        if self.nav is not None:
            self._builders[ID_ESTIMATOR_STATUS] = self.nav.estimator_status
            self._builders[ID_ODOMETRY] = self.odometry

    def build(self, msg_id: int):
        """The message with this id now (a list where one period takes several: ESC_STATUS), or
        None when there is nothing to report yet."""
        b = self._builders.get(msg_id)
        return b() if b is not None else None

    def build_messages(self, msg_ids) -> list:
        """The messages of these ids, flat, the ones with nothing to report left out."""
        out = []
        for mid in msg_ids:
            m = self.build(mid)
            if m is None:
                continue
            if isinstance(m, list):
                out.extend(m)
            else:
                out.append(m)
        return out

    def _ms(self) -> int:
        t = self.ap.t_us
        return 0 if t is None else (t // 1000) & 0xFFFFFFFF

    # --- status (wall clock) -------------------------------------------------------------
    def heartbeat(self):
        ap = self.ap
        base = _AUTO_FLAGS | (mav.MAV_MODE_FLAG_SAFETY_ARMED if ap.armed else 0)
        if not ap.armed:
            status = mav.MAV_STATE_STANDBY
        elif self.hil_fresh:
            status = mav.MAV_STATE_ACTIVE
        else:
            status = mav.MAV_STATE_CRITICAL
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_HEXAROTOR, mav.MAV_AUTOPILOT_PX4, base,
                                             M.custom_mode(ap.mode), status, 3)

    def sys_status(self):
        ap = self.ap
        present = _SENSORS_HIL | _CONTROL
        enabled = _SENSORS_HIL | (_CONTROL if ap.armed else 0)
        health = present if self.hil_fresh else (present & ~_SENSORS_HIL)
        st = ap.stats
        return mav.MAVLink_sys_status_message(
            present, enabled, health, 0, 65535, -1, -1, 0,
            min(self.errors_comm, 65535), min(st.bad_states, 65535), min(st.bad_outputs, 65535),
            min(st.rope_missing, 65535), min(st.time_resets + st.time_jumps, 65535))

    def extended_sys_state(self):
        return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, M.landed_state(self.ap.mode))

    def mission_current(self):
        ap = self.ap
        n = ap.mission_count
        return mav.MAVLink_mission_current_message(
            ap.mission_current if n else 0, n if n else 65535, ap.mission_state,
            1 if ap.mode == M.Mode.MISSION else 2)

    def home_position(self):
        lat, lon, alt = self._home
        t = self.ap.t_us or 0
        return mav.MAVLink_home_position_message(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                                 0.0, 0.0, 0.0, t)

    def autopilot_version(self):
        uid = self.system_id
        return mav.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid)

    # --- state (simulated time) ----------------------------------------------------------
    def attitude(self):
        ap = self.ap
        if ap.t_us is None:
            return None
        m = ap.meas
        roll, pitch, yaw = euler_zyx(m[6:10])
        return mav.MAVLink_attitude_message(self._ms(), roll, pitch, yaw, float(m[10]), float(m[11]), float(m[12]))

    def local_position(self):
        ap = self.ap
        if ap.t_us is None:
            return None
        m = ap.meas
        return mav.MAVLink_local_position_ned_message(self._ms(), float(m[0]), float(m[1]), float(m[2]),
                                                      float(m[3]), float(m[4]), float(m[5]))

    def global_position(self):
        ap = self.ap
        _, _, yaw = euler_zyx(ap.meas[6:10])
        hdg = int(round(math.degrees(yaw) * 100.0)) % 36000
        if ap.on_estimator:
            return self._global_from_estimate(hdg)
        h = ap.hil
        if h is None:
            return None
        rel = min(max(h.alt - self._home[2], -INT32_MAX - 1), INT32_MAX)   # alt near int32's ends
        return mav.MAVLink_global_position_int_message(self._ms(), h.lat, h.lon, h.alt, rel,
                                                       h.vx, h.vy, h.vz, hdg)

    def _global_from_estimate(self, hdg: int):
        """GLOBAL_POSITION_INT of the estimate: its NED position through the Mars geodesy around
        the autopilot's origin (the simulator's take-off point), as the truth is sent."""
        ap = self.ap
        m = ap.meas
        if ap.t_us is None or not all(math.isfinite(float(v)) for v in m[0:6]):
            return None
        lat, lon, h = ned_to_geodetic(m[0:3].tolist(), ap.origin)
        clamp = lambda v: min(max(int(round(v)), -INT32_MAX - 1), INT32_MAX)     # noqa: E731
        c16 = lambda v: min(max(int(round(v * 100.0)), -32768), 32767)           # noqa: E731
        alt = clamp(h * 1000.0)
        return mav.MAVLink_global_position_int_message(
            self._ms(), clamp(lat * 1e7), clamp(lon * 1e7), alt, clamp(alt - self._home[2]),
            c16(m[3]), c16(m[4]), c16(m[5]), hdg)

    def odometry(self):
        return self.nav.odometry(self.ap.stats.time_resets)

    def position_target(self):
        ap = self.ap
        if ap.t_us is None or not ap.flying:
            return None
        # the reference the position loop tracks (r_r, v_r of eq. 96; r~_r with PCA), as PX4
        # reports the setpoint its position controller tracks
        r = ap.sig[C.S_RR:C.S_RR + 3]          # at t_k, the instant of the state it answers
        v = ap.sig[C.S_VR:C.S_VR + 3]
        return mav.MAVLink_position_target_local_ned_message(
            self._ms(), mav.MAV_FRAME_LOCAL_NED, _TARGET_MASK, float(r[0]), float(r[1]), float(r[2]),
            float(v[0]), float(v[1]), float(v[2]), 0.0, 0.0, 0.0, 0.0, 0.0)

    def actuator_scale(self):
        """HIL_ACTUATOR_SCALE with OUR omega_max (controller file's vehicle.rpm_max): how a log's
        HIL_ACTUATOR_CONTROLS / ACTUATOR_OUTPUT_STATUS controls turn back into rotor speeds."""
        v = self.ap.params.vehicle
        return codec.encode_actuator_scale(self.ap.t_us or 0, v.rpm_max, len(v.rotor_spin),
                                           f"{self.ap.params.source} vehicle.rpm_max")

    # --- rotor commands of the last answer (flightsw/services/rotor_telemetry.py) -----------------
    def _rotors(self):
        """(time_usec, controls, rotor count) of the last answer, or None before the first state."""
        ap = self.ap
        if ap.t_us is None:
            return None
        return ap.t_us, ap.controls, len(ap.params.vehicle.rotor_spin)

    def actuator_output_status(self):
        r = self._rotors()
        return None if r is None else RT.actuator_output_status(*r)

    def servo_output_raw(self):
        r = self._rotors()
        return None if r is None else RT.servo_output_raw(*r, self.ap.armed)

    def esc_status(self):
        r = self._rotors()
        return None if r is None else RT.esc_status(*r, self.ap.params.vehicle.rpm_max)

    def hil_state(self):
        """The simulator's last good HIL_STATE_QUATERNION (truth), field for field."""
        h = self.ap.hil
        if h is None:
            return None
        return mav.MAVLink_hil_state_quaternion_message(
            h.time_usec, h.attitude_quaternion, h.rollspeed, h.pitchspeed, h.yawspeed, h.lat, h.lon, h.alt,
            h.vx, h.vy, h.vz, h.ind_airspeed, h.true_airspeed, h.xacc, h.yacc, h.zacc)

    def rope_state(self):
        r = self.ap.rope
        if r is None:
            return None
        return mav.MAVLink_rope_state_message(r.time_usec, r.x, r.y, r.z, r.vx, r.vy, r.vz, r.length,
                                              r.tension, r.gamma, r.chi)
