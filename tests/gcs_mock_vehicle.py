"""A scripted PX4-like autopilot stand-in: try the ground station without simulator or flight
software, and test it (also with faults injected) against a peer that follows the protocols.

    python tests/gcs_mock_vehicle.py --connect udpin:127.0.0.1:14550 --vehicle 1 --speed 20

It is NOT the flight software: a point that moves along the mission at the mission's speeds (no
dynamics), with a balloon drawn behind it. What it does follow strictly is the MAVLink side, as
the real flight software does:

* HEARTBEAT at 1 Hz (MAV_TYPE_HEXAROTOR, MAV_AUTOPILOT_PX4, PX4 custom modes), system id =
  vehicle id, component 1; telemetry: SYS_STATUS, ATTITUDE, LOCAL_POSITION_NED,
  GLOBAL_POSITION_INT, POSITION_TARGET_LOCAL_NED, EXTENDED_SYS_STATE, ROPE_STATE, MISSION_CURRENT,
  MISSION_ITEM_REACHED, ACTUATOR_OUTPUT_STATUS, STATUSTEXT; time_boot_ms is simulated time, which
  runs ``speed`` times faster than the wall clock.
* COMMAND_LONG -> COMMAND_ACK: ARM_DISARM, MISSION_START, NAV_TAKEOFF (param7 AMSL), NAV_LAND,
  NAV_LOITER_UNLIM, DO_SET_MODE, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE (AUTOPILOT_VERSION,
  HOME_POSITION); anything else MAV_RESULT_UNSUPPORTED.
* mission protocol server (upload with re-requests after 250 ms, download, clear; a new mission
  replaces the old one only when complete); parameter server (list/read/set, byte-wise encoding).

Faults (``Faults``) make it drop messages, refuse, answer late or in the legacy way, for tests.
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from protocol import mavlink_vamex as mv
from protocol.links import Link, open_link
from protocol.missions import (
    COMMAND_NAMES,
    FRAME_NAMES,
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    SPEED_TYPE_CLIMB,
    SPEED_TYPE_DESCENT,
    Home,
    Mission,
    MissionItem,
    ned_to_geodetic,
    to_local,
)

from groundstation import modes
from groundstation.mission_client import item_from_float, item_to_float_message

AUTOPILOT_COMPONENT = 1
CAPABILITIES = (mv.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mv.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mv.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mv.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mv.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
ITEM_TIMEOUT_S = 0.25  # vehicle side: re-request an item after this long
ITEM_RETRIES = 5
TAKEOFF_DEFAULT_M = 2.5  # MIS_TAKEOFF_ALT when NAV_TAKEOFF gives no altitude
OMEGA_HOVER_NORM = (5600.0 / 6000.0) ** 2  # hover rotor command, omega^2 / omega_max^2
BALLOON_ABOVE_M = 5.35

DEFAULT_PARAMS = (  # name, value, MAV_PARAM_TYPE, allowed range
    ("AUG_MODE", 0, mv.MAV_PARAM_TYPE_INT32, (0, 2)),
    ("MIS_TAKEOFF_ALT", 2.5, mv.MAV_PARAM_TYPE_REAL32, (0.0, 100.0)),
    ("MPC_KV_X", 0.5, mv.MAV_PARAM_TYPE_REAL32, (0.0, 10.0)),
    ("MPC_KV_Y", 0.5, mv.MAV_PARAM_TYPE_REAL32, (0.0, 10.0)),
    ("MPC_KV_Z", 0.8, mv.MAV_PARAM_TYPE_REAL32, (0.0, 10.0)),
    ("MPC_XY_CRUISE", 3.0, mv.MAV_PARAM_TYPE_REAL32, (0.0, 10.0)),
    ("NAV_ACC_RAD", 0.3, mv.MAV_PARAM_TYPE_REAL32, (0.0, 10.0)),
    ("SYS_AUTOSTART", 4001, mv.MAV_PARAM_TYPE_INT32, (0, 99999)),
)


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(v)))[0]


def _bytewise(value, ptype: int) -> float:
    if ptype == mv.MAV_PARAM_TYPE_REAL32:
        return _f32(value)
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def _unbytewise(wire: float, ptype: int):
    if ptype == mv.MAV_PARAM_TYPE_REAL32:
        return _f32(wire)
    return struct.unpack("<i", struct.pack("<f", wire))[0]


@dataclass
class Faults:
    """What the stand-in does wrong on purpose."""

    drop_in: dict = field(default_factory=dict)  # message type -> how many of the first to ignore
    drop_out: dict = field(default_factory=dict)  # message type -> how many of the first not to send
    command_results: dict = field(default_factory=dict)  # command id -> MAV_RESULT to answer
    in_progress: set = field(default_factory=set)  # commands answered IN_PROGRESS first
    upload_result: int | None = None  # MAV_MISSION_RESULT for the final ACK of an upload
    max_items: int | None = None  # more -> MAV_MISSION_NO_SPACE at MISSION_COUNT
    legacy_requests: bool = False  # ask for items with MISSION_REQUEST (float items)
    param_reject: set = field(default_factory=set)  # names whose PARAM_SET keeps the old value
    no_heartbeat: bool = False
    rerequest_s: float | None = ITEM_TIMEOUT_S  # vehicle re-requests a missing item after this (None: never)


class _Upload:
    def __init__(self, count: int, peer: tuple[int, int]) -> None:
        self.count = count
        self.items: list[MissionItem] = []
        self.peer = peer
        self.last_request = 0.0
        self.retries = 0


class MockVehicle:
    def __init__(self, url: str | None = None, vehicle_id: int = 1, *, speed: float = 20.0,
                 faults: Faults | None = None, home: Home | None = None, link: Link | None = None,
                 telemetry_hz: float = 10.0) -> None:
        self.vehicle_id = vehicle_id
        self.link = link or open_link(url, source_system=vehicle_id, source_component=AUTOPILOT_COMPONENT)
        self.speed = float(speed)
        self.faults = faults or Faults()
        self.home = home or Home()
        self.telemetry_period = 1.0 / telemetry_hz
        # state
        self.t_us = 0
        self.armed = False
        self.main_mode, self.sub_mode = modes.MAIN_AUTO, modes.SUB_AUTO_LOITER
        self.landed = True
        self.pos = np.array([0.0, 0.0, -0.2])
        self.vel = np.zeros(3)
        self.target = self.pos.copy()
        self.mission: Mission | None = None
        self.current = 0
        self.mission_state = mv.MISSION_STATE_NO_MISSION
        self.params = {name: [value, ptype, rng] for name, value, ptype, rng in DEFAULT_PARAMS}
        self._param_names = sorted(self.params)
        self._upload: _Upload | None = None
        self._phase = None  # mission item being flown: (seq, kind, t_hold_end_us or None)
        self._speeds = {"h": 3.0, "climb": 1.0, "descent": 1.0}
        self._takeoff_alt = TAKEOFF_DEFAULT_M
        # records for tests
        self.received: list = []  # every message received (after drop_in)
        self.commands: list[tuple[int, int]] = []  # (command, confirmation) as received
        self.reached: list[int] = []
        self._drop_in = dict(self.faults.drop_in)
        self._drop_out = dict(self.faults.drop_out)
        self._next_hb = 0.0
        self._gcs_seen: dict = {}
        self._next_tel = 0.0
        self._next_slow = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_wall = None

    # --- running -----------------------------------------------------------------------------
    def start(self) -> "MockVehicle":
        self._thread = threading.Thread(target=self.run, name=f"mock-vehicle-{self.vehicle_id}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self.link.close()

    def __enter__(self) -> "MockVehicle":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def run(self, duration_s: float | None = None) -> None:
        end = None if duration_s is None else time.monotonic() + duration_s
        self._last_wall = time.monotonic()
        while not self._stop.is_set() and (end is None or time.monotonic() < end):
            for m in self.link.recv(0.005):
                self._handle(m)
            now = time.monotonic()
            dt_wall = now - self._last_wall
            self._last_wall = now
            steps = max(1, int(round(dt_wall * self.speed / 0.01)))
            dt_us = int(round(dt_wall * self.speed * 1e6 / steps))
            for _ in range(steps):
                self._step(dt_us)
            self._upload_timeouts(now)
            self._telemetry(now)

    # --- sending -----------------------------------------------------------------------------
    def send(self, *msgs) -> None:
        keep = []
        for m in msgs:
            typ = m.get_type()
            if self._drop_out.get(typ, 0) > 0:
                self._drop_out[typ] -= 1
                continue
            keep.append(m)
        if keep:
            self.link.send_messages(keep)

    def statustext(self, text: str, severity: int = mv.MAV_SEVERITY_INFO) -> None:
        self.send(mv.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0))

    @property
    def time_boot_ms(self) -> int:
        return (self.t_us // 1000) & 0xFFFFFFFF

    def heartbeat_msg(self):
        base = mv.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mv.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        if self.main_mode == modes.MAIN_AUTO:
            base |= mv.MAV_MODE_FLAG_AUTO_ENABLED | mv.MAV_MODE_FLAG_STABILIZE_ENABLED | mv.MAV_MODE_FLAG_GUIDED_ENABLED
        state = mv.MAV_STATE_ACTIVE if self.armed else mv.MAV_STATE_STANDBY
        return mv.MAVLink_heartbeat_message(mv.MAV_TYPE_HEXAROTOR, mv.MAV_AUTOPILOT_PX4, base,
                                            modes.custom_mode(self.main_mode, self.sub_mode), state, 3)

    def _telemetry(self, now: float) -> None:
        if now >= self._next_hb:
            self._next_hb = now + 1.0
            if not self.faults.no_heartbeat:
                self.send(self.heartbeat_msg())
        if now >= self._next_tel:
            self._next_tel = now + self.telemetry_period
            self.send(*self._fast_messages())
        if now >= self._next_slow:
            self._next_slow = now + 0.5
            self.send(*self._slow_messages())

    def _fast_messages(self) -> list:
        t = self.time_boot_ms
        n, e, d = self.pos
        vn, ve, vd = self.vel
        lat, lon, alt = ned_to_geodetic(n, e, d, self.home)
        tilt_n, tilt_e = 0.05 * ve, -0.05 * vn
        msgs = [
            mv.MAVLink_attitude_message(t, tilt_n, tilt_e, 0.0, 0.0, 0.0, 0.0),
            mv.MAVLink_local_position_ned_message(t, n, e, d, vn, ve, vd),
            mv.MAVLink_global_position_int_message(t, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                   int(round(alt * 1000)), int(round(-d * 1000)),
                                                   int(round(vn * 100)), int(round(ve * 100)),
                                                   int(round(vd * 100)), 0),
            mv.MAVLink_position_target_local_ned_message(t, mv.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                         *self.target, 0, 0, 0, 0, 0, 0, 0, 0),
        ]
        # the balloon trails the vehicle a little (a drawing, not physics)
        x, y, z = -0.3 * vn, -0.3 * ve, -BALLOON_ABOVE_M
        length = math.sqrt(x * x + y * y + z * z)
        gamma = math.atan2(-z, math.hypot(x, y))
        chi = math.atan2(y, x)
        msgs.append(mv.MAVLink_rope_state_message(self.t_us, x, y, z, -0.3 * vn, -0.3 * ve, 0.0, length,
                                                  0.17, gamma, chi))
        w = (OMEGA_HOVER_NORM if not self.landed else 0.05) if self.armed else 0.0
        actuators = [w] * 6 + [0.0] * 26
        msgs.append(mv.MAVLink_actuator_output_status_message(self.t_us, 0x3F, actuators))
        return msgs

    def _slow_messages(self) -> list:
        landed = mv.MAV_LANDED_STATE_ON_GROUND if self.landed else mv.MAV_LANDED_STATE_IN_AIR
        total = len(self.mission.items) if self.mission else 0
        in_mission = self.main_mode == modes.MAIN_AUTO and self.sub_mode == modes.SUB_AUTO_MISSION
        return [
            mv.MAVLink_sys_status_message(0, 0, 0, 250, 12000, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0, 0),
            mv.MAVLink_extended_sys_state_message(mv.MAV_VTOL_STATE_UNDEFINED, landed),
            mv.MAVLink_mission_current_message(self.current, total, self.mission_state, 1 if in_mission else 2),
        ]

    def _home_position(self):
        h = self.home
        return mv.MAVLink_home_position_message(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)),
                                                int(round(h.alt_m * 1000)), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0,
                                                self.t_us)

    # --- receiving ---------------------------------------------------------------------------
    def _handle(self, m) -> None:
        typ = m.get_type()
        if self._drop_in.get(typ, 0) > 0:
            self._drop_in[typ] -= 1
            return
        ts = getattr(m, "target_system", None)
        if ts is not None and ts not in (0, self.vehicle_id):
            return
        tc = getattr(m, "target_component", None)
        if tc is not None and tc not in (0, AUTOPILOT_COMPONENT):
            return
        self.received.append(m)
        handler = getattr(self, f"_on_{typ.lower()}", None)
        if handler is not None:
            handler(m)

    def _peer(self, m) -> tuple[int, int]:
        return m.get_srcSystem(), m.get_srcComponent()

    def _on_heartbeat(self, m) -> None:
        # a ground station heard for the first time gets our heartbeat at once instead of within
        # the next second (a vehicle may send HEARTBEAT whenever it likes): quick discovery
        # (new: not heard for 1.5 s, or a sequence number starting again at 0, i.e. a new process)
        peer = self._peer(m)
        now = time.monotonic()
        fresh = peer not in self._gcs_seen or now - self._gcs_seen[peer] > 1.5 or m.get_seq() == 0
        if m.type == mv.MAV_TYPE_GCS and fresh and not self.faults.no_heartbeat:
            self.send(self.heartbeat_msg())
        self._gcs_seen[peer] = now

    # commands
    def _on_command_long(self, m) -> None:
        self.commands.append((m.command, m.confirmation))
        result = self.faults.command_results.get(m.command)
        if result is None:
            result = self._execute(m)
        ps, pc = self._peer(m)
        if m.command in self.faults.in_progress:
            self.send(mv.MAVLink_command_ack_message(m.command, mv.MAV_RESULT_IN_PROGRESS, 50, 0, ps, pc))
        self.send(mv.MAVLink_command_ack_message(m.command, result, 100 if result == 0 else 0, 0, ps, pc))
        if result == mv.MAV_RESULT_ACCEPTED and m.command == mv.MAV_CMD_REQUEST_MESSAGE:
            self._send_requested(int(m.param1))

    def _execute(self, m) -> int:
        c = m.command
        if c == mv.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 1.0:
                if not self.armed:
                    self.armed = True
                    self.statustext("Armed by external command")
                return mv.MAV_RESULT_ACCEPTED
            if m.param1 == 0.0:
                if not self.landed and m.param2 != 21196.0:
                    return mv.MAV_RESULT_DENIED
                self._disarm("Disarmed by external command")
                return mv.MAV_RESULT_ACCEPTED
            return mv.MAV_RESULT_DENIED
        if c == mv.MAV_CMD_MISSION_START:
            if self.mission is None:
                self.statustext("Mission start denied: no mission", mv.MAV_SEVERITY_WARNING)
                return mv.MAV_RESULT_DENIED
            first = int(m.param1)
            if not 0 <= first < len(self.mission.items):
                first = 0
            self._start_mission(first)
            return mv.MAV_RESULT_ACCEPTED
        if c == mv.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return mv.MAV_RESULT_TEMPORARILY_REJECTED
            alt = m.param7 - self.home.alt_m if math.isfinite(m.param7) else self.params["MIS_TAKEOFF_ALT"][0]
            if not 0.0 < alt <= 100.0:
                return mv.MAV_RESULT_DENIED
            self._takeoff_alt = alt
            self.main_mode, self.sub_mode = modes.MAIN_AUTO, modes.SUB_AUTO_TAKEOFF
            self.target = np.array([self.pos[0], self.pos[1], -alt])
            return mv.MAV_RESULT_ACCEPTED
        if c == mv.MAV_CMD_NAV_LAND:
            if self.landed or not self.armed:
                return mv.MAV_RESULT_TEMPORARILY_REJECTED  # nothing to land
            self.main_mode, self.sub_mode = modes.MAIN_AUTO, modes.SUB_AUTO_LAND
            return mv.MAV_RESULT_ACCEPTED
        if c == mv.MAV_CMD_NAV_LOITER_UNLIM:
            self._hold()
            return mv.MAV_RESULT_ACCEPTED
        if c == mv.MAV_CMD_DO_SET_MODE:
            if not int(m.param1) & mv.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mv.MAV_RESULT_DENIED
            main, sub = int(m.param2), int(m.param3)
            if main != modes.MAIN_AUTO or sub not in (modes.SUB_AUTO_LOITER, modes.SUB_AUTO_MISSION,
                                                      modes.SUB_AUTO_LAND, modes.SUB_AUTO_READY):
                return mv.MAV_RESULT_DENIED  # manual modes need a pilot; not in this stand-in
            if sub == modes.SUB_AUTO_MISSION:
                if self.mission is None:
                    return mv.MAV_RESULT_DENIED
                self._start_mission(self.current if self.mission_state != mv.MISSION_STATE_COMPLETE else 0)
            elif sub == modes.SUB_AUTO_LOITER:
                self._hold()
            else:
                self.main_mode, self.sub_mode = main, sub
            return mv.MAV_RESULT_ACCEPTED
        if c == mv.MAV_CMD_SET_MESSAGE_INTERVAL:
            return mv.MAV_RESULT_ACCEPTED
        if c == mv.MAV_CMD_REQUEST_MESSAGE:
            return mv.MAV_RESULT_ACCEPTED if int(m.param1) in (148, 242, 0, 245) else mv.MAV_RESULT_DENIED
        return mv.MAV_RESULT_UNSUPPORTED

    def _send_requested(self, msg_id: int) -> None:
        if msg_id == 148:
            self.send(mv.MAVLink_autopilot_version_message(CAPABILITIES, 0x010E0000, 0, 0, 0, [0] * 8, [0] * 8,
                                                           [0] * 8, 0, 0, 0, [0] * 18))
        elif msg_id == 242:
            self.send(self._home_position())
        elif msg_id == 0:
            self.send(self.heartbeat_msg())
        elif msg_id == 245:
            self.send(self._slow_messages()[1])

    # parameters
    def _param_value(self, name: str):
        value, ptype, _ = self.params[name]
        return mv.MAVLink_param_value_message(name.encode(), _bytewise(value, ptype), ptype,
                                              len(self._param_names), self._param_names.index(name))

    def _on_param_request_list(self, m) -> None:
        self.send(*[self._param_value(n) for n in self._param_names])

    def _on_param_request_read(self, m) -> None:
        if m.param_index >= 0:
            if m.param_index < len(self._param_names):
                self.send(self._param_value(self._param_names[m.param_index]))
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
        name = name.split("\x00", 1)[0]
        if name in self.params:
            self.send(self._param_value(name))
        # unknown names: no answer (PX4 does the same)

    def _on_param_set(self, m) -> None:
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
        name = name.split("\x00", 1)[0]
        if name not in self.params:
            return
        entry = self.params[name]
        value = _unbytewise(m.param_value, entry[1])
        lo, hi = entry[2]
        if name not in self.faults.param_reject and lo <= value <= hi and m.param_type == entry[1]:
            entry[0] = value
        self.send(self._param_value(name))

    # mission protocol
    def _on_mission_count(self, m) -> None:
        if getattr(m, "mission_type", 0) != 0:
            return
        peer = self._peer(m)
        if self.faults.max_items is not None and m.count > self.faults.max_items:
            self._mission_ack(peer, mv.MAV_MISSION_NO_SPACE)
            return
        if m.count == 0:
            self._set_mission(None)
            self._mission_ack(peer, mv.MAV_MISSION_ACCEPTED)
            return
        self._upload = _Upload(m.count, peer)
        self._request_item(0)

    def _request_item(self, seq: int) -> None:
        up = self._upload
        ps, pc = up.peer
        if self.faults.legacy_requests:
            self.send(mv.MAVLink_mission_request_message(ps, pc, seq, 0))
        else:
            self.send(mv.MAVLink_mission_request_int_message(ps, pc, seq, 0))
        up.last_request = time.monotonic()

    def _upload_timeouts(self, now: float) -> None:
        up = self._upload
        if up is None or self.faults.rerequest_s is None or now - up.last_request < self.faults.rerequest_s:
            return
        if up.retries >= ITEM_RETRIES:
            self._upload = None
            self.statustext("Mission upload timed out, aborted", mv.MAV_SEVERITY_WARNING)
            return
        up.retries += 1
        self._request_item(len(up.items))

    def _on_mission_item_int(self, m) -> None:
        self._receive_item(m, MissionItem.from_mavlink(m))

    def _on_mission_item(self, m) -> None:
        self._receive_item(m, item_from_float(m))

    def _receive_item(self, m, item: MissionItem) -> None:
        up = self._upload
        if up is None or getattr(m, "mission_type", 0) != 0:
            return
        expected = len(up.items)
        if item.seq != expected:
            # a duplicate of one we have (our request for the next was lost: ask again, as PX4
            # does), or one out of order (ask for the one missing)
            self._request_item(expected)
            return
        if item.command not in COMMAND_NAMES:
            self._upload = None
            self._mission_ack(up.peer, mv.MAV_MISSION_UNSUPPORTED)
            return
        if item.frame not in FRAME_NAMES:
            self._upload = None
            self._mission_ack(up.peer, mv.MAV_MISSION_UNSUPPORTED_FRAME)
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request_item(len(up.items))
            return
        self._upload = None
        if self.faults.upload_result not in (None, mv.MAV_MISSION_ACCEPTED):
            self._mission_ack(up.peer, self.faults.upload_result)
            return
        self._set_mission(Mission(items=tuple(up.items), home=self.home))
        self._mission_ack(up.peer, mv.MAV_MISSION_ACCEPTED)

    def _on_mission_request_list(self, m) -> None:
        if getattr(m, "mission_type", 0) != 0:
            return
        ps, pc = self._peer(m)
        n = len(self.mission.items) if self.mission else 0
        self.send(mv.MAVLink_mission_count_message(ps, pc, n, 0))

    def _on_mission_request_int(self, m) -> None:
        self._serve_item(m, integer=True)

    def _on_mission_request(self, m) -> None:
        self._serve_item(m, integer=False)

    def _serve_item(self, m, integer: bool) -> None:
        if getattr(m, "mission_type", 0) != 0:
            return
        ps, pc = self._peer(m)
        if self.mission is None or not 0 <= m.seq < len(self.mission.items):
            self._mission_ack((ps, pc), mv.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = self.mission.items[m.seq]
        if integer:
            self.send(mv.MAVLink_mission_item_int_message(ps, pc, **item.to_mavlink_fields()))
        else:
            self.send(item_to_float_message(item, ps, pc))

    def _on_mission_clear_all(self, m) -> None:
        if getattr(m, "mission_type", 0) != 0:
            return
        self._set_mission(None)
        self._mission_ack(self._peer(m), mv.MAV_MISSION_ACCEPTED)

    def _mission_ack(self, peer, result: int) -> None:
        self.send(mv.MAVLink_mission_ack_message(peer[0], peer[1], result, 0))

    def _set_mission(self, mission: Mission | None) -> None:
        self.mission = mission
        self.current = 0
        self._phase = None
        self.mission_state = mv.MISSION_STATE_NOT_STARTED if mission else mv.MISSION_STATE_NO_MISSION
        if self.sub_mode == modes.SUB_AUTO_MISSION:
            self._hold()

    # --- flying ------------------------------------------------------------------------------
    def _disarm(self, why: str) -> None:
        if self.armed:
            self.armed = False
            self.statustext(why)
        self.vel[:] = 0.0

    def _hold(self) -> None:
        self.main_mode, self.sub_mode = modes.MAIN_AUTO, modes.SUB_AUTO_LOITER
        self.target = self.pos.copy()
        if self.mission_state == mv.MISSION_STATE_ACTIVE:
            self.mission_state = mv.MISSION_STATE_PAUSED

    def _start_mission(self, first: int) -> None:
        self.main_mode, self.sub_mode = modes.MAIN_AUTO, modes.SUB_AUTO_MISSION
        self.current = first
        self._phase = None
        self._local = to_local(self.mission)
        self.mission_state = mv.MISSION_STATE_ACTIVE

    def _move_towards(self, target: np.ndarray, dt: float) -> bool:
        """Straight line at the leg speeds; True when there."""
        delta = target - self.pos
        dh = math.hypot(delta[0], delta[1])
        dv = abs(delta[2])
        if dh < 1e-3 and dv < 1e-3:
            self.pos = target.copy()
            self.vel[:] = 0.0
            return True
        vz_lim = self._speeds["climb"] if delta[2] < 0 else self._speeds["descent"]
        t_need = max(dh / self._speeds["h"], dv / vz_lim)
        if t_need <= dt:
            self.vel = delta / max(dt, 1e-9)
            self.pos = target.copy()
            return True
        self.vel = delta / t_need
        self.pos = self.pos + self.vel * dt
        return False

    def _step(self, dt_us: int) -> None:
        self.t_us += dt_us
        dt = dt_us * 1e-6
        if not self.armed:
            self.vel[:] = 0.0
            return
        sub = self.sub_mode if self.main_mode == modes.MAIN_AUTO else None
        if sub == modes.SUB_AUTO_MISSION and self.mission is not None and self.mission_state == mv.MISSION_STATE_ACTIVE:
            self._fly_mission(dt)
        elif sub == modes.SUB_AUTO_TAKEOFF:
            self.landed = False
            if self._move_towards(self.target, dt):
                self._hold()
        elif sub == modes.SUB_AUTO_LAND:
            self._land(dt, None)
        else:
            if not self.landed:
                self._move_towards(self.target, dt)
            else:
                self.vel[:] = 0.0

    def _land(self, dt: float, seq: int | None) -> bool:
        ground = np.array([self.pos[0], self.pos[1], -0.2])
        self.target = ground
        if self._move_towards(ground, dt):
            self.landed = True
            self._disarm("Landing detected, disarmed")
            self.main_mode, self.sub_mode = modes.MAIN_AUTO, modes.SUB_AUTO_LOITER
            return True
        return False

    def _reached(self, seq: int) -> None:
        self.reached.append(seq)
        self.send(mv.MAVLink_mission_item_reached_message(seq))

    def _fly_mission(self, dt: float) -> None:
        items = self._local
        while True:
            if self.current >= len(items):
                self.mission_state = mv.MISSION_STATE_COMPLETE
                self.statustext("Mission finished, loitering")
                self._hold()
                self.mission_state = mv.MISSION_STATE_COMPLETE
                return
            it = items[self.current]
            if it.command == MAV_CMD_DO_CHANGE_SPEED:
                if it.speed > 0:
                    key = {SPEED_TYPE_CLIMB: "climb", SPEED_TYPE_DESCENT: "descent"}.get(it.speed_type, "h")
                    self._speeds[key] = it.speed
                self.current += 1
                continue
            break
        if self._phase is None or self._phase[0] != self.current:
            pos = np.array([v if math.isfinite(v) else self.pos[k] for k, v in enumerate(it.position)])
            self._phase = [self.current, "go", pos, None]
        seq, stage, target, hold_end = self._phase
        self.target = target
        if it.command == MAV_CMD_NAV_LAND:
            self.landed = False if self.pos[2] < -0.25 else self.landed
            if stage == "go":
                above = np.array([target[0], target[1], self.pos[2]])
                if self._move_towards(above, dt):
                    self._phase[1] = "down"
                return
            if self._land(dt, seq):
                self._reached(seq)
                self.current += 1
                self.mission_state = mv.MISSION_STATE_COMPLETE
            return
        if stage == "go":
            if it.command == MAV_CMD_NAV_TAKEOFF:
                self.landed = False
            if self._move_towards(target, dt):
                self.landed = False if target[2] < -0.25 else self.landed
                self._reached(seq)
                if it.command == MAV_CMD_NAV_LOITER_UNLIM or not it.autocontinue:
                    self._phase[1] = "stay"
                    return
                self._phase[1] = "hold"
                self._phase[3] = self.t_us + int(round(it.hold_s * 1e6))
            elif self.pos[2] < -0.25:
                self.landed = False
            return
        if stage == "hold":
            self.vel[:] = 0.0
            if self.t_us >= hold_end:
                self.current += 1
                self._phase = None
            return
        self.vel[:] = 0.0  # stay (loiter unlimited / no autocontinue)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python tests/gcs_mock_vehicle.py", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", default=None, help="link URL of the vehicle side (default zenoh/vamex/N?role=fsw-gcs)")
    ap.add_argument("--vehicle", type=int, default=1)
    ap.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many wall seconds")
    ap.add_argument("--reject-arm", action="store_true", help="answer ARM_DISARM with MAV_RESULT_DENIED")
    ap.add_argument("--upload-result", default=None, help="MAV_MISSION_RESULT name for every upload's final ACK")
    ap.add_argument("--legacy-requests", action="store_true", help="request items with MISSION_REQUEST")
    ap.add_argument("--drop", action="append", default=[], metavar="TYPE:N",
                    help="ignore the first N incoming messages of TYPE (repeatable)")
    args = ap.parse_args(argv)
    faults = Faults(legacy_requests=args.legacy_requests)
    if args.reject_arm:
        faults.command_results[mv.MAV_CMD_COMPONENT_ARM_DISARM] = mv.MAV_RESULT_DENIED
    if args.upload_result:
        faults.upload_result = getattr(mv, "MAV_MISSION_" + args.upload_result.upper().replace("MAV_MISSION_", ""))
    for spec in args.drop:
        typ, _, n = spec.partition(":")
        faults.drop_in[typ.upper()] = int(n or 1)
    url = args.connect or f"zenoh/vamex/{args.vehicle}?role=fsw-gcs"
    if url.startswith("zenoh/") and "role=" not in url:
        url += ("&" if "?" in url else "?") + "role=fsw-gcs"
    vehicle = MockVehicle(url, args.vehicle, speed=args.speed, faults=faults)
    print(f"mock vehicle {args.vehicle} on {url} (speed x{args.speed:g})", file=sys.stderr, flush=True)
    try:
        vehicle.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        vehicle.link.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
