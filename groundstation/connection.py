"""The ground station's end of a link: heartbeat, vehicle discovery, message waiting, tlog.

    conn = Connection("udpin:0.0.0.0:14550", vehicle_id=1, timeout_s=5, tlog_path="run.tlog")
    hb = conn.wait_vehicle()              # VehicleNotFound after timeout_s without its heartbeat
    conn.send(msg)                        # framed as system 255, component 190 (a GCS, like QGC)
    ack = conn.wait_for(lambda m: m.get_type() == "COMMAND_ACK", 1.5)
    conn.close()

Like QGroundControl and MAVProxy, the connection sends a GCS HEARTBEAT (MAV_TYPE_GCS,
MAV_AUTOPILOT_INVALID) once a second while it is used, from the first moment: a UDP autopilot
learns where the ground station is from it, and a PX4-like autopilot counts a GCS as lost without
it. Everything is single-threaded: the heartbeat goes out from ``poll()``, which every wait calls,
so a client that waits keeps the heartbeat going.

Discovery: the target is the autopilot of system ``vehicle_id`` (the first component whose
HEARTBEAT is not that of a GCS and whose autopilot is not MAV_AUTOPILOT_INVALID; component 1,
MAV_COMP_ID_AUTOPILOT1, for PX4). Only messages from that system, and addressed to us or to
everyone when they carry a target, reach waiters and listeners; everything in and out goes to
the tlog.

Signing: ``key=`` (32 bytes, protocol.signing.load_key) signs every frame sent. What
arrives is taken whether signed or not (``msg.get_signed()`` says which): a vehicle without a key
still works, and refusing unsigned commands is the vehicle's part. ``signing_hint()`` explains a
silent vehicle (it signs and we have no key, or its key is another one).
"""

from __future__ import annotations

import secrets
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Iterable
from urllib.parse import parse_qs

from protocol import mavlink_vamex as mv
from protocol.links import Link, LinkError, open_link
from protocol.signing import IFLAG_SIGNED, Signer
from protocol.tlog import TlogWriter

from groundstation.errors import BadFile, GcsError, VehicleNotFound

GCS_SYSTEM_ID = 255  # what QGroundControl and MAVProxy use
GCS_COMPONENT_ID = mv.MAV_COMP_ID_MISSIONPLANNER  # 190
HEARTBEAT_INTERVAL_S = 1.0
LINK_LOST_S = 3.5  # three missed 1 Hz heartbeats and a half (QGC: 3.5 s "communication lost")
DEFAULT_TIMEOUT_S = 10.0
DEFAULT_VEHICLE = 1
DISCOVERY_REQUEST_S = 0.25  # discovery asks for a HEARTBEAT this often until one comes
DISCOVERY_ACK_S = 1.0  # COMMAND_ACKs of those requests are dropped for this long after discovery
STATUSTEXT_LEN = 50  # characters in STATUSTEXT.text

SEVERITY_WORDS = {k: v.name.replace("MAV_SEVERITY_", "") for k, v in mv.enums["MAV_SEVERITY"].items()}


def default_url(vehicle_id: int) -> str:
    """The local zenoh bus: peer mode, multicast scouting, key prefix vamex/<id>."""
    return f"zenoh/vamex/{vehicle_id}"


def resolve_url(url: str | None, vehicle_id: int) -> str:
    """Fill in defaults: no URL -> the local zenoh bus of the vehicle; '{vehicle}' in a URL ->
    the vehicle id; a zenoh URL without role or keys -> role=gcs (subscribes <prefix>/gcs/down,
    publishes <prefix>/gcs/up)."""
    if not url:
        url = default_url(vehicle_id)
    url = url.replace("{vehicle}", str(vehicle_id))
    if url.startswith("zenoh/"):
        _, _, query = url.partition("?")
        params = parse_qs(query, keep_blank_values=True)
        if not any(k in params for k in ("role", "pub", "sub")):
            url += ("&" if query else ("" if url.endswith("?") else "?")) + "role=gcs"
    return url


def hil_tap_url(url: str) -> str:
    """A receive-only zenoh URL on the same bus for the flight software's HIL output
    (<prefix>/fsw: HIL_ACTUATOR_CONTROLS, the rotor commands), from the GCS URL."""
    if not url.startswith("zenoh/"):
        raise LinkError(f"{url}: the HIL tap needs a zenoh link (the simulator link is not on this one)")
    body, _, query = url[len("zenoh/"):].partition("?")
    prefix = body.strip("/")
    keep = [kv for kv in query.split("&") if kv and kv.split("=", 1)[0] not in ("role", "pub", "sub")]
    return f"zenoh/{prefix}?" + "&".join(keep + [f"sub={prefix}/fsw", f"pub={prefix}/gcs/tap"])


def addressed_to(msg, system: int, component: int) -> bool:
    """True unless the message names another target (target_system/target_component fields;
    0 means broadcast, as in the MAVLink routing rules)."""
    ts = getattr(msg, "target_system", 0)
    if ts not in (0, system):
        return False
    tc = getattr(msg, "target_component", 0)
    return tc in (0, component)


def is_vehicle_heartbeat(msg) -> bool:
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.type != mv.MAV_TYPE_GCS
        and msg.autopilot != mv.MAV_AUTOPILOT_INVALID
    )


@dataclass
class LinkHealth:
    """Reception statistics of the target system, from MAVLink sequence numbers."""

    received: int = 0
    lost: int = 0  # frames missing in the per-component sequence
    _last_seq: dict = field(default_factory=dict)
    _times: list = field(default_factory=list)

    def update(self, msg, now: float) -> None:
        key = msg.get_srcComponent()
        seq = msg.get_seq()
        last = self._last_seq.get(key)
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap < 128:  # a larger jump is a restart or reordering, not loss
                self.lost += gap
        self._last_seq[key] = seq
        self.received += 1
        self._times.append(now)
        if len(self._times) > 4096:
            del self._times[:2048]

    @property
    def loss_percent(self) -> float:
        total = self.received + self.lost
        return 100.0 * self.lost / total if total else 0.0

    def rate_hz(self, now: float, window_s: float = 2.0) -> float:
        recent = [t for t in self._times if now - t <= window_s]
        return len(recent) / window_s


class Connection:
    """One ground-station connection to one vehicle (see the module docstring)."""

    def __init__(
        self,
        url: str | None = None,
        vehicle_id: int = DEFAULT_VEHICLE,
        *,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        tlog_path: str | None = None,
        source_system: int = GCS_SYSTEM_ID,
        source_component: int = GCS_COMPONENT_ID,
        heartbeat_interval_s: float = HEARTBEAT_INTERVAL_S,
        statustext_out=sys.stderr,
        link: Link | None = None,
        hil_tap: bool | str = False,
        ask_heartbeat: bool = True,
        key: bytes | None = None,
    ) -> None:
        self.vehicle_id = int(vehicle_id)
        self.url = resolve_url(url, self.vehicle_id) if link is None else link.url
        self.timeout_s = float(timeout_s)
        self.system_id = source_system
        self.component_id = source_component
        self.heartbeat_interval_s = heartbeat_interval_s
        self.statustext_out = statustext_out
        self.tlog: TlogWriter | None = None
        if tlog_path:
            try:
                self.tlog = TlogWriter(tlog_path)
            except OSError as exc:
                raise BadFile(f"{tlog_path}: cannot write the tlog: {exc.strerror or exc}") from None
        if link is None:
            try:
                link = open_link(self.url, source_system=source_system, source_component=source_component)
            except LinkError as exc:
                if self.tlog:
                    self.tlog.close()
                raise GcsError(f"cannot open link: {exc}") from None
        self.link = link
        if key is not None:
            # signed frames out. In: frames with a wrong signature or an old timestamp are
            # dropped (forged acks and telemetry); unsigned ones are taken until the vehicle has
            # signed a frame correctly (a vehicle without a key still works), then dropped too.
            # A random link id makes each session its own signing stream: two at once (or two
            # machines whose clocks differ) do not make each other's frames look like replays
            # (two sessions of one vehicle share an id with probability 1/256).
            stats = link.stats
            link.enable_signing(Signer(key), link_id=secrets.randbelow(256),
                                accept_unsigned=lambda _msg_id: stats.rx_signed == 0)
        self.key = key
        self.vehicle_signs = False  # a frame of the vehicle carried a signature
        self.tap: Link | None = None
        if hil_tap is not False and hil_tap is not None:
            # True / "": on the GCS link's own zenoh session; a URL: a session of its own (e.g.
            # connected to the simulator bus when the endpoints are pinned)
            try:
                if isinstance(hil_tap, str) and hil_tap:
                    self.tap = open_link(hil_tap_url(resolve_url(hil_tap, self.vehicle_id)))
                else:
                    self.tap = open_link(hil_tap_url(self.url), session=getattr(link, "session", None))
            except LinkError as exc:
                link.close()
                if self.tlog:
                    self.tlog.close()
                raise GcsError(f"cannot open the HIL tap: {exc}") from None
        self.target_component: int | None = None
        self.heartbeat = None  # the vehicle's last HEARTBEAT
        self.autopilot_version = None
        self.latest: dict[str, object] = {}  # last message of each type from the vehicle
        self.health = LinkHealth()
        self.statustexts: list[tuple[int, str]] = []
        self.heard_systems: set[int] = set()
        self._listeners: list[Callable] = []
        # messages of a received batch after the one a waiter took: the next waiter sees them
        self._pending: deque = deque()
        self._chunks: dict[int, tuple[int, str]] = {}
        self.ask_heartbeat = ask_heartbeat
        self._discovery_acks = 0
        self._swallow_until: float | None = None  # STATUSTEXT id -> (severity, text so far)
        self._last_vehicle_heartbeat: float | None = None
        self._next_heartbeat = time.monotonic()
        self._opened = time.monotonic()
        self._closed = False
        self.poll(0.0)  # first heartbeat out at once

    # --- sending ---------------------------------------------------------------------------
    def send(self, *msgs) -> None:
        data = self.link.send_messages(msgs)
        if self.tlog is not None:
            self.tlog.write(data)

    def _gcs_heartbeat(self):
        return mv.MAVLink_heartbeat_message(mv.MAV_TYPE_GCS, mv.MAV_AUTOPILOT_INVALID, 0, 0, mv.MAV_STATE_ACTIVE, 3)

    @property
    def target(self) -> tuple[int, int]:
        """(target_system, target_component) for addressed messages."""
        return self.vehicle_id, (self.target_component if self.target_component is not None else 1)

    # --- receiving -------------------------------------------------------------------------
    def add_listener(self, fn: Callable) -> None:
        """fn(msg) is called for each message of the vehicle addressed to us, as it arrives."""
        self._listeners.append(fn)

    def remove_listener(self, fn: Callable) -> None:
        if fn in self._listeners:
            self._listeners.remove(fn)

    def poll(self, timeout_s: float) -> list:
        """Receive for up to timeout_s, sending our heartbeat whenever it is due; returns the
        vehicle's messages (addressed to us or broadcast) that arrived."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        out: list = []
        while True:
            now = time.monotonic()
            if now >= self._next_heartbeat:
                self.send(self._gcs_heartbeat())
                self._next_heartbeat = max(self._next_heartbeat + self.heartbeat_interval_s, now)
            wait = max(0.0, min(deadline, self._next_heartbeat) - now)
            msgs = self.link.recv(wait)
            if self.tap is not None:
                for m in self.tap.recv(0.0):  # recorded only: the vehicle's HIL side
                    if self.tlog is not None:
                        self.tlog.write_frame(m.get_msgbuf())
            now = time.monotonic()
            for m in msgs:
                if self._handle(m, now):
                    out.append(m)
            if out or now >= deadline:
                return out

    def _handle(self, m, now: float) -> bool:
        if self.tlog is not None:
            self.tlog.write_frame(m.get_msgbuf())
        src = m.get_srcSystem()
        self.heard_systems.add(src)
        if src != self.vehicle_id:
            return False
        if (self._discovery_acks and m.get_type() == "COMMAND_ACK" and m.command == mv.MAV_CMD_REQUEST_MESSAGE
                and (self._swallow_until is None or now < self._swallow_until)):
            self._discovery_acks -= 1  # the answer to a discovery request (see wait_vehicle)
            return False
        if self.target_component is None:
            if is_vehicle_heartbeat(m):
                self.target_component = m.get_srcComponent()
            else:
                return False
        if m.get_srcComponent() != self.target_component:
            return False
        if m.get_header().incompat_flags & IFLAG_SIGNED:
            self.vehicle_signs = True

        if not addressed_to(m, self.system_id, self.component_id):
            return False
        self.health.update(m, now)
        typ = m.get_type()
        self.latest[typ] = m
        if typ == "HEARTBEAT":
            self.heartbeat = m
            self._last_vehicle_heartbeat = now
        elif typ == "STATUSTEXT":
            self._statustext(m)
        elif typ == "AUTOPILOT_VERSION":
            self.autopilot_version = m
        for fn in list(self._listeners):
            fn(m)
        return True

    def _statustext(self, m) -> None:
        """Print a STATUSTEXT; chunks of one long text (same id != 0) are joined first: a chunk
        shorter than the 50-character field ends it (MAVLink's rule)."""
        raw = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
        chunk = raw.split("\x00", 1)[0]
        msg_id = getattr(m, "id", 0)
        if msg_id:
            for other in [k for k in self._chunks if k != msg_id]:
                self._emit(*self._chunks.pop(other))  # an unfinished text: show what came
            sev, text = self._chunks.get(msg_id, (m.severity, ""))
            text += chunk
            if len(chunk) == STATUSTEXT_LEN:
                self._chunks[msg_id] = (sev, text)
                return
            self._chunks.pop(msg_id, None)
            self._emit(sev, text)
            return
        self._emit(m.severity, chunk)

    def _emit(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text))
        if self.statustext_out is not None:
            print(f"vehicle {self.vehicle_id}: [{SEVERITY_WORDS.get(severity, severity)}] {text}",
                  file=self.statustext_out, flush=True)

    def wait_for(self, predicate: Callable, timeout_s: float):
        """First vehicle message (from now on) for which predicate(msg) holds, or None."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while self._pending:
            m = self._pending.popleft()
            if predicate(m):
                return m
        while True:
            remaining = deadline - time.monotonic()
            batch = self.poll(max(0.0, remaining))
            for i, m in enumerate(batch):
                if predicate(m):
                    self._pending.extend(batch[i + 1:])
                    return m
            if remaining <= 0.0:
                return None

    def wait_type(self, types: str | Iterable[str], timeout_s: float, **fields):
        """First message of the given type(s) whose fields equal the given values, or None."""
        wanted = {types} if isinstance(types, str) else set(types)

        def pred(m) -> bool:
            return m.get_type() in wanted and all(getattr(m, k, None) == v for k, v in fields.items())

        return self.wait_for(pred, timeout_s)

    def pump(self, duration_s: float) -> None:
        """Keep receiving (and heart-beating) for duration_s; nothing is left for waiters."""
        self._pending.clear()
        deadline = time.monotonic() + duration_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return
            self.poll(remaining)

    # --- the vehicle -------------------------------------------------------------------------
    def wait_vehicle(self, timeout_s: float | None = None):
        """The vehicle's HEARTBEAT; VehicleNotFound if none comes within timeout_s."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        if self.heartbeat is not None:
            return self.heartbeat
        deadline = time.monotonic() + timeout_s
        hb = None
        while hb is None:
            now = time.monotonic()
            if now >= deadline:
                break
            if self.ask_heartbeat:
                # REQUEST_MESSAGE(HEARTBEAT) to every component of the system: the vehicle answers
                # at once instead of within its next 1 Hz heartbeat; its COMMAND_ACKs are
                # swallowed (below), so that no later REQUEST_MESSAGE takes one for its own
                self.send(mv.MAVLink_command_long_message(self.vehicle_id, 0, mv.MAV_CMD_REQUEST_MESSAGE, 0,
                                                          mv.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0))
                self._discovery_acks += 1
            hb = self.wait_for(lambda m: m.get_type() == "HEARTBEAT",
                               min(deadline - now, DISCOVERY_REQUEST_S if self.ask_heartbeat else deadline - now))
        self._swallow_until = time.monotonic() + DISCOVERY_ACK_S
        if hb is None:
            others = sorted(s for s in self.heard_systems if s != self.vehicle_id)
            if self.signing_hint():
                hint = self.signing_hint()
            elif others:
                hint = f"heard system(s) {', '.join(map(str, others))} instead: wrong --vehicle?"
            else:
                hint = "received nothing at all: is the flight software running, is --connect right?"
            raise VehicleNotFound(
                f"no heartbeat from vehicle {self.vehicle_id} on {self.url} within {timeout_s:g} s ({hint})"
            )
        return hb

    def signing_hint(self) -> str | None:
        """Why the vehicle may not answer commands, if signing explains it (for NoAnswer errors)."""
        if self.key is None and self.vehicle_signs:
            return ("the vehicle signs its link: it takes commands, mission and parameter writes only signed "
                    "(--key FILE with the vehicle's key)")
        if self.key is not None and self.link.stats.rx_bad_signature and not self.link.stats.rx_signed:
            return "the vehicle's frames are signed with another key than --key"
        return None

    @property
    def heartbeat_age_s(self) -> float | None:
        if self._last_vehicle_heartbeat is None:
            return None
        return time.monotonic() - self._last_vehicle_heartbeat

    @property
    def vehicle_alive(self) -> bool:
        age = self.heartbeat_age_s
        return age is not None and age < LINK_LOST_S

    def vehicle_time_s(self) -> float | None:
        """The vehicle's clock (time_boot_ms of its latest timed message), in seconds."""
        best = None
        for m in self.latest.values():
            ms = getattr(m, "time_boot_ms", None)
            if ms is not None and (best is None or ms > best):
                best = ms
        return None if best is None else best / 1000.0

    # --- end ---------------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self.tap is not None:
                self.tap.close()
            self.link.close()
        finally:
            if self.tlog is not None:
                self.tlog.close()

    def __enter__(self) -> "Connection":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
