"""The simulator's side of the lockstep exchange (docs/processes.md, "vamex-sim"), without I/O.

``Lockstep`` holds the plant state at the current exchange time t_k, the encoded state message
pair for t_k, and the counters of everything the flight software sent. The shell
(simulator/process.py) owns the link, the clocks and the signals and drives it:

    ls = Lockstep(vp, vehicle_id=1, period_us=4000)
    link.send_messages(ls.state_messages())      # HIL_STATE_QUATERNION + ROPE_STATE for t_k
                                                  # (at t_0 after HIL_ACTUATOR_SCALE)
    for msg in link.recv(timeout):                # until ls.has_command, re-sending on timeouts
        link.send_messages(ls.handle(msg))        # replies (COMMAND_ACK), usually none
    ls.step()                                     # hold u_c over [t_k, t_k + period], t_(k+1)

The shell's ordinary exchange is one compiled call instead: ``take_step`` takes the answer from
the raw datagram, steps, and frames the next state's datagram (``exchange_into``), which
``state_datagram`` then hands out if the sequence number is still the one it was framed with.

With a sensor suite (simulator/sensors/suite.py) the state messages of t_k are preceded by that
step's sensor messages and their SENSOR_STEP (protocol/sensor_messages.py, the closing rule of
docs/processes.md): the suite is sampled inside the compiled step, once per step, so a re-send
repeats the same messages.

The plant keeps its full double-precision state; only the messages are quantised. Time is
integer microseconds, physics is RK4 at 1 ms, the exchange period a multiple of it.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from protocol import codec
from protocol import mavlink_vamex as mv
from protocol.hot_answer import ARMED, DECLINED, controls_into
from protocol.hot_codec import LAYOUTS, frame_crc
from protocol.hot_encode import StepEncoder, encode_step_into
from protocol.sensor_messages import WireSettings, step_messages
from protocol.geodesy import GeodeticOrigin
from protocol.rotation import body_from_ned, dcm_normalised, rope_angles_body

from . import param_layout as P
from . import plant
from . import state_layout as S
from .atmosphere import gravity
from .params import VehicleParams
from .rope import rope_tension
from .sensors.suite import SensorSuite, sensors_close_step, sensors_physics_step
from .truth_log import BLOCK_ROWS, MemorySink
from .scenario import Scenario
from .wind import Wind, WindConfig
from .wind_field import NO_PROFILE, StreamedWind, step_wind

PHYSICS_DT_US = 1000                  # 1 kHz RK4, always
SIM_COMPONENT = mv.MAV_COMP_ID_USER1  # 25: "the simulator" of vehicle N
MIN_PERIOD_US, MAX_PERIOD_US = 1000, 10000   # exchange rate 1000 .. 100 Hz

# layout of the output vector of outputs_into
O_ACC = 0        # specific force in B [m/s^2], 3
O_D = 3          # r^RQ = r^Q - r^R, NED [m], 3
O_DV = 6         # v^RQ, NED [m/s], 3
O_LENGTH = 9     # rope length [m]
O_TENSION = 10   # rope tension [N]
O_GAMMA = 11     # rope elevation gamma [rad] (eq. 15, above the x_B-y_B plane)
O_CHI = 12       # rope azimuth chi [rad] (eq. 15, in the x_B-y_B plane)
N_OUT = 13
N_AUX = 2 * S.N_STATE   # derivative, derivative scratch (>= 21)


def period_from_rate(rate_hz: float) -> int:
    """Exchange period in us for a rate in Hz; ValueError unless it is a whole number of 1 ms
    physics steps between 100 and 1000 Hz."""
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate {rate_hz!r} Hz is not a positive number")
    period = 1e6 / rate_hz
    period_us = int(round(period))
    if abs(period - period_us) > 1e-6 or period_us % PHYSICS_DT_US:
        raise ValueError(f"rate {rate_hz:g} Hz gives a period of {period:g} us, not a multiple of the "
                         f"{PHYSICS_DT_US} us physics step (100, 125, 200, 250, 500 or 1000 Hz)")
    if not MIN_PERIOD_US <= period_us <= MAX_PERIOD_US:
        raise ValueError(f"rate {rate_hz:g} Hz outside 100..1000 Hz")
    return period_us


def origin_of(vp: VehicleParams) -> GeodeticOrigin:
    """The I-frame origin: the take-off point of the vehicle file's [site] on its Mars ellipsoid."""
    return GeodeticOrigin(lat_deg=vp.site.latitude_deg, lon_deg=vp.site.longitude_deg,
                          h_m=vp.site.takeoff_height_m, a=vp.mars.semi_major_axis_m,
                          e2=vp.mars.eccentricity_sq)


# --- compiled: outputs and one exchange of physics -------------------------------------------
@njit(cache=True, error_model="numpy")
def outputs_into(x, u_c, wind, p, out, aux):
    """What the simulator reports at state x: the specific force in B for the held command u_c
    and wind (plant.specific_force_body) and the rope telemetry (plant.rope_outputs)."""
    xd = aux[0:S.N_STATE]
    scratch = aux[S.N_STATE:2 * S.N_STATE]
    w_cmd = scratch[15:21]
    plant.rotor_commands_into(u_c, p, w_cmd)
    plant.derivative_into(x, w_cmd, wind, p, xd, scratch)
    g = gravity(p[P.H0] - x[S.R + 2], p)
    R = dcm_normalised(x[S.Q], x[S.Q + 1], x[S.Q + 2], x[S.Q + 3])   # R_IB; R^T maps I -> B
    ax, ay, az = xd[S.V], xd[S.V + 1], xd[S.V + 2] - g
    # R^T (a - g): what an accelerometer at R reads
    out[O_ACC], out[O_ACC + 1], out[O_ACC + 2] = body_from_ned(R, ax, ay, az)
    dx, dy, dz = x[S.RB] - x[S.R], x[S.RB + 1] - x[S.R + 1], x[S.RB + 2] - x[S.R + 2]
    dvx, dvy, dvz = x[S.VB] - x[S.V], x[S.VB + 1] - x[S.V + 1], x[S.VB + 2] - x[S.V + 2]
    tension, length, _, _, _ = rope_tension(dx, dy, dz, dvx, dvy, dvz, p)
    bx, by, bz = body_from_ned(R, dx, dy, dz)      # r^RQ in B, eq. (13)
    out[O_D], out[O_D + 1], out[O_D + 2] = dx, dy, dz
    out[O_DV], out[O_DV + 1], out[O_DV + 2] = dvx, dvy, dvz
    out[O_LENGTH] = length
    out[O_TENSION] = tension
    out[O_GAMMA], out[O_CHI] = rope_angles_body(bx, by, bz)    # eq. (15), ROPE_STATE's definition


@njit(cache=True, error_model="numpy")
def advance_into(x, u_c, winds, prof, p, dt, work, out, aux, x_row, u_row, w_row, w6):
    """One exchange: log (x, u_c, winds) into the rows, hold u_c over len(winds) RK4 steps of dt
    (winds[s] over step s), then write the outputs at the new state (held u_c, last wind). With
    a scenario (prof not empty) winds are (mean, uniform) rows and the plant gets, and the log
    holds, the wind of each body at its height (simulator/wind_field.py; w6 scratch of 6)."""
    for j in range(x.shape[0]):
        x_row[j] = x[j]
    for j in range(6):
        u_row[j] = u_c[j]
    n = winds.shape[0]
    w = winds[0]
    for s in range(n):
        w = step_wind(x, winds, s, prof, w6)
        for j in range(w_row.shape[1]):
            w_row[s, j] = w[j]
        plant.rk4_steps_into(x, u_c, w, p, dt, 1, work)
    outputs_into(x, u_c, w, p, out, aux)


@njit(cache=True, error_model="numpy")
def advance_sensed_into(x, u_c, winds, prof, p, dt, work, out, aux, x_row, u_row, w_row, w6, t_us, dt_us, st,
                        frame):
    """advance_into with the sensor suite: the same RK4 steps (so the same trajectory, bit for
    bit), after each one the suite's physics step (IMU, flow integral), and at the end, t_us +
    len(winds) dt_us = t_(k+1), the frame of step k+1 (simulator/sensors/suite.py)."""
    for j in range(x.shape[0]):
        x_row[j] = x[j]
    for j in range(6):
        u_row[j] = u_c[j]
    n = winds.shape[0]
    w = winds[0]
    for s in range(n):
        w = step_wind(x, winds, s, prof, w6)
        for j in range(w_row.shape[1]):
            w_row[s, j] = w[j]
        plant.rk4_steps_into(x, u_c, w, p, dt, 1, work)
        t_us += dt_us
        sensors_physics_step(x, u_c, w, p, t_us, st)
    outputs_into(x, u_c, w, p, out, aux)
    sensors_close_step(x, p, t_us, st, frame)


# --- compiled: the whole ordinary exchange in one call (issue 12) -----------------------------
# ints[] of exchange_into / exchange_sensed_into: what they read, and the datagram length they write
I_VEHICLE, I_T, I_SEQ, I_SYSID, I_COMPID, I_LENGTH, N_INTS = range(7)


@njit(cache=True, error_model="numpy")
def exchange_into(data, ints, w2, u_c, x, winds, prof, p, dt, work, out, aux, x_row, u_row, w_row, w6, f32, g,
                  wc, buf, counts, no_frame, period_us):
    """The answer for t_k taken from the raw datagram (protocol/hot_answer.controls_into), the
    exchange's physics with it (advance_into) and the datagram of t_(k+1) (encode_step_into,
    ints[I_LENGTH]: its length, -1 where the codec must decide), in one call: ARMED or DISARMED;
    DECLINED with nothing done (take the answer the Python way)."""
    got = controls_into(data, ints[I_VEHICLE], ints[I_T], w2, u_c, f32)
    if got == DECLINED:
        return got
    advance_into(x, u_c, winds, prof, p, dt, work, out, aux, x_row, u_row, w_row, w6)
    ints[I_LENGTH] = encode_step_into(buf, ints[I_T] + period_us, x, out, g, False, no_frame, wc, ints[I_SEQ],
                                      ints[I_SYSID], ints[I_COMPID], counts)
    return got


@njit(cache=True, error_model="numpy")
def exchange_sensed_into(data, ints, w2, u_c, x, winds, prof, p, dt, work, out, aux, x_row, u_row, w_row, w6,
                         f32, g, wc, buf, counts, st, frame, dt_us, period_us):
    """exchange_into with the sensor suite (advance_sensed_into): the next state's datagram
    carries the sensor messages of the step too."""
    got = controls_into(data, ints[I_VEHICLE], ints[I_T], w2, u_c, f32)
    if got == DECLINED:
        return got
    advance_sensed_into(x, u_c, winds, prof, p, dt, work, out, aux, x_row, u_row, w_row, w6, ints[I_T], dt_us, st,
                        frame)
    ints[I_LENGTH] = encode_step_into(buf, ints[I_T] + period_us, x, out, g, True, frame, wc, ints[I_SEQ],
                                      ints[I_SYSID], ints[I_COMPID], counts)
    return got


# --- the lockstep state machine ---------------------------------------------------------------
@dataclass
class Counters:
    exchanges: int = 0      # steps taken (answers accepted)
    resends: int = 0        # states sent again for want of an answer (counted by the shell)
    stale: int = 0          # controls for a time we are not waiting for and never sent
    duplicates: int = 0     # controls for an exchange already answered
    refused: int = 0        # controls for t_k with NaN/inf or out-of-range values
    not_lockstep: int = 0   # controls for t_k without flags bit 0
    other_system: int = 0   # controls from a system other than the vehicle's
    disarmed: int = 0       # exchanges held at zero because the answer was not armed
    commands: int = 0       # COMMAND_LONG to (N, 25) answered
    ignored: int = 0        # messages of other types (heartbeats, anything unexpected)

    def as_dict(self) -> dict:
        return asdict(self)


_HIL_CONTROLS = mv.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_CONTROLS_ID = _HIL_CONTROLS.to_bytes(3, "little")
_CONTROLS_CRC_EXTRA = mv.MAVLink_hil_actuator_controls_message.crc_extra
_CONTROLS_WIRE = LAYOUTS[_HIL_CONTROLS].struct
_CONTROLS_SIZE = _CONTROLS_WIRE.size
_COMMAND_LONG = mv.MAVLINK_MSG_ID_COMMAND_LONG
SHUTDOWN = "shutdown command"


class Lockstep:
    """Plant state at t_k plus the bookkeeping of the exchange for t_k (see module docstring).

    State: ``t_us`` (t_k), ``x`` (plant state at t_k, float64[25], the plant's own numbers),
    ``u_held`` (command held over the last step), ``has_command`` / ``u_next`` (the accepted
    answer for t_k), ``stop_reason`` (set by a shutdown command), ``counters``.
    """

    def __init__(self, vp: VehicleParams, *, vehicle_id: int = 1, period_us: int = 4000,
                 wind: WindConfig | None = None, end_time_us: int | None = None,
                 log: bool = True, p: np.ndarray | None = None, sink=None,
                 sensors: SensorSuite | None = None, scenario: Scenario | None = None,
                 compiled_codec: bool = True) -> None:
        if period_us % PHYSICS_DT_US or not MIN_PERIOD_US <= period_us <= MAX_PERIOD_US:
            raise ValueError(f"period {period_us} us is not a multiple of {PHYSICS_DT_US} us in "
                             f"{MIN_PERIOD_US}..{MAX_PERIOD_US}")
        if not 1 <= vehicle_id <= 255:
            raise ValueError(f"vehicle id {vehicle_id} outside 1..255 (a MAVLink system id)")
        self.vp = vp
        self.vehicle_id = int(vehicle_id)
        self.period_us = int(period_us)
        self.n_sub = self.period_us // PHYSICS_DT_US
        self.end_time_us = end_time_us
        self.p = plant.pack(vp) if p is None else p      # packed once
        self.origin = origin_of(vp)
        # controls[i] = (omega_c,i / omega_max)^2 (the dialect's definition), decoded with OUR
        # omega_max and announced in HIL_ACTUATOR_SCALE, so that a flight software normalising
        # with another one refuses to arm instead of being rescaled silently
        self.omega_max = vp.propulsion.rpm_max * math.pi / 30.0
        self.scale_source = f"{vp.source} propulsion.rpm_max"
        if scenario is not None and wind is not None:
            raise ValueError("give either a wind or a scenario, not both")
        self.wind_cfg = wind or WindConfig()
        self.scenario = scenario
        if scenario is None:
            self._wind = Wind(self.wind_cfg, PHYSICS_DT_US * 1e-6)
            self._prof = NO_PROFILE
            self._winds = np.empty((self.n_sub, 3))
            self._winds[:] = self._wind.steady    # stays so when the wind is steady
        else:                                 # rows of (mean, uniform) wind, the profile at the bodies
            self._wind = StreamedWind(scenario, PHYSICS_DT_US * 1e-6)
            self._prof = self._wind.prof
            self._winds = np.empty((self.n_sub, 6))
            self._wind.take_into(self._winds)     # the rows of the first step (its outputs at t_0 too)
        self._w6 = np.empty(6)
        self._wind_width = 3 if scenario is None else 6   # the truth log's wind: one, or each body's
        self._zero = np.zeros(6)

        self.t0_us = 0
        self.t_us = 0
        self.x = plant.initial_state(vp)
        self.u_held = np.zeros(6)
        self.u_next = np.zeros(6)
        self.has_command = False
        self.stop_reason: str | None = None
        self.counters = Counters()
        self.first_refusal: str | None = None
        self.time_plant_s = 0.0   # in the compiled step (RK4 + outputs)
        self.time_codec_s = 0.0   # encoding the state, decoding the commands
        self.time_sensor_codec_s = 0.0   # encoding the sensor messages and SENSOR_STEP (step_messages)
        self.sensor_messages = 0         # sensor messages built (once per step, re-sends not counted)

        self._work = np.empty((6, S.N_STATE))
        self._out = np.empty(N_OUT)
        self._aux = np.empty(N_AUX)
        w0 = step_wind(self.x, self._winds, 0, self._prof, self._w6)
        outputs_into(self.x, self.u_held, w0, self.p, self._out, self._aux)
        if scenario is None:
            self._draw_winds()                    # the first step's (its outputs at t_0 had the steady wind)

        # sensors: the suite is sampled inside the compiled step; its frame of t_0 now
        self.sensors = sensors
        if sensors is not None:
            if sensors.p_plant is not self.p and not np.array_equal(sensors.p_plant, self.p):
                raise ValueError("the sensor suite was built for other plant parameters")
            if sensors.enabled["imu"] and self.period_us % sensors.imu_period_us:
                raise ValueError(f"exchange period {self.period_us} us is not a whole number of IMU periods "
                                 f"({sensors.imu_period_us} us): the IMU mean of a step would vary in length")
            a = sensors.altimeter_wire
            self._wire = WireSettings(a.min_m, a.max_m, a.band_m, a.sigma_near_m, a.sigma_far_m)
            self.frame = sensors.frame
            sensors_close_step(self.x, self.p, self.t_us, sensors.state, self.frame)
        else:
            self.frame = None
        # the datagram of each step in one compiled call (protocol/hot_encode.py, issue 12); the
        # codec's objects (state_messages) for the first exchange, re-sends it declines and tests
        assert (S.R, S.V, S.Q, S.W) == (0, 3, 6, 10) and (O_ACC, O_D) == (0, 3)   # hot_encode's layout
        self.compiled_codec = bool(compiled_codec)
        self._encoder = StepEncoder(self.origin, self._wire if sensors is not None else None)
        self._counted = False    # the sensor messages of this step counted (once, not per re-send)
        # take_step: the answer, the step and the next state's datagram in one compiled call; the
        # datagram kept with the sequence number and ids it was framed with (state_datagram)
        self._ints = np.zeros(N_INTS, dtype=np.int64)
        self._ints[I_VEHICLE] = self.vehicle_id
        self._w2 = self.omega_max * self.omega_max      # codec.rotor_commands' scale, as it computes it
        self._f32 = np.empty(1, np.float32)
        self._framed: tuple | None = None               # (t_us, seq, sysid, compid, datagram or None)

        # truth log: the compiled step writes the rows (x, u_c, winds) of each exchange into a
        # fixed block, handed to the sink when full (simulator/truth_log.py): memory stays bounded
        self._log = log
        self.truth_sink = (sink if sink is not None else MemorySink()) if log else None
        if log:
            self.truth_sink.bind(self.truth_row_shapes())
        self._rows = 0      # rows logged in all
        self._k = 0         # rows in the block
        self._alloc_rows(BLOCK_ROWS if log else 1)
        self._msgs = None
        self._msgs = self.state_messages()

    # --- truth log -----------------------------------------------------------------------
    def truth_row_shapes(self) -> dict:
        return {"x": (S.N_STATE,), "u_c": (6,), "wind": (self.n_sub, self._wind_width)}

    def _alloc_rows(self, n: int) -> None:
        """A block of n rows (the rows already in the block handed to the sink first)."""
        if self._log:
            self.flush_truth()
        self._log_x = np.empty((n, S.N_STATE))
        self._log_u = np.empty((n, 6))
        self._log_w = np.empty((n, self.n_sub, self._wind_width))

    def flush_truth(self) -> None:
        """Hand the rows in the block to the sink (at the stop; also done whenever it is full)."""
        if self._log and self._k:
            k = self._k
            self.truth_sink.append({"x": self._log_x[:k], "u_c": self._log_u[:k], "wind": self._log_w[:k]})
            self._k = 0

    def truth_scalars(self) -> dict:
        """The entries of the truth log after the row arrays: state now and the constants."""
        return {
            "t_final_us": np.int64(self.t_us),
            "x_final": self.x.copy(),
            "period_us": np.int64(self.period_us),
            "physics_dt_us": np.int64(PHYSICS_DT_US),
            "vehicle_id": np.int64(self.vehicle_id),
        }

    def truth(self) -> dict:
        """Arrays of the truth log: t_us (K) int64, x (K, 25) the plant state at each t_k, u_c
        (K, 6) the command held over [t_k, t_k + period] (rad^2/s^2), wind (K, n_sub, 3) the
        wind of each physics step of it (NED, m/s; with a scenario (K, n_sub, 6): the vehicle's
        wind, then the balloon's, each at its height); t_final_us, x_final (state now)."""
        k = self._rows if self._log else 0
        blocks = {"x": self._log_x, "u_c": self._log_u, "wind": self._log_w}
        rows = {}
        for name, block in blocks.items():
            stored = self.truth_sink.stored(name) if self._log else []
            rows[name] = np.concatenate(stored + [block[:self._k if self._log else 0]])
        return {
            "t_us": self.t0_us + self.period_us * np.arange(k, dtype=np.int64),
            **rows,
            **self.truth_scalars(),
        }

    # --- messages out --------------------------------------------------------------------
    def _encode(self):
        t0 = time.perf_counter()
        xs = self.x.tolist()
        o = self._out.tolist()
        hil = codec.encode_hil_state(self.t_us, xs[S.R:S.R + 3], xs[S.V:S.V + 3], xs[S.Q:S.Q + 4],
                                     xs[S.W:S.W + 3], o[O_ACC:O_ACC + 3], self.origin)
        rope = codec.encode_rope_state(self.t_us, o[O_D:O_D + 3], o[O_DV:O_DV + 3], o[O_LENGTH],
                                       o[O_TENSION], o[O_GAMMA], o[O_CHI])
        t1 = time.perf_counter()
        self.time_codec_s += t1 - t0
        msgs = [hil, rope]
        if self.sensors is not None:
            sensed, n = step_messages(self.frame, self._wire)    # ... then their SENSOR_STEP
            self.time_sensor_codec_s += time.perf_counter() - t1
            if not self._counted:
                self.sensor_messages += n
                self._counted = True
            msgs = sensed + msgs
        if self.t_us == self.t0_us:
            return [self.scale_message()] + msgs
        return msgs

    def state_messages(self) -> list:
        """The send of t_k (the same objects on every re-send): the sensor messages of step k and
        their SENSOR_STEP if there is a sensor suite, then HIL_STATE_QUATERNION and ROPE_STATE, which close the step;
        at the first exchange t_0 all preceded by HIL_ACTUATOR_SCALE (scale_message), so that the
        flight software knows the command scaling before its first state. Built through the codec
        when first asked for in a step (it raises CodecError for numbers it refuses)."""
        if self._msgs is None:
            self._msgs = self._encode()
        return self._msgs

    def state_datagram(self, seq: int, sysid: int, compid: int) -> tuple[bytes, int] | None:
        """The frames of state_messages() framed with these sequence numbers (seq, seq + 1, ...)
        and ids, made by the compiled encoder: (bytes, frames). None where the codec must
        decide: the first exchange (it carries HIL_ACTUATOR_SCALE), compiled_codec off, or a
        number the compiled encoder leaves to the codec; then send state_messages()."""
        if not self.compiled_codec or self.t_us == self.t0_us:
            return None
        framed = self._framed
        if framed is not None and framed[:4] == (self.t_us, seq, sysid, compid):
            got = framed[4]               # framed by take_step with these numbers
        else:
            t0 = time.perf_counter()
            got = self._encoder.encode(self.t_us, self.x, self._out, self.frame, seq, sysid, compid)
            self.time_codec_s += time.perf_counter() - t0
        if got is None:
            return None
        data, frames, n = got
        if not self._counted:
            self.sensor_messages += n
            self._counted = True
        return data, frames

    def scale_message(self):
        """HIL_ACTUATOR_SCALE: the omega_max (vehicle file's propulsion.rpm_max) that controls
        are decoded with, stamped t_k; also sent with every HEARTBEAT by the shell."""
        return codec.encode_actuator_scale(self.t_us, self.vp.propulsion.rpm_max, 6, self.scale_source)

    def heartbeat(self, status: int = mv.MAV_STATE_ACTIVE):
        return mv.MAVLink_heartbeat_message(mv.MAV_TYPE_GENERIC, mv.MAV_AUTOPILOT_INVALID, 0, 0, status, 3)

    def is_flight_software_heartbeat(self, msg) -> bool:
        """HEARTBEAT of the vehicle's system from a component other than the simulator's."""
        return (msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == self.vehicle_id
                and msg.get_srcComponent() != SIM_COMPONENT)

    @property
    def end_reached(self) -> bool:
        return self.end_time_us is not None and self.t_us >= self.end_time_us

    # --- messages in ---------------------------------------------------------------------
    def handle(self, msg) -> list:
        """Take one received message; returns the messages to send in reply (maybe none)."""
        mid = msg.get_msgId()
        if mid == _HIL_CONTROLS:
            self._controls(msg)
            return []
        if mid == _COMMAND_LONG:
            return self._command(msg)
        self.counters.ignored += 1
        return []

    def take_answer(self, data: bytes) -> bool:
        """A datagram that is one unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS frame with a good CRC
        (the flight software's ordinary answer) taken as handle() takes the message, without
        parsing it into an object: True. False, with nothing done, for any other datagram:
        parse it and handle its messages."""
        n = len(data)
        if (n < 12 or data[0] != 0xFD or data[2] != 0 or n != data[1] + 12 or data[1] > _CONTROLS_SIZE
                or data[7:10] != _CONTROLS_ID):
            return False              # (a payload longer than the message's: the parser decides)
        if frame_crc(data[1:n - 2], _CONTROLS_CRC_EXTRA) != data[n - 2:]:
            return False
        t0 = time.perf_counter()
        payload = data[10:n - 2]
        v = _CONTROLS_WIRE.unpack(payload + bytes(_CONTROLS_SIZE - len(payload)))
        self.time_codec_s += time.perf_counter() - t0
        # wire order: time_usec, flags, controls[16], mode
        self._take_controls(data[5], v[0], v[1], v[2:18], v[18])
        return True

    def _controls(self, msg) -> None:
        self._take_controls(msg.get_srcSystem(), msg.time_usec, msg.flags, msg.controls, msg.mode)

    def _take_controls(self, src: int, t: int, flags: int, controls, mode: int) -> None:
        c = self.counters
        if src != self.vehicle_id:
            c.other_system += 1
            return
        if t != self.t_us or self.has_command:
            if self.t0_us <= t <= self.t_us and (t - self.t0_us) % self.period_us == 0:
                c.duplicates += 1      # an exchange already answered
            else:
                c.stale += 1
            return
        if not flags & codec.LOCKSTEP_FLAG:
            c.not_lockstep += 1
            return
        t0 = time.perf_counter()
        try:
            u_c, armed = codec.rotor_commands(controls, mode, self.omega_max)
        except codec.CodecError as exc:
            c.refused += 1
            if self.first_refusal is None:
                self.first_refusal = f"t = {t} us: {exc}"
            return
        finally:
            self.time_codec_s += time.perf_counter() - t0
        if armed:
            self.u_next[:] = u_c
        else:
            self.u_next[:] = self._zero
            c.disarmed += 1
        self.has_command = True

    def _command(self, msg) -> list:
        if msg.target_system != self.vehicle_id or msg.target_component != SIM_COMPONENT:
            self.counters.ignored += 1
            return []
        self.counters.commands += 1
        if msg.command == mv.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and msg.param1 == 2.0:
            result = mv.MAV_RESULT_ACCEPTED
            self.stop_reason = SHUTDOWN
        else:
            result = mv.MAV_RESULT_UNSUPPORTED
        return [mv.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                               msg.get_srcComponent())]

    # --- physics -------------------------------------------------------------------------
    def _draw_winds(self) -> None:
        """The winds of the next step, drawn when the last one ends (so the compiled exchange
        finds them ready): the same draws in the same order as drawing them at its start."""
        if self.scenario is not None:
            self._wind.take_into(self._winds)
        elif not self._wind.constant:
            for s in range(self.n_sub):
                self._winds[s] = self._wind.sample()

    def step(self) -> None:
        """Hold the accepted command over [t_k, t_k + period] (n_sub RK4 steps), then t_(k+1)."""
        if not self.has_command:
            raise RuntimeError(f"no accepted command for t = {self.t_us} us")
        k = self._k
        t0 = time.perf_counter()
        if self.sensors is None:
            advance_into(self.x, self.u_next, self._winds, self._prof, self.p, PHYSICS_DT_US * 1e-6, self._work,
                         self._out, self._aux, self._log_x[k], self._log_u[k], self._log_w[k], self._w6)
        else:
            advance_sensed_into(self.x, self.u_next, self._winds, self._prof, self.p, PHYSICS_DT_US * 1e-6,
                                self._work, self._out, self._aux, self._log_x[k], self._log_u[k], self._log_w[k],
                                self._w6, self.t_us, PHYSICS_DT_US, self.sensors.state, self.frame)
        self.time_plant_s += time.perf_counter() - t0
        self._stepped()

    def _stepped(self) -> None:
        """The bookkeeping after the physics of an exchange: the truth log's row, the command
        held, t_(k+1), the next step's winds; the codec's messages made at once without the
        compiled codec."""
        if self._log:
            self._rows += 1
            self._k += 1
            if self._k == self._log_x.shape[0]:
                self.flush_truth()
        self.u_held, self.u_next = self.u_next, self.u_held
        self.has_command = False
        self.t_us += self.period_us
        self.counters.exchanges += 1
        self._counted = False
        self._draw_winds()
        self._msgs = None if self.compiled_codec else self._encode()

    def take_step(self, data: bytes, seq: int, sysid: int, compid: int) -> bool:
        """take_answer and step() in one compiled call for the ordinary answer, which also frames
        the datagram of t_(k+1) with sequence numbers from seq and these ids (state_datagram
        gives it, if nothing else was sent in between): True. False, with nothing done, for any
        other datagram or state of the exchange (then take_answer or parse it)."""
        if self.has_command or not self.compiled_codec:
            return False
        ints = self._ints
        ints[I_T], ints[I_SEQ], ints[I_SYSID], ints[I_COMPID] = self.t_us, seq, sysid, compid
        k = self._k
        enc = self._encoder
        t0 = time.perf_counter()
        if self.sensors is None:
            got = exchange_into(data, ints, self._w2, self.u_next, self.x, self._winds, self._prof, self.p,
                                PHYSICS_DT_US * 1e-6, self._work, self._out, self._aux, self._log_x[k], self._log_u[k],
                                self._log_w[k], self._w6, self._f32, enc.g, enc.w, enc.buf, enc.counts,
                                enc.no_frame, self.period_us)
        else:
            got = exchange_sensed_into(data, ints, self._w2, self.u_next, self.x, self._winds, self._prof, self.p,
                                       PHYSICS_DT_US * 1e-6, self._work, self._out, self._aux, self._log_x[k],
                                       self._log_u[k], self._log_w[k], self._w6, self._f32, enc.g, enc.w, enc.buf,
                                       enc.counts, self.sensors.state, self.frame, PHYSICS_DT_US, self.period_us)
        self.time_plant_s += time.perf_counter() - t0
        if got == DECLINED:
            return False
        if got != ARMED:
            self.counters.disarmed += 1
        n = int(ints[I_LENGTH])
        self._stepped()
        datagram = (enc.buf[:n].tobytes(), int(enc.counts[0]), int(enc.counts[1])) if n >= 0 else None
        self._framed = (self.t_us, seq, sysid, compid, datagram)
        return True
