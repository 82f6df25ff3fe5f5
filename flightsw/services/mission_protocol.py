"""MAVLink mission protocol, vehicle side (pure: messages and a clock value in, messages out).

    mp = MissionProtocol(store, home)          # store: the Autopilot (mission, upload_allowed, set_mission)
    out = mp.handle(msg, peer, now_s)          # -> [(peer, message)]
    out = mp.tick(now_s)                       # re-requests and give-ups of an upload
    mp.events                                  # (MAV_SEVERITY, text) for STATUSTEXT

`peer` is whatever the caller uses to answer a ground station (e.g. (link, sysid, compid)); the
replies are addressed to (peer's sysid, compid) taken from the message header.

Upload (as the MAVLink mission protocol and PX4): MISSION_COUNT -> MISSION_REQUEST_INT seq 0,
1, ... -> MISSION_ITEM_INT each -> MISSION_ACK. Each item is checked on arrival with
protocol.missions.check_item (the same checks as a mission file); the complete list once more
with validate_mission; only then is the new mission swapped in. On any failure the old mission
stays and the ground station gets a MISSION_ACK with the reason:

    unsupported command            MAV_MISSION_UNSUPPORTED
    unsupported frame              MAV_MISSION_UNSUPPORTED_FRAME (also a NAV item in MISSION frame)
    param N missing/NaN/inf/out of range  MAV_MISSION_INVALID_PARAMn (1..4, 5 = x, 6 = y, 7 = z:
                                   altitude outside the vehicle's range, take-off altitude <= 0;
                                   point too far from home or lat/lon out of range -> 5/x)
    other item faults              MAV_MISSION_INVALID
    too many items                 MAV_MISSION_NO_SPACE
    flying the mission             MAV_MISSION_DENIED (upload refused, at MISSION_COUNT and
                                   again when the last item arrives: the flown mission is
                                   never swapped underneath the vehicle; hold or land first)
    another GCS uploading          MAV_MISSION_DENIED to the second one
    no item for TIMEOUT_S          re-request the expected seq, up to RETRIES times, then
                                   MAV_MISSION_OPERATION_CANCELLED
    GCS sends MISSION_ACK          upload cancelled
An item out of sequence (a duplicate or one ahead) is ignored and the expected seq requested
again; more than RETRIES of them in a row (or mixed with timeouts) end the upload with
MAV_MISSION_INVALID_SEQUENCE, so that a ground station sending only wrong items cannot hold it. The legacy MISSION_ITEM (float x/y) is accepted in an upload like MISSION_ITEM_INT
(documented choice; PX4 refuses it): its float32 degrees resolve 2^-18 deg here (up to 0.2 m),
which is why MISSION_ITEM_INT is what we request and advertise (MISSION_INT). A lost final ACK is sent again when the ground station
repeats the last item. MISSION_COUNT 0 clears the mission.

Home row (ArduPilot's item 0, protocol/missions.py `is_home_row`): an upload whose item 0 is a
home row (what MAVProxy's `wp load` sends from a QGC WPL 110 file) is accepted with that row
checked as a home position only; it is kept and sent back as item 0 on download (so that `wp
list`/`wp save` give the file again), but not flown and it does not move the vehicle's home (the
take-off point). MISSION_CURRENT, MISSION_ITEM_REACHED and MISSION_SET_CURRENT keep the upload's
numbering (1..N then). A STATUSTEXT says so. docs/missions.md, "The home row".

Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT seq -> MISSION_ITEM_INT
(MISSION_REQUEST -> legacy MISSION_ITEM); a seq outside the mission -> MISSION_ACK
MAV_MISSION_INVALID_SEQUENCE; the ground station's MISSION_ACK ends it (stateless on our side).
MISSION_CLEAR_ALL -> MISSION_ACK (DENIED while flying the mission).

Fence and rally (mission_type 1, 2): this vehicle has none. As PX4 builds without them: an
upload of 0 items and MISSION_CLEAR_ALL are accepted, a download answers count 0, an upload
of items is refused with MAV_MISSION_UNSUPPORTED. mission_type ALL (255) is accepted only by
MISSION_CLEAR_ALL.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from typing import Any

from protocol import mavlink_vamex as mav
from protocol.missions import (COMMAND_NAMES, DEFAULT_LIMITS, FRAME_NAMES, GLOBAL_FRAMES,
                               MAV_FRAME_MISSION, Home, MissionFileError, MissionItem,
                               ValidationLimits, check_home_row, check_item, is_home_row,
                               mission_from_items)

TIMEOUT_S = 1.5          # PX4's mission item re-request timeout (order of)
RETRIES = 5              # re-requests before giving up
MAX_ITEMS = 1000

TYPE_MISSION = mav.MAV_MISSION_TYPE_MISSION
TYPE_FENCE = mav.MAV_MISSION_TYPE_FENCE
TYPE_RALLY = mav.MAV_MISSION_TYPE_RALLY
TYPE_ALL = mav.MAV_MISSION_TYPE_ALL

R = mav  # MAV_MISSION_RESULT codes
SEV_WARNING = mav.MAV_SEVERITY_WARNING
SEV_INFO = mav.MAV_SEVERITY_INFO

_INVALID_PARAM = {1: R.MAV_MISSION_INVALID_PARAM1, 2: R.MAV_MISSION_INVALID_PARAM2,
                  3: R.MAV_MISSION_INVALID_PARAM3, 4: R.MAV_MISSION_INVALID_PARAM4,
                  5: R.MAV_MISSION_INVALID_PARAM5_X, 6: R.MAV_MISSION_INVALID_PARAM6_Y,
                  7: R.MAV_MISSION_INVALID_PARAM7}
_PARAM_RE = re.compile(r"param (\d)")


def result_name(code: int) -> str:
    e = mav.enums["MAV_MISSION_RESULT"].get(code)
    return e.name if e is not None else str(code)


def classify_item_fault(item: MissionItem, fault: str) -> int:
    """MAV_MISSION_RESULT for a check_item fault message."""
    if item.command not in COMMAND_NAMES:
        return R.MAV_MISSION_UNSUPPORTED
    if item.frame not in FRAME_NAMES or (item.is_nav and item.frame == MAV_FRAME_MISSION):
        return R.MAV_MISSION_UNSUPPORTED_FRAME
    m = _PARAM_RE.search(fault)
    if m is not None:
        return _INVALID_PARAM.get(int(m.group(1)), R.MAV_MISSION_INVALID)
    if "altitude" in fault:
        return R.MAV_MISSION_INVALID_PARAM7
    if "latitude/longitude" in fault or "from home" in fault:
        return R.MAV_MISSION_INVALID_PARAM5_X
    return R.MAV_MISSION_INVALID


def item_from_message(msg) -> MissionItem:
    """MissionItem from MISSION_ITEM_INT or the legacy MISSION_ITEM (float x/y: degrees in the
    global frames, metres in the local ones). Raises ValueError/TypeError."""
    if msg.get_type() == "MISSION_ITEM_INT":
        return MissionItem.from_mavlink(msg)
    x, y = float(msg.x), float(msg.y)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError("param 5/6 (x/y) is not finite")
    return MissionItem.from_params7(int(msg.seq), int(msg.frame), int(msg.command),
                                    (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z),
                                    current=int(msg.current), autocontinue=int(msg.autocontinue),
                                    mission_type=int(getattr(msg, "mission_type", 0)))


@dataclass
class _Upload:
    peer: Any
    sysid: int
    compid: int
    count: int
    items: list = field(default_factory=list)
    deadline: float = 0.0
    tries: int = 0


class MissionProtocol:
    def __init__(self, store, home: Home | None = None, limits: ValidationLimits = DEFAULT_LIMITS,
                 timeout_s: float = TIMEOUT_S, retries: int = RETRIES, max_items: int = MAX_ITEMS):
        self.store = store
        self.home = home or Home()
        self.limits = limits
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.max_items = int(max_items)
        self.upload: _Upload | None = None
        self._done: tuple | None = None     # (peer, sysid, compid, count, time): last accepted upload
        self.events: list[tuple[int, str]] = []
        self.ignored = 0                    # messages ignored (out of sequence, no transfer, ...)

    # --- helpers --------------------------------------------------------------------------
    def _ack(self, peer, sysid, compid, code, mission_type=TYPE_MISSION):
        return (peer, mav.MAVLink_mission_ack_message(sysid, compid, code, mission_type))

    def _request(self, up: _Upload, now: float):
        up.deadline = now + self.timeout_s
        return (up.peer, mav.MAVLink_mission_request_int_message(up.sysid, up.compid, len(up.items), TYPE_MISSION))

    def _fail(self, code: int, text: str) -> list:
        up = self.upload
        self.upload = None
        self.events.append((SEV_WARNING, f"mission upload failed: {text}"[:150]))
        return [self._ack(up.peer, up.sysid, up.compid, code)]

    def _items(self) -> tuple:
        m = self.store.mission
        return m.items if m is not None else ()

    # --- entry points -----------------------------------------------------------------------
    def handle(self, msg, peer, now: float) -> list:
        t = msg.get_type()
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        mtype = int(getattr(msg, "mission_type", TYPE_MISSION))
        if t == "MISSION_COUNT":
            return self._on_count(msg, peer, sysid, compid, mtype, now)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(msg, peer, sysid, compid, mtype, now)
        if t == "MISSION_REQUEST_LIST":
            n = len(self._items()) if mtype == TYPE_MISSION else 0
            if mtype not in (TYPE_MISSION, TYPE_FENCE, TYPE_RALLY):
                return [self._ack(peer, sysid, compid, R.MAV_MISSION_UNSUPPORTED, mtype)]
            return [(peer, mav.MAVLink_mission_count_message(sysid, compid, n, mtype))]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._on_request(msg, peer, sysid, compid, mtype, t == "MISSION_REQUEST_INT")
        if t == "MISSION_CLEAR_ALL":
            return self._on_clear(peer, sysid, compid, mtype)
        if t == "MISSION_ACK":
            up = self.upload
            if up is not None and up.sysid == sysid and up.compid == compid and mtype == TYPE_MISSION:
                self.upload = None
                self.events.append((SEV_WARNING, f"mission upload cancelled by the GCS ({result_name(msg.type)})"))
            return []                       # end of a download: nothing to do
        return []

    def tick(self, now: float) -> list:
        up = self.upload
        if up is None or now < up.deadline:
            return []
        up.tries += 1
        if up.tries > self.retries:
            return self._fail(R.MAV_MISSION_OPERATION_CANCELLED,
                              f"no item {len(up.items)} after {self.retries} requests")
        return [self._request(up, now)]

    # --- upload -----------------------------------------------------------------------------
    def _on_count(self, msg, peer, sysid, compid, mtype, now):
        count = int(msg.count)
        if mtype in (TYPE_FENCE, TYPE_RALLY):
            code = R.MAV_MISSION_ACCEPTED if count == 0 else R.MAV_MISSION_UNSUPPORTED
            if code != R.MAV_MISSION_ACCEPTED:
                self.events.append((SEV_WARNING, "no geofence/rally support: upload refused"))
            return [self._ack(peer, sysid, compid, code, mtype)]
        if mtype != TYPE_MISSION:
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_UNSUPPORTED, mtype)]
        up = self.upload
        if up is not None and (up.sysid, up.compid, up.peer) != (sysid, compid, peer):
            self.events.append((SEV_WARNING, "mission upload refused: another upload in progress"))
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_DENIED)]
        self.upload = None                  # the same GCS starting again: restart
        ok, why = self.store.upload_allowed()
        if not ok:
            self.events.append((SEV_WARNING, f"mission upload refused: {why}"))
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_DENIED)]
        if count == 0:
            ok, why = self.store.set_mission(None)
            code = R.MAV_MISSION_ACCEPTED if ok else R.MAV_MISSION_DENIED
            return [self._ack(peer, sysid, compid, code)]
        if count > self.max_items:
            self.events.append((SEV_WARNING, f"mission upload refused: {count} items, at most {self.max_items}"))
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_NO_SPACE)]
        self.upload = _Upload(peer, sysid, compid, count)
        self._done = None
        return [self._request(self.upload, now)]

    def _on_item(self, msg, peer, sysid, compid, mtype, now):
        up = self.upload
        seq = int(msg.seq)
        if up is None or (up.sysid, up.compid, up.peer) != (sysid, compid, peer):
            d = self._done
            if (up is None and d is not None and d[:3] == (peer, sysid, compid) and seq == d[3] - 1
                    and now - d[4] < 10.0):
                return [self._ack(peer, sysid, compid, R.MAV_MISSION_ACCEPTED)]   # our ACK was lost
            self.ignored += 1
            return []
        expected = len(up.items)
        if mtype != TYPE_MISSION or seq != expected:
            self.ignored += 1
            up.tries += 1               # counted like a timeout: a GCS sending only wrong items
            if up.tries > self.retries:  # must not hold the upload (and other GCSs) forever
                return self._fail(R.MAV_MISSION_INVALID_SEQUENCE,
                                  f"item {seq} out of sequence, {expected} expected, {up.tries} times")
            return [self._request(up, now)]
        try:
            item = item_from_message(msg)
        except (ValueError, TypeError) as e:
            return self._fail(R.MAV_MISSION_INVALID_PARAM5_X if "x" in str(e) else R.MAV_MISSION_ERROR,
                              f"item {seq}: {e}")
        try:
            if is_home_row(item):          # ArduPilot's item 0: a position, not a waypoint
                check_home_row(item)
            else:
                check_item(item, self.home, self.limits)
        except ValueError as e:
            code = classify_item_fault(item, str(e))
            return self._fail(code, f"item {seq}: {e} ({result_name(code)})")
        up.items.append(replace(item, current=0))    # 'current' is a GCS hint, not stored
        up.tries = 0
        if len(up.items) < up.count:
            return [self._request(up, now)]
        self.upload = None
        try:
            mission = mission_from_items(up.items, self.home, self.limits, source="upload")
        except MissionFileError as e:
            code = R.MAV_MISSION_INVALID_SEQUENCE if "seq" in e.fault else (
                classify_item_fault(up.items[e.item], e.fault) if e.item is not None else R.MAV_MISSION_INVALID)
            self.events.append((SEV_WARNING, f"mission upload failed: {e.fault}"[:150]))
            return [self._ack(peer, sysid, compid, code)]
        ok, why = self.store.set_mission(mission)
        if not ok:
            self.events.append((SEV_WARNING, f"mission upload refused: {why}"))
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_DENIED)]
        self._done = (peer, sysid, compid, up.count, now)
        if mission.home_row:
            self.events.append((SEV_INFO, f"mission: item 0 is a home row (not flown), flying items "
                                          f"1..{len(mission.items) - 1}"))
        return [self._ack(peer, sysid, compid, R.MAV_MISSION_ACCEPTED)]

    # --- download / clear -------------------------------------------------------------------
    def _on_request(self, msg, peer, sysid, compid, mtype, as_int):
        items = self._items() if mtype == TYPE_MISSION else ()
        seq = int(msg.seq)
        if not 0 <= seq < len(items):
            self.events.append((SEV_WARNING, f"mission request: no item {seq} (have {len(items)})"))
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_INVALID_SEQUENCE, mtype)]
        it = items[seq]
        current = 1 if seq == self.store.mission_current else 0
        if as_int:
            m = mav.MAVLink_mission_item_int_message(sysid, compid, it.seq, it.frame, it.command, current,
                                                     it.autocontinue, it.param1, it.param2, it.param3,
                                                     it.param4, it.x, it.y, it.z, it.mission_type)
        else:
            scale = 1e7 if it.frame in GLOBAL_FRAMES else 1e4
            m = mav.MAVLink_mission_item_message(sysid, compid, it.seq, it.frame, it.command, current,
                                                 it.autocontinue, it.param1, it.param2, it.param3,
                                                 it.param4, it.x / scale, it.y / scale, it.z, it.mission_type)
        return [(peer, m)]

    def _on_clear(self, peer, sysid, compid, mtype):
        if mtype in (TYPE_FENCE, TYPE_RALLY):
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_ACCEPTED, mtype)]
        if mtype not in (TYPE_MISSION, TYPE_ALL):
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_UNSUPPORTED, mtype)]
        up = self.upload
        if up is not None and (up.sysid, up.compid, up.peer) != (sysid, compid, peer):
            self.events.append((SEV_WARNING, "mission clear refused: an upload is in progress"))
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_DENIED, mtype)]
        ok, why = self.store.set_mission(None)
        if not ok:
            self.events.append((SEV_WARNING, f"mission clear refused: {why}"))
            return [self._ack(peer, sysid, compid, R.MAV_MISSION_DENIED, mtype)]
        self.upload = None
        return [self._ack(peer, sysid, compid, R.MAV_MISSION_ACCEPTED, mtype)]

