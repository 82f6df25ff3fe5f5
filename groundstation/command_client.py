"""The MAVLink command protocol (COMMAND_LONG -> COMMAND_ACK), with retries.

Rules followed (mavlink.io, "Command Protocol"):

* A command is sent to the target system and component; the answer is the COMMAND_ACK from that
  component with the same ``command`` (and, in MAVLink 2, our system/component as target, or 0).
* No ACK within the per-try timeout: the command is sent again with ``confirmation``
  incremented (0 on the first transmission, 1 on the first retransmission, ...), so that the
  vehicle can tell a repeat from a new command; at most ``retries`` retransmissions, and never
  past the connection's overall timeout.
* MAV_RESULT_IN_PROGRESS: the command runs; no resend, wait for the final ACK (progress is
  reported) as long as progress keeps coming within the timeout.
* Any other result is final and reported in words (groundstation.results).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from protocol import mavlink_vamex as mv

from groundstation import modes
from groundstation.connection import Connection
from groundstation.errors import NoAnswer, Rejected
from groundstation.results import command_name, result_name, result_words

COMMAND_TIMEOUT_S = 1.0  # per transmission (MAVSDK uses 0.5 s, QGC ~1-3 s)
COMMAND_RETRIES = 4  # retransmissions after the first (5 transmissions in all)
ARM_FORCE_MAGIC = 21196.0  # param2 of COMPONENT_ARM_DISARM: override pre-arm checks (PX4/ArduPilot)
NAN = math.nan
RETRY_LATER_S = 0.5  # pause before asking again after TEMPORARILY_REJECTED (when patient)


@dataclass
class CommandAck:
    command: int
    result: int
    progress: int = 0
    result_param2: int = 0
    transmissions: int = 1

    @property
    def ok(self) -> bool:
        return self.result == mv.MAV_RESULT_ACCEPTED

    @property
    def name(self) -> str:
        return command_name(self.command)

    def describe(self) -> str:
        return f"{self.name}: {result_name(self.result)} - {result_words(self.result)}"


class CommandClient:
    def __init__(self, conn: Connection, *, timeout_s: float = COMMAND_TIMEOUT_S,
                 retries: int = COMMAND_RETRIES) -> None:
        self.conn = conn
        self.timeout_s = timeout_s
        self.retries = retries
        self.progress_out = None  # callable(ack) for IN_PROGRESS updates

    def long(self, command: int, params=(), *, check: bool = True, patience_s: float = 0.0) -> CommandAck:
        """Send COMMAND_LONG (params: up to 7 values, the rest 0) and return its final ACK.

        check=True raises Rejected when the result is not ACCEPTED; NoAnswer when no ACK came.
        patience_s > 0: a TEMPORARILY_REJECTED answer ("valid, but not now: a problem that
        waiting fixes") is followed by the same command again every RETRY_LATER_S for that long.
        """
        give_up = time.monotonic() + patience_s
        while True:
            ack = self._long_once(command, params, check=check and patience_s <= 0.0)
            if ack.result != mv.MAV_RESULT_TEMPORARILY_REJECTED or time.monotonic() + RETRY_LATER_S > give_up:
                if check and not ack.ok:
                    raise Rejected(f"vehicle {self.conn.vehicle_id} refused {ack.describe()}")
                return ack
            if self.progress_out is not None:
                self.progress_out(ack)
            self.conn.pump(RETRY_LATER_S)

    def _long_once(self, command: int, params=(), *, check: bool = True) -> CommandAck:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError("COMMAND_LONG takes at most 7 params")
        conn = self.conn
        ts, tc = conn.target
        start = time.monotonic()
        deadline = start + conn.timeout_s
        name = command_name(command)

        def is_ack(m) -> bool:
            return m.get_type() == "COMMAND_ACK" and m.command == command

        confirmation = 0
        transmissions = 0
        while True:
            now = time.monotonic()
            if confirmation > self.retries or now >= deadline:
                raise NoAnswer(
                    f"no COMMAND_ACK for {name} from vehicle {conn.vehicle_id} after {transmissions} "
                    f"transmission(s) in {now - start:.1f} s"
                )
            conn.send(mv.MAVLink_command_long_message(ts, tc, command, confirmation, *p))
            transmissions += 1
            ack = conn.wait_for(is_ack, min(self.timeout_s, max(0.0, deadline - now)))
            confirmation += 1
            if ack is None:
                continue
            while ack is not None and ack.result == mv.MAV_RESULT_IN_PROGRESS:
                if self.progress_out is not None:
                    self.progress_out(ack)
                ack = conn.wait_for(is_ack, conn.timeout_s)
                if ack is None:
                    raise NoAnswer(f"{name}: in progress, then no final COMMAND_ACK within {conn.timeout_s:g} s")
            result = CommandAck(command, ack.result, getattr(ack, "progress", 0),
                                getattr(ack, "result_param2", 0), transmissions)
            if check and not result.ok:
                raise Rejected(f"vehicle {conn.vehicle_id} refused {result.describe()}")
            return result

    # --- the commands of the CLI -----------------------------------------------------------
    def arm(self, force: bool = False, patience_s: float = 0.0) -> CommandAck:
        return self.long(mv.MAV_CMD_COMPONENT_ARM_DISARM, (1, ARM_FORCE_MAGIC if force else 0), patience_s=patience_s)

    def disarm(self, force: bool = False) -> CommandAck:
        return self.long(mv.MAV_CMD_COMPONENT_ARM_DISARM, (0, ARM_FORCE_MAGIC if force else 0))

    def mission_start(self, first_item: int = 0, last_item: int = 0) -> CommandAck:
        return self.long(mv.MAV_CMD_MISSION_START, (first_item, last_item))

    def takeoff(self, altitude_amsl_m: float) -> CommandAck:
        """NAV_TAKEOFF at the current position (lat/lon NaN), yaw unchanged (NaN), to an
        absolute altitude (param7, AMSL as PX4 reads it)."""
        return self.long(mv.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, NAN, NAN, NAN, altitude_amsl_m))

    def land(self) -> CommandAck:
        """NAV_LAND where the vehicle is (lat/lon NaN), yaw unchanged."""
        return self.long(mv.MAV_CMD_NAV_LAND, (0, 0, 0, NAN, NAN, NAN, NAN))

    def set_mode(self, name: str) -> CommandAck:
        """DO_SET_MODE with a PX4 custom mode (see groundstation.modes)."""
        _, main, sub = modes.lookup(name)
        return self.long(mv.MAV_CMD_DO_SET_MODE, (mv.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub))

    def request_message(self, msg_id: int, *, check: bool = True) -> CommandAck:
        return self.long(mv.MAV_CMD_REQUEST_MESSAGE, (msg_id,), check=check)

    def set_message_interval(self, msg_id: int, interval_s: float) -> CommandAck:
        """SET_MESSAGE_INTERVAL: interval_s > 0 a rate, 0 the default, < 0 off."""
        us = -1 if interval_s < 0 else (0 if interval_s == 0 else interval_s * 1e6)
        return self.long(mv.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, us))

    def fetch(self, msg_name: str, timeout_s: float | None = None):
        """REQUEST_MESSAGE and return the message (e.g. 'HOME_POSITION'), or None if the
        vehicle accepted but did not send it in time."""
        cls = getattr(mv, f"MAVLink_{msg_name.lower()}_message")
        self.conn.latest.pop(msg_name, None)
        got = []

        def grab(m):
            if m.get_type() == msg_name:
                got.append(m)

        self.conn.add_listener(grab)
        try:
            self.request_message(cls.id)
            if got:
                return got[-1]
            return self.conn.wait_type(msg_name, self.conn.timeout_s if timeout_s is None else timeout_s)
        finally:
            self.conn.remove_listener(grab)
