"""One step's sensor frame as MAVLink messages, and back (issue 11; docs/processes.md, "Sensor messages").

Only layout and codec, no physics:

* ``frame_to_messages(frame, wire)``: the frame of step k (protocol/sensor_frame.py) as the
  codec's messages, in the order of the closing rule: HIL_SENSOR (IMU mean and/or barometer),
  DISTANCE_SENSOR, HIL_OPTICAL_FLOW, BEACON_RANGES, ROPE_SENSOR, each only when its sensor has
  something in the frame; all stamped t_k. ``step_messages`` adds SENSOR_STEP (61003), the
  list of them, last. The simulator sends these before HIL_STATE_QUATERNION + ROPE_STATE of
  t_k, which close the step.
* ``FrameAssembler``: the receiving side. Feed it every message of the simulator link; it keeps
  the sensor messages of the step being assembled and, when the HIL_STATE_QUATERNION of that
  time arrives, returns that step's frame, if the step is complete: every message its
  SENSOR_STEP announced has arrived. Otherwise it returns None with ``status`` INCOMPLETE and
  keeps what it has, so that the simulator's re-send of the step (the same messages) completes
  it; a flight software that flies on its sensors does not answer such a copy, and a lost packet
  delays the step instead of changing it. Late messages (an older step), duplicates (a re-send,
  a duplicating link) and messages the codec refuses (CodecError: NaN, bad bits) are counted
  and never reach a frame.

What the wire cannot carry: floats are float32 (pressure in hPa), the altimeter range whole
centimetres, the flow integration time whole microseconds; F_IMU_DT is not on the wire at all
(HIL_SENSOR has no such field) and is rebuilt as the length of the step, t_k - t_(k-1), which is
the IMU mean's length whenever the control period is a whole number of IMU periods (the
simulator refuses anything else). An altimeter sample without a valid range is not sent (the
frame does not tell it from no sample).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from . import codec
from . import mavlink_vamex as mv
from . import sensor_frame as F

# the uint16 centimetre field's own range: the default when no altimeter limits are given
FIELD_MIN_DISTANCE_M, FIELD_MAX_DISTANCE_M = 0.0, 655.33


@dataclass(frozen=True)
class WireSettings:
    """What the messages announce besides the frame: DISTANCE_SENSOR's min/max distance (the
    altimeter's limits) and the 1-sigma of a reading below / from `sigma_band_m` on (covariance;
    None = unknown, 255)."""
    min_distance_m: float = FIELD_MIN_DISTANCE_M
    max_distance_m: float = FIELD_MAX_DISTANCE_M
    sigma_band_m: float = math.inf
    sigma_near_m: float | None = None
    sigma_far_m: float | None = None


DEFAULT_WIRE = WireSettings()


def _valid(frame, k: int) -> bool:
    return frame[k] == 1.0


def frame_to_messages(frame: np.ndarray, wire: WireSettings = DEFAULT_WIRE) -> list:
    """The messages of one frame, closing-rule order (module docstring). CodecError for a frame
    the messages cannot carry (a valid word set with a NaN value, out-of-range values)."""
    f = frame.tolist()
    t = int(f[F.F_TIME])
    if t != f[F.F_TIME]:
        raise codec.CodecError(f"frame time {f[F.F_TIME]!r} is not a whole number of microseconds")
    out = []
    imu, baro = _valid(f, F.F_IMU_VALID), _valid(f, F.F_BARO_VALID)
    if imu or baro:
        out.append(codec.encode_hil_sensor(
            t, f[F.F_ACC:F.F_ACC + 3] if imu else None, f[F.F_GYR:F.F_GYR + 3] if imu else None,
            f[F.F_BARO_P] if baro else None))
    if _valid(f, F.F_ALT_VALID):
        r = f[F.F_ALT_RANGE]
        sigma = wire.sigma_near_m if r < wire.sigma_band_m else wire.sigma_far_m
        out.append(codec.encode_distance_sensor(t, r, wire.min_distance_m, wire.max_distance_m, sigma_m=sigma))
    q = f[F.F_FLOW_QUALITY]
    if q == q:                                   # a camera frame closed (lost ones have quality 0)
        dt_us = round(f[F.F_FLOW_DT] * 1e6)
        flow = (f[F.F_FLOW_X], f[F.F_FLOW_Y]) if _valid(f, F.F_FLOW_VALID) else None
        out.append(codec.encode_hil_optical_flow(t, dt_us, flow, int(q) if flow else 0, f[F.F_FLOW_DIST]))
    n = int(f[F.F_BEACON_COUNT])
    if n:
        pairs = f[F.F_BEACON:F.F_BEACON + 2 * n]
        out.append(codec.encode_beacon_ranges(t, [int(i) for i in pairs[0::2]], pairs[1::2]))
    flags = int(f[F.F_ROPE_FLAGS])
    if flags:
        out.append(codec.encode_rope_sensor(t, f[F.F_ROPE_GAMMA], f[F.F_ROPE_CHI], f[F.F_ROPE_TENSION], flags))
    return out


# SENSOR_STEP.messages bit of each sensor message (SENSOR_STEP_MESSAGES of the dialect)
MESSAGE_BITS = {mv.MAVLINK_MSG_ID_HIL_SENSOR: mv.SENSOR_STEP_HIL_SENSOR,
                mv.MAVLINK_MSG_ID_DISTANCE_SENSOR: mv.SENSOR_STEP_DISTANCE_SENSOR,
                mv.MAVLINK_MSG_ID_HIL_OPTICAL_FLOW: mv.SENSOR_STEP_HIL_OPTICAL_FLOW,
                mv.MAVLINK_MSG_ID_BEACON_RANGES: mv.SENSOR_STEP_BEACON_RANGES,
                mv.MAVLINK_MSG_ID_ROPE_SENSOR: mv.SENSOR_STEP_ROPE_SENSOR}
ALL_BITS = sum(MESSAGE_BITS.values())


def sensor_step_message(t_us: int, sensed: list):
    """SENSOR_STEP of step t_us: which of the messages `sensed` (frame_to_messages) were sent."""
    mask = 0
    for m in sensed:
        mask |= MESSAGE_BITS[m.get_msgId()]
    return mv.MAVLink_sensor_step_message(t_us, mask, len(sensed))


def step_messages(frame: np.ndarray, wire: WireSettings = DEFAULT_WIRE) -> tuple[list, int]:
    """frame_to_messages(frame, wire) followed by their SENSOR_STEP: (messages, how many of them
    are sensor messages)."""
    sensed = frame_to_messages(frame, wire)
    n = len(sensed)
    sensed.append(sensor_step_message(int(frame[F.F_TIME]), sensed))
    return sensed, n


def decode_sensor_step(msg) -> tuple[int, int]:
    """(time_usec, messages) of a SENSOR_STEP; CodecError for unknown bits or a count that does
    not match them."""
    t, mask, count = int(msg.time_usec), int(msg.messages), int(msg.count)
    if mask & ~ALL_BITS:
        raise codec.CodecError(f"SENSOR_STEP.messages {mask:#x} has unknown bits")
    if count != bin(mask).count("1"):
        raise codec.CodecError(f"SENSOR_STEP.count {count} does not match messages {mask:#x}")
    return t, mask


# --- receiving side -------------------------------------------------------------------------
_HIL_SENSOR = mv.MAVLINK_MSG_ID_HIL_SENSOR
_DISTANCE = mv.MAVLINK_MSG_ID_DISTANCE_SENSOR
_FLOW = mv.MAVLINK_MSG_ID_HIL_OPTICAL_FLOW
_BEACONS = mv.MAVLINK_MSG_ID_BEACON_RANGES
_ROPE = mv.MAVLINK_MSG_ID_ROPE_SENSOR
_CLOSE = mv.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
_STEP = mv.MAVLINK_MSG_ID_SENSOR_STEP
_DECODERS = {_HIL_SENSOR: codec.decode_hil_sensor, _DISTANCE: codec.decode_distance_sensor,
             _FLOW: codec.decode_hil_optical_flow, _BEACONS: codec.decode_beacon_ranges,
             _ROPE: codec.decode_rope_sensor}

# FrameAssembler.status after a closing message (None after any other message)
CLOSED = "closed"            # a new step, complete: its frame was returned
INCOMPLETE = "incomplete"    # a new step with an announced message missing (or no announcement): wait for the re-send
REPEAT = "repeat"            # a re-sent (or duplicated) state of the step closed last, or an older one
LATE = "late"                # a late state: newer sensor messages are being assembled


@dataclass
class AssemblerCounters:
    frames: int = 0          # frames closed
    sensor_messages: int = 0  # sensor messages put into a frame
    stale: int = 0           # sensor messages of a step already closed or older than the one assembled
    duplicates: int = 0      # a second copy of a sensor message of the step (re-send), or of a closing message
    conflicts: int = 0       # a second, different message of the same type and step (the first is kept)
    incomplete: int = 0      # closing messages of a step with an announced message missing: not closed
    malformed: int = 0       # refused by the codec (NaN, bad bits, ...)
    abandoned: int = 0       # sensor messages of a step whose closing message never came
    imu_without_dt: int = 0  # an IMU mean in the first frame seen, whose interval is unknown (dropped)
    restarts: int = 0        # the simulator started again from an earlier time
    ignored: int = 0         # messages of other types

    def as_dict(self) -> dict:
        return asdict(self)


class FrameAssembler:
    """Rebuilds the sensor frames from the simulator link (module docstring).

    ``feed(msg)`` -> the frame (a new float64[N_FRAME]) when msg is the HIL_STATE_QUATERNION that
    closes a complete step, else None; after a closing message ``status`` says which it was
    (CLOSED, INCOMPLETE, REPEAT, LATE). Completeness: once the simulator has sent a SENSOR_STEP
    (``announced``), or when ``require_announcement`` is set, a step closes only with its
    SENSOR_STEP and every message it lists (a listed message the codec refused counts as arrived:
    its re-send would be refused again); before that a step closes with what has arrived (a
    simulator that does not announce). ``sensors_seen``: a sensor message or SENSOR_STEP came.

    A closing message more than ``restart_jump_us`` behind the last closed step, or at t = 0
    after it, is a restarted simulator: the assembler starts afresh (counted). ``period_us``, if
    given, is the IMU mean's length; otherwise it is the time since the previous closed step, or,
    for the first step after a restart, the last such time seen (a delayed copy of the t = 0
    state, which the fault-injection link produces, looks like a restart; without this memory the
    next step would lose its IMU mean and the estimator would start one step later than on a
    clean link).
    """

    def __init__(self, period_us: int | None = None, restart_jump_us: int = 1_000_000,
                 require_announcement: bool = False) -> None:
        if period_us is not None and not (isinstance(period_us, int) and period_us > 0):
            raise ValueError(f"period_us {period_us!r} must be a positive int")
        self.period_us = period_us
        self.restart_jump_us = restart_jump_us
        self.require_announcement = require_announcement
        self.counters = AssemblerCounters()
        self.first_error: str | None = None
        self.announced = False
        self.sensors_seen = False
        self.status: str | None = None
        self._period_seen: int | None = None   # t - last_closed of the last two closed steps (kept by reset)
        from protocol import hot_decode       # (it imports this module: not at the top)
        self._close_whole = hot_decode.close_whole_step
        self._whole_info = np.zeros(hot_decode.N_INFO, dtype=np.int64)
        # decode_whole_step's truth numbers: asked for by setting truth_geodesy to
        # hot_encode.geodesy_constants(origin) (the flight software does)
        self.truth_geodesy = np.empty(0)
        self.truth = np.empty(hot_decode.N_TRUTH)
        self.truth_ok = False
        self.reset()

    def reset(self) -> None:
        self.last_closed: int | None = None
        self._t: int | None = None          # time of the step being assembled
        self._pending: dict = {}            # msg id -> decoded message
        self._mask = 0                      # SENSOR_STEP bits of the messages in _pending
        self._refused = 0                   # bits of the step's messages the codec refused
        self._announce: int | None = None   # the step's SENSOR_STEP.messages, if it came

    def feed(self, msg):
        mid = msg.get_msgId()
        if mid == _CLOSE:
            return self._close(int(msg.time_usec))
        self.status = None
        if mid == _STEP:
            return self._announcement(msg)
        decode = _DECODERS.get(mid)
        if decode is None:
            self.counters.ignored += 1
            return None
        c = self.counters
        try:
            d = decode(msg)
        except codec.CodecError as exc:
            self._malformed(msg, exc)
            t = getattr(msg, "time_usec", None)
            if t is None:
                t = getattr(msg, "time_boot_ms", 0) * 1000
            if isinstance(t, int) and self._admit(t, count=False):
                self._refused |= MESSAGE_BITS[mid]
            return None
        self.sensors_seen = True
        if not self._admit(d["time_usec"]):
            return None
        old = self._pending.get(mid)
        if old is not None:
            if old == d:
                c.duplicates += 1
            else:
                c.conflicts += 1
            return None
        self._pending[mid] = d
        self._mask |= MESSAGE_BITS[mid]
        return None

    def decode_whole_step(self, data: bytes, sysid: int):
        """A whole step in one compiled call (protocol/hot_decode.py, issue 12): for an ordinary
        datagram of vamex-sim (its sensor messages, SENSOR_STEP, HIL_STATE_QUATERNION, ROPE_STATE,
        all of system sysid) that opens a new step, (frame, offset of HIL_STATE_QUATERNION in data,
        frames in data), with counters and state exactly as feeding its messages would leave them
        (status CLOSED). None for any other datagram, with nothing changed: feed its messages."""
        return self._close_whole(self, data, sysid)

    def _malformed(self, msg, exc) -> None:
        self.counters.malformed += 1
        if self.first_error is None:
            self.first_error = f"{msg.get_type()}: {exc}"

    def _announcement(self, msg):
        try:
            t, mask = decode_sensor_step(msg)
        except (codec.CodecError, TypeError, ValueError) as exc:
            self._malformed(msg, exc)      # the step cannot close without it: the re-send decides
            return None
        self.announced = self.sensors_seen = True
        if not self._admit(t):
            return None
        if self._announce is None:
            self._announce = mask
        elif self._announce == mask:
            self.counters.duplicates += 1
        else:
            self.counters.conflicts += 1
        return None

    def _admit(self, t: int, count: bool = True) -> bool:
        """Is a message of time t for the step being assembled (starting it if it is newer)?"""
        self._restart_if_behind(t)
        last = self.last_closed
        if (last is not None and t <= last) or (self._t is not None and t < self._t):
            if count:
                if t == last:
                    self.counters.duplicates += 1   # a re-send's copy after its step closed
                else:
                    self.counters.stale += 1
            return False
        if self._t is None or t > self._t:
            self.counters.abandoned += len(self._pending)
            self._t, self._pending, self._mask, self._refused, self._announce = t, {}, 0, 0, None
        return True

    def _restart_if_behind(self, t: int) -> None:
        """A time more than restart_jump_us behind the last closed step, or t = 0 after it: the
        simulator restarted."""
        last = self.last_closed
        if last is not None and (last - t > self.restart_jump_us or (t == 0 and last > 0)):
            self.counters.restarts += 1
            self.counters.abandoned += len(self._pending)
            self.reset()

    def _close(self, t: int):
        c = self.counters
        self._restart_if_behind(t)
        if self.last_closed is not None and t <= self.last_closed:
            c.duplicates += 1               # the re-sent state of a step already closed, or older
            self.status = REPEAT
            return None
        if self._t is not None and t < self._t:
            c.stale += 1                    # a late state: newer sensor messages are being assembled
            self.status = LATE
            return None
        here = self._t == t
        announce = self._announce if here else None
        if announce is None:
            complete = not (self.announced or self.require_announcement)
        else:
            complete = not announce & ~(self._mask | self._refused)
        if not complete:                    # keep what came: the re-send fills the rest
            c.incomplete += 1
            self.status = INCOMPLETE
            return None
        frame = F.new_frame()
        frame[F.F_TIME] = float(t)
        pending = self._pending if here else {}
        if self._t is not None and not here:
            c.abandoned += len(self._pending)
        if self.period_us is not None:
            dt_us = self.period_us
        elif self.last_closed is not None:
            dt_us = self._period_seen = t - self.last_closed
        else:
            dt_us = self._period_seen if t > 0 else None     # t = 0: no interval before the first step
        for mid, d in pending.items():
            self._fill(frame, mid, d, dt_us)
            c.sensor_messages += 1
        self.last_closed = t
        self._t, self._pending, self._mask, self._refused, self._announce = None, {}, 0, 0, None
        c.frames += 1
        self.status = CLOSED
        return frame

    def _fill(self, f: np.ndarray, mid: int, d: dict, dt_us: int | None) -> None:
        if mid == _HIL_SENSOR:
            if d["accel_body"] is not None and d["gyro_body"] is not None:
                if dt_us is None:
                    self.counters.imu_without_dt += 1
                else:
                    f[F.F_ACC:F.F_ACC + 3] = d["accel_body"]
                    f[F.F_GYR:F.F_GYR + 3] = d["gyro_body"]
                    f[F.F_IMU_VALID] = 1.0
                    f[F.F_IMU_DT] = dt_us * 1e-6
            if d["abs_pressure_pa"] is not None:
                f[F.F_BARO_VALID] = 1.0
                f[F.F_BARO_P] = d["abs_pressure_pa"]
        elif mid == _DISTANCE:
            if d["valid"]:
                f[F.F_ALT_VALID] = 1.0
                f[F.F_ALT_RANGE] = d["distance_m"]
        elif mid == _FLOW:
            f[F.F_FLOW_DT] = d["integration_time_us"] * 1e-6
            f[F.F_FLOW_QUALITY] = float(d["quality"])
            f[F.F_FLOW_DIST] = np.nan if d["distance_m"] is None else d["distance_m"]
            if d["flow_xy"] is not None:
                f[F.F_FLOW_VALID] = 1.0
                f[F.F_FLOW_X], f[F.F_FLOW_Y] = d["flow_xy"]
        elif mid == _BEACONS:
            ids, ranges = d["ids"], d["ranges_m"]
            f[F.F_BEACON_COUNT] = float(len(ids))
            for i, (bid, r) in enumerate(zip(ids, ranges)):
                f[F.F_BEACON + 2 * i] = float(bid)
                f[F.F_BEACON + 2 * i + 1] = np.nan if r is None else r
        elif mid == _ROPE:
            f[F.F_ROPE_FLAGS] = float(d["flags"])
            if d["gamma"] is not None:
                f[F.F_ROPE_GAMMA], f[F.F_ROPE_CHI] = d["gamma"], d["chi"]
            if d["tension"] is not None:
                f[F.F_ROPE_TENSION] = d["tension"]
