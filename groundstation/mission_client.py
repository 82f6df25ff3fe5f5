"""The MAVLink mission protocol, ground-station side: upload, download, clear.

Follows mavlink.io "Mission Protocol" (the sequences QGroundControl and MAVSDK use):

upload    GCS MISSION_COUNT -> vehicle MISSION_REQUEST_INT(seq) -> GCS MISSION_ITEM_INT(seq) ...
          -> vehicle MISSION_ACK. The vehicle drives: it may ask for any seq again (a lost item)
          and we answer each request. A legacy MISSION_REQUEST is answered with MISSION_ITEM
          (float), as QGC does.
download  GCS MISSION_REQUEST_LIST -> vehicle MISSION_COUNT -> GCS MISSION_REQUEST_INT(seq) ->
          vehicle MISSION_ITEM_INT(seq) ... -> GCS MISSION_ACK(ACCEPTED).
clear     GCS MISSION_CLEAR_ALL -> vehicle MISSION_ACK.

Timeouts and retries are the spec's recommendation: 1500 ms default, 250 ms while waiting for a
mission item, 5 resends of the last message before giving up. Giving up in the middle sends
MISSION_ACK(MAV_MISSION_OPERATION_CANCELLED) so that the vehicle ends the transaction too; by the
protocol the vehicle then keeps the mission it had (an upload replaces the mission only when the
vehicle has every item and sends ACCEPTED), so nothing is half-uploaded. Results are reported in
words (MAV_MISSION_RESULT). Only mission_type MISSION (0) is handled.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Callable, Sequence

from protocol import mavlink_vamex as mv
from protocol.missions import GLOBAL_FRAMES, MissionItem

from groundstation.connection import Connection
from groundstation.errors import NoAnswer, Rejected
from groundstation.results import mission_result_name, mission_result_words

MISSION_TIMEOUT_S = 1.5  # TIMEOUT_DEFAULT
MISSION_ITEM_TIMEOUT_S = 0.25  # timeout while receiving mission items
MISSION_RETRIES = 5  # resends of the last message
MISSION_TYPE = mv.MAV_MISSION_TYPE_MISSION


def plan_equal(a, b) -> bool:
    """Two item lists describe the same mission. ``current`` is left out: a vehicle marks its
    current item in what it sends back (PX4 does), which says nothing about the plan."""
    a, b = list(a), list(b)
    return len(a) == len(b) and all(replace(x, current=0) == replace(y, current=0) for x, y in zip(a, b))


def first_difference(a, b) -> int | None:
    a, b = list(a), list(b)
    for i, (x, y) in enumerate(zip(a, b)):
        if replace(x, current=0) != replace(y, current=0):
            return i
    return None if len(a) == len(b) else min(len(a), len(b))


def item_from_float(msg) -> MissionItem:
    """MissionItem from a legacy MISSION_ITEM (x, y float: degrees or metres)."""
    scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1e4
    return MissionItem(seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command), current=int(msg.current),
                       autocontinue=int(msg.autocontinue), param1=msg.param1, param2=msg.param2,
                       param3=msg.param3, param4=msg.param4, x=int(round(msg.x * scale)),
                       y=int(round(msg.y * scale)), z=msg.z, mission_type=int(getattr(msg, "mission_type", 0)))


def item_to_float_message(item: MissionItem, ts: int, tc: int):
    scale = 1e7 if item.frame in GLOBAL_FRAMES else 1e4
    return mv.MAVLink_mission_item_message(ts, tc, item.seq, item.frame, item.command, item.current,
                                           item.autocontinue, item.param1, item.param2, item.param3,
                                           item.param4, item.x / scale, item.y / scale, item.z, item.mission_type)


def item_to_message(item: MissionItem, ts: int, tc: int):
    return mv.MAVLink_mission_item_int_message(ts, tc, **item.to_mavlink_fields())


class MissionClient:
    def __init__(self, conn: Connection, *, timeout_s: float = MISSION_TIMEOUT_S,
                 item_timeout_s: float = MISSION_ITEM_TIMEOUT_S, retries: int = MISSION_RETRIES,
                 progress: Callable[[int, int], None] | None = None) -> None:
        self.conn = conn
        self.timeout_s = timeout_s
        self.item_timeout_s = item_timeout_s
        self.retries = retries
        self.progress = progress  # progress(done, total)
        self.resends = 0  # retransmissions made by the last operation (for tests and logs)

    # --- helpers -----------------------------------------------------------------------------
    def _wait(self, types: set[str], timeout_s: float):
        def pred(m) -> bool:
            return m.get_type() in types and getattr(m, "mission_type", MISSION_TYPE) == MISSION_TYPE

        return self.conn.wait_for(pred, min(timeout_s, self.conn.timeout_s))

    def _cancel(self) -> None:
        ts, tc = self.conn.target
        self.conn.send(mv.MAVLink_mission_ack_message(ts, tc, mv.MAV_MISSION_OPERATION_CANCELLED, MISSION_TYPE))

    def _rejected(self, what: str, ack, where: str = "") -> Rejected:
        return Rejected(f"vehicle {self.conn.vehicle_id} rejected the mission {what}{where}: "
                        f"{mission_result_name(ack.type)} - {mission_result_words(ack.type)}")

    # --- upload ------------------------------------------------------------------------------
    def upload(self, items: Sequence[MissionItem]) -> int:
        """Upload items (seq 0..n-1); returns the number of resends that were needed."""
        items = list(items)
        n = len(items)
        if n == 0:
            raise ValueError("refusing to upload an empty mission (use clear)")
        for i, it in enumerate(items):
            if it.seq != i:
                raise ValueError(f"item {i} has seq {it.seq}")
        conn = self.conn
        ts, tc = conn.target
        self.resends = 0
        count_msg = mv.MAVLink_mission_count_message(ts, tc, n, MISSION_TYPE)
        conn.send(count_msg)
        last = count_msg
        retries_left = self.retries
        highest_sent = -1
        while True:
            m = self._wait({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"}, self.timeout_s)
            if m is None:
                if retries_left == 0:
                    self._cancel()
                    what = "MISSION_COUNT" if last is count_msg else f"item {last.seq}"
                    raise NoAnswer(f"mission upload to vehicle {conn.vehicle_id} timed out: no answer to "
                                   f"{what} after {self.retries} resends ({highest_sent + 1} of {n} items sent)")
                retries_left -= 1
                self.resends += 1
                conn.send(last)
                continue
            if m.get_type() == "MISSION_ACK":
                if m.type == mv.MAV_MISSION_ACCEPTED:
                    if highest_sent == n - 1:
                        return self.resends
                    if last is count_msg and highest_sent < 0 and self.resends == 0:
                        continue  # a stale ACK of an earlier transaction: not an answer to this COUNT
                    raise Rejected(f"vehicle {conn.vehicle_id} acknowledged the upload after only "
                                   f"{highest_sent + 1} of {n} items")
                where = f" at item {highest_sent}" if highest_sent >= 0 else ""
                raise self._rejected("upload", m, where)
            seq = m.seq
            if not 0 <= seq < n:
                self._cancel()
                raise Rejected(f"vehicle {conn.vehicle_id} requested item {seq} of a {n}-item mission")
            item = items[seq]
            msg = item_to_message(item, ts, tc) if m.get_type() == "MISSION_REQUEST_INT" else \
                item_to_float_message(item, ts, tc)
            conn.send(msg)
            last = msg
            retries_left = self.retries
            if seq > highest_sent:
                highest_sent = seq
                if self.progress:
                    self.progress(seq + 1, n)

    # --- download ----------------------------------------------------------------------------
    def download(self) -> list[MissionItem]:
        conn = self.conn
        ts, tc = conn.target
        self.resends = 0
        req = mv.MAVLink_mission_request_list_message(ts, tc, MISSION_TYPE)
        conn.send(req)
        count = None
        for attempt in range(self.retries + 1):
            m = self._wait({"MISSION_COUNT", "MISSION_ACK"}, self.timeout_s)
            if m is not None:
                if m.get_type() == "MISSION_ACK":
                    raise self._rejected("download", m)
                count = m.count
                break
            if attempt < self.retries:
                self.resends += 1
                conn.send(req)
        if count is None:
            raise NoAnswer(f"mission download from vehicle {conn.vehicle_id} timed out: no MISSION_COUNT "
                           f"after {self.retries} resends of MISSION_REQUEST_LIST")
        items: list[MissionItem] = []
        for seq in range(count):
            req = mv.MAVLink_mission_request_int_message(ts, tc, seq, MISSION_TYPE)
            item = None
            for attempt in range(self.retries + 1):
                conn.send(req)
                deadline = time.monotonic() + min(self.item_timeout_s, conn.timeout_s)
                while item is None:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        break
                    m = self._wait({"MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"}, remaining)
                    if m is None:
                        break
                    if m.get_type() == "MISSION_ACK":
                        raise self._rejected("download", m, f" at item {seq}")
                    if m.seq == seq:
                        item = MissionItem.from_mavlink(m) if m.get_type() == "MISSION_ITEM_INT" else item_from_float(m)
                if item is not None:
                    break
                if attempt < self.retries:
                    self.resends += 1
            if item is None:
                self._cancel()
                raise NoAnswer(f"mission download from vehicle {conn.vehicle_id} timed out at item {seq} of "
                               f"{count} after {self.retries} resends")
            items.append(item)
            if self.progress:
                self.progress(seq + 1, count)
        conn.send(mv.MAVLink_mission_ack_message(ts, tc, mv.MAV_MISSION_ACCEPTED, MISSION_TYPE))
        return items

    # --- clear -------------------------------------------------------------------------------
    def clear(self) -> None:
        conn = self.conn
        ts, tc = conn.target
        self.resends = 0
        msg = mv.MAVLink_mission_clear_all_message(ts, tc, MISSION_TYPE)
        for attempt in range(self.retries + 1):
            conn.send(msg)
            ack = self._wait({"MISSION_ACK"}, self.timeout_s)
            if ack is not None:
                if ack.type != mv.MAV_MISSION_ACCEPTED:
                    raise self._rejected("clear", ack)
                return
            if attempt < self.retries:
                self.resends += 1
        raise NoAnswer(f"mission clear on vehicle {conn.vehicle_id} timed out: no MISSION_ACK after "
                       f"{self.retries} resends of MISSION_CLEAR_ALL")
