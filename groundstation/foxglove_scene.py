"""A flight as Foxglove shows it: the vehicle's MAVLink messages -> Foxglove messages (pure: no I/O).

One implementation for the file and the live view (groundstation/foxglove_out.py): `FlightScene.feed(msg)`
takes one message of the vehicle and returns what it adds, as (topic, log_time_ns, message)
with a foxglove.messages object (protobuf, Foxglove's well-known schemas) or a dict (JSON).
docs/groundstation.md, "Foxglove", says how the frames map and what each topic holds.

Frames (Foxglove's 3D panel is right-handed with z up; ours are NED and FRD):

    world    Foxglove's fixed frame: x east, y north, z up (ENU), origin at the take-off point
    ned      our I-frame (x north, y east, z down): world -> ned rotates by 180 deg about
             (1, 1, 0)/sqrt(2), the quaternion (w, x, y, z) = (0, 1/sqrt 2, 1/sqrt 2, 0)
    vehicle  at the vehicle's position r^R, axes parallel to ned (LOCAL_POSITION_NED)
    body     our B-frame (x forward, y right, z down): vehicle -> body is the attitude q (B -> I),
             from ATTITUDE's roll, pitch, yaw (ZYX, protocol.rotation.quat_from_euler)

Topics:

    /tf              FrameTransform world->ned, ned->vehicle, vehicle->body (at each LOCAL_POSITION_NED)
    /scene           SceneUpdate: the hexrotor (a cube and six rotor discs, in body), the balloon
                     (a sphere of the balloon's volume, centred on the rope's end r^RQ, in
                     vehicle) and the rope (a line from r^R to it), at each ROPE_STATE
    /setpoint        PoseInFrame in ned: POSITION_TARGET_LOCAL_NED's position (the reference r_r)
    /rope            JSON: gamma_deg, chi_deg (eq. 15, body frame, as ROPE_STATE), tension_n, length_m
    /tracking_error  JSON: e_n_m, e_e_m, e_d_m, norm_m = r_c - r^R of the same time_boot_ms (as the plot)
    /rotors          JSON: fraction[6] = sqrt(actuator[i]) = omega_c / omega_max of ACTUATOR_OUTPUT_STATUS,
                     and rpm[6] = rpm_max fraction once rpm_max is known (HIL_ACTUATOR_SCALE: the
                     log's last one for a file, as the plot takes it; live from the first one on)

Time: every message's log time and timestamp is the vehicle's own clock of the MAVLink message
(time_boot_ms / time_usec: simulated time in lockstep), in ns since the Unix epoch as Foxglove
counts it, so a flight plays at simulated speed from 1970-01-01 00:00:00. A clock that goes back
(a new simulator run) continues from the last time instead, so log times never decrease.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from foxglove import messages as fm

from protocol.rotation import quat_from_euler
from protocol.tomlfile import read_toml

from groundstation.errors import BadFile

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_VEHICLE = ROOT / "vehicles" / "vamex_hexrotor.toml"
INPUT_TYPES = ("LOCAL_POSITION_NED", "ATTITUDE", "POSITION_TARGET_LOCAL_NED", "ROPE_STATE",
               "ACTUATOR_OUTPUT_STATUS", "HIL_ACTUATOR_SCALE")
TOPIC_TF, TOPIC_SCENE, TOPIC_SETPOINT = "/tf", "/scene", "/setpoint"
TOPIC_ROPE, TOPIC_ERROR, TOPIC_ROTORS = "/rope", "/tracking_error", "/rotors"
FRAME_WORLD, FRAME_NED, FRAME_VEHICLE, FRAME_BODY = "world", "ned", "vehicle", "body"
_S = math.sqrt(0.5)
Q_WORLD_NED = (0.0, _S, _S, 0.0)      # (w, x, y, z): NED -> ENU, v_world = R v_ned
N_ROTORS = 6
_NUM = {"type": "number"}
# JSON schemas of the plot topics (Foxglove's Plot panel reads their fields by path, e.g. /rope.gamma_deg)
JSON_SCHEMAS = {     # topic -> (schema name, JSON schema)
    TOPIC_ROPE: ("vamex.Rope", {"type": "object", "properties": {
        k: _NUM for k in ("gamma_deg", "chi_deg", "tension_n", "length_m")}}),
    TOPIC_ERROR: ("vamex.TrackingError", {"type": "object", "properties": {
        k: _NUM for k in ("e_n_m", "e_e_m", "e_d_m", "norm_m")}}),
    TOPIC_ROTORS: ("vamex.Rotors", {"type": "object", "properties": {
        "rpm": {"type": "array", "items": _NUM}, "fraction": {"type": "array", "items": _NUM}}}),
}


@dataclass(frozen=True)
class Geometry:
    """What the 3D scene draws to size, from the vehicle file (the tlog does not carry it)."""
    balloon_diameter_m: float
    arm_length_m: float
    rotor_azimuth_deg: tuple
    blade_radius_m: float
    source: str


def load_geometry(path: str | Path = DEFAULT_VEHICLE) -> Geometry:
    """The balloon's diameter (a sphere of [balloon] volume_m3), arm length, rotor azimuths and
    blade radius of a vehicle file (vehicles/vamex_hexrotor.toml by default)."""
    t = read_toml(path, BadFile)
    try:
        vol = float(t["balloon"]["volume_m3"])
        mc = t["multicopter"]
        arm = float(mc["arm_length_m"])
        az = tuple(float(a) for a in mc["rotor_azimuth_deg"])
        blade = float(t["propulsion"]["blade_radius_m"])
    except (KeyError, TypeError, ValueError) as exc:
        raise BadFile(f"{path}: not a vehicle file: {exc!r} missing or not a number") from None
    if not (vol > 0 and arm > 0 and blade > 0 and len(az) == N_ROTORS and math.isfinite(vol + arm + blade)):
        raise BadFile(f"{path}: balloon volume, arm length and blade radius must be positive, 6 rotor azimuths")
    return Geometry((6.0 * vol / math.pi) ** (1.0 / 3.0), arm, az, blade, str(path))


def _json_number(v) -> float | None:
    """A float for a JSON message; None (null) for NaN/inf, which JSON cannot carry."""
    v = float(v)
    return v if math.isfinite(v) else None


def timestamp(t_ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def _v3(x, y, z) -> fm.Vector3:
    return fm.Vector3(x=float(x), y=float(y), z=float(z))


def _quat(w, x, y, z) -> fm.Quaternion:
    return fm.Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def _pose(x, y, z, q=(1.0, 0.0, 0.0, 0.0)) -> fm.Pose:
    return fm.Pose(position=_v3(x, y, z), orientation=_quat(*q))


def _color(r, g, b, a=1.0) -> fm.Color:
    return fm.Color(r=r, g=g, b=b, a=a)


def transform(t_ns: int, parent: str, child: str, xyz, q) -> fm.FrameTransform:
    return fm.FrameTransform(timestamp=timestamp(t_ns), parent_frame_id=parent, child_frame_id=child,
                             translation=_v3(*xyz), rotation=_quat(*q))


RESTART_US = 1_000_000     # a vehicle clock this much behind the last one is a new run


class Timeline:
    """Vehicle clock [us] -> log time [ns], never decreasing: after the clock goes back by more
    than RESTART_US (a new simulator run) it goes on from the last time; a message a little older
    than the last (another stream's clock, rounded to ms) is logged at the last time."""

    def __init__(self) -> None:
        self.offset_us = 0
        self.last_us: int | None = None      # the latest vehicle time seen
        self.last_ns = 0

    def __call__(self, t_us: int) -> int:
        t_us = int(t_us)
        if self.last_us is not None and t_us < self.last_us - RESTART_US:
            self.offset_us += self.last_us - t_us       # continue where the last run ended
            self.last_us = t_us
        elif self.last_us is None or t_us > self.last_us:
            self.last_us = t_us
        self.last_ns = max(self.last_ns, (t_us + self.offset_us) * 1000)
        return self.last_ns


class FlightScene:
    def __init__(self, geometry: Geometry, rpm_max: float | None = None) -> None:
        self.geo = geometry
        self.clock = Timeline()
        self.attitude = None            # (time_boot_ms, quaternion) of the last ATTITUDE
        self.position = None            # (time_boot_ms, (x, y, z)) of the last LOCAL_POSITION_NED
        self.rpm_max = rpm_max
        self._hexrotor = self._hexrotor_primitives()

    def _hexrotor_primitives(self) -> dict:
        g = self.geo
        grey, dark = _color(0.55, 0.57, 0.6), _color(0.15, 0.15, 0.18, 0.8)
        hub = fm.CubePrimitive(pose=_pose(0, 0, 0), size=_v3(0.25, 0.25, 0.08), color=grey)
        arms, discs = [], []
        for az in g.rotor_azimuth_deg:
            a = math.radians(az)        # azimuth from x_B towards y_B
            x, y = g.arm_length_m * math.cos(a), g.arm_length_m * math.sin(a)
            arms.append(fm.CubePrimitive(pose=_pose(x / 2, y / 2, 0, quat_from_euler(0.0, 0.0, a)),
                                         size=_v3(g.arm_length_m, 0.03, 0.03), color=grey))
            discs.append(fm.CylinderPrimitive(pose=_pose(x, y, -0.05), size=_v3(2 * g.blade_radius_m,
                                              2 * g.blade_radius_m, 0.01), bottom_scale=1.0, top_scale=1.0,
                                              color=dark))
        return {"cubes": [hub] + arms, "cylinders": discs}

    def feed(self, m) -> list:
        """What one message of the vehicle adds: [(topic, log_time_ns, message)]."""
        typ = m.get_type()
        handler = getattr(self, "_on_" + typ.lower(), None) if typ in INPUT_TYPES else None
        return handler(m) if handler is not None else []

    def _on_attitude(self, m) -> list:
        self.attitude = (m.time_boot_ms, quat_from_euler(m.roll, m.pitch, m.yaw))
        return []

    def _on_hil_actuator_scale(self, m) -> list:
        if math.isfinite(m.rpm_max) and m.rpm_max > 0.0:
            self.rpm_max = float(m.rpm_max)
        return []

    def _on_local_position_ned(self, m) -> list:
        t = self.clock(m.time_boot_ms * 1000)
        r = (m.x, m.y, m.z)
        self.position = (m.time_boot_ms, r)
        out = [(TOPIC_TF, t, transform(t, FRAME_WORLD, FRAME_NED, (0, 0, 0), Q_WORLD_NED)),
               (TOPIC_TF, t, transform(t, FRAME_NED, FRAME_VEHICLE, r, (1, 0, 0, 0)))]
        if self.attitude is not None:
            out.append((TOPIC_TF, t, transform(t, FRAME_VEHICLE, FRAME_BODY, (0, 0, 0), self.attitude[1])))
        return out

    def _on_position_target_local_ned(self, m) -> list:
        if not all(math.isfinite(v) for v in (m.x, m.y, m.z)):
            return []               # a velocity-only setpoint has no position to show
        t = self.clock(m.time_boot_ms * 1000)
        out = [(TOPIC_SETPOINT, t, fm.PoseInFrame(timestamp=timestamp(t), frame_id=FRAME_NED,
                                                  pose=_pose(m.x, m.y, m.z)))]
        if self.position is not None and self.position[0] == m.time_boot_ms:
            r = self.position[1]
            e = (m.x - r[0], m.y - r[1], m.z - r[2])
            n = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
            out.append((TOPIC_ERROR, t, {"e_n_m": _json_number(e[0]), "e_e_m": _json_number(e[1]),
                                         "e_d_m": _json_number(e[2]), "norm_m": _json_number(n)}))
        return out

    def _on_rope_state(self, m) -> list:
        t = self.clock(m.time_usec)
        ts = timestamp(t)
        d = self.geo.balloon_diameter_m
        rel = (m.x, m.y, m.z)
        entities = [
            fm.SceneEntity(timestamp=ts, frame_id=FRAME_BODY, id="hexrotor", frame_locked=True, **self._hexrotor),
            fm.SceneEntity(timestamp=ts, frame_id=FRAME_VEHICLE, id="balloon", frame_locked=True,
                           spheres=[fm.SpherePrimitive(pose=_pose(*rel), size=_v3(d, d, d),
                                                       color=_color(0.95, 0.75, 0.2, 0.6))]),
            fm.SceneEntity(timestamp=ts, frame_id=FRAME_VEHICLE, id="rope", frame_locked=True,
                           lines=[fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(0, 0, 0),
                                                   thickness=2.0, scale_invariant=True,
                                                   points=[fm.Point3(x=0.0, y=0.0, z=0.0),
                                                           fm.Point3(x=float(m.x), y=float(m.y), z=float(m.z))],
                                                   color=_color(0.9, 0.9, 0.9))]),
        ]
        return [(TOPIC_SCENE, t, fm.SceneUpdate(entities=entities)),
                (TOPIC_ROPE, t, {"gamma_deg": _json_number(math.degrees(m.gamma)),
                                 "chi_deg": _json_number(math.degrees(m.chi)),
                                 "tension_n": _json_number(m.tension), "length_m": _json_number(m.length)})]

    def _on_actuator_output_status(self, m) -> list:
        t = self.clock(m.time_usec)
        frac = [math.sqrt(min(max(float(c), 0.0), 1.0)) if math.isfinite(c) else None for c in m.actuator[:N_ROTORS]]
        msg = {"fraction": frac}
        if self.rpm_max is not None:
            msg["rpm"] = [None if f is None else self.rpm_max * f for f in frac]
        return [(TOPIC_ROTORS, t, msg)]
