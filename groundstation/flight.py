"""Fly a mission: upload, arm, start, follow it to the end with a progress bar, summarise.

Progress comes from the vehicle: MISSION_CURRENT (items done = current seq), MISSION_ITEM_REACHED
and the vehicle clock (time_boot_ms; in lockstep simulated time). The mission counts as complete
when MISSION_CURRENT.mission_state says MISSION_STATE_COMPLETE after the start (MAVLink 2
extension, PX4 sends it), or, for an autopilot that leaves the field at 0 (unknown), when the last
item was reached and its action is over (LAND: on the ground or disarmed; a hold or loiter time:
that long on the vehicle clock; LOITER_UNLIM: at once). It failed when the vehicle disarms before,
leaves MISSION mode for another one before the end, or stops sending heartbeats.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

from protocol import mavlink_vamex as mv
from protocol.missions import (
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_WAYPOINT,
    NAV_COMMANDS,
    Mission,
)

from groundstation import modes
from groundstation.connection import LINK_LOST_S, Connection
from groundstation.errors import LinkLost, Rejected

MODE_CHANGE_GRACE_S = 2.0  # wall seconds a mode other than MISSION (or disarmed) is tolerated
LANDING_WAIT_S = 10.0  # wall seconds to wait for touchdown after a LAND mission is complete


@dataclass
class FlightRecord:
    """What was seen during the flight (filled by the follower's listener)."""

    reached: list = field(default_factory=list)
    current: int | None = None
    mission_state: int = 0
    t_start_s: float | None = None
    t_last_s: float | None = None
    armed: bool | None = None
    mode: str | None = None
    landed_state: int | None = None
    position: tuple | None = None
    target: tuple | None = None
    errors: list = field(default_factory=list)  # |r - r_c| at each position sample
    rope_elevation_deg: list = field(default_factory=list)
    tension_n: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    started_seen: bool = False


@dataclass
class FlightSummary:
    ok: bool
    reason: str
    items: int
    nav_items: int
    reached: list
    sim_time_s: float | None
    wall_time_s: float
    record: FlightRecord

    def lines(self, name: str = "mission") -> list[str]:
        r = self.record
        out = [f"mission      {name} ({self.items} items, {self.nav_items} NAV)",
               f"result       {'complete' if self.ok else 'FAILED'}: {self.reason}"]
        seqs = ", ".join(str(s) for s in self.reached) or "none"
        out.append(f"reached      {len(self.reached)} of {self.nav_items} NAV items (seq {seqs})")
        if self.sim_time_s is not None:
            factor = self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf
            out.append(f"time         {self.sim_time_s:.2f} s vehicle clock, {self.wall_time_s:.2f} s wall "
                       f"(x{factor:.1f})")
        else:
            out.append(f"time         {self.wall_time_s:.2f} s wall (no vehicle clock received)")
        if r.position is not None:
            n, e, d = r.position
            landed = {1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}.get(r.landed_state, "landed state ?")
            out.append(f"final        N {n:.2f} E {e:.2f} D {d:.2f} m, {landed}, "
                       f"{'armed' if r.armed else 'disarmed'}, mode {r.mode}")
        if r.errors:
            rms = math.sqrt(sum(x * x for x in r.errors) / len(r.errors))
            out.append(f"tracking     max {max(r.errors):.3f} m, rms {rms:.3f} m "
                       f"(LOCAL_POSITION_NED against POSITION_TARGET_LOCAL_NED)")
        if r.rope_elevation_deg:
            out.append(f"rope         elevation {min(r.rope_elevation_deg):.1f}..{max(r.rope_elevation_deg):.1f} deg, "
                       f"tension max {max(r.tension_n):.2f} N")
        if r.warnings:
            out.append(f"warnings     {len(r.warnings)}: " + "; ".join(r.warnings[-3:]))
        return out


class MissionFollower:
    def __init__(self, conn: Connection, mission: Mission, *, show_progress: bool = True,
                 desc: str = "mission", out=sys.stderr) -> None:
        self.conn = conn
        self.mission = mission
        self.items = list(mission.items)
        self.nav_seqs = [it.seq for it in self.items if it.command in NAV_COMMANDS]
        self.show_progress = show_progress
        self.desc = desc
        self.out = out
        self.rec = FlightRecord()
        self._pos_sample = None
        self._target_sample = None

    # --- listener ----------------------------------------------------------------------------
    def _on_message(self, m) -> None:
        r = self.rec
        typ = m.get_type()
        ms = getattr(m, "time_boot_ms", None)
        if ms is not None:
            r.t_last_s = ms / 1000.0
            if r.t_start_s is None:
                r.t_start_s = r.t_last_s
        if typ == "MISSION_ITEM_REACHED":
            if m.seq not in r.reached:
                r.reached.append(m.seq)
            r.started_seen = True
        elif typ == "MISSION_CURRENT":
            r.current = m.seq
            r.mission_state = getattr(m, "mission_state", 0)
            if r.mission_state == mv.MISSION_STATE_ACTIVE:
                r.started_seen = True
        elif typ == "HEARTBEAT":
            r.armed = modes.is_armed(m)
            r.mode = modes.mode_name(m)
            if r.mode == "MISSION" and r.armed:
                r.started_seen = True
        elif typ == "EXTENDED_SYS_STATE":
            r.landed_state = m.landed_state
        elif typ == "LOCAL_POSITION_NED":
            r.position = (m.x, m.y, m.z)
            self._pos_sample = (m.time_boot_ms, r.position)
            self._pair_samples()
        elif typ == "POSITION_TARGET_LOCAL_NED":
            if all(math.isfinite(v) for v in (m.x, m.y, m.z)):
                r.target = (m.x, m.y, m.z)
                self._target_sample = (m.time_boot_ms, r.target)
                self._pair_samples()
        elif typ == "ROPE_STATE":
            r.rope_elevation_deg.append(math.degrees(m.gamma))
            r.tension_n.append(m.tension)
        elif typ == "STATUSTEXT" and m.severity <= mv.MAV_SEVERITY_WARNING:
            r.warnings.append(m.text if isinstance(m.text, str) else m.text.decode(errors="replace"))

    def _pair_samples(self) -> None:
        """Tracking error from a position and a setpoint of the same vehicle time (either may
        arrive first)."""
        p, t = self._pos_sample, self._target_sample
        if p is not None and t is not None and p[0] == t[0]:
            self.rec.errors.append(math.dist(p[1], t[1]))
            self._pos_sample = self._target_sample = None

    def start_recording(self) -> None:
        """Listen from now on (call before MISSION_START so that nothing is missed)."""
        self.rec.t_start_s = self.conn.vehicle_time_s()
        self.conn.add_listener(self._on_message)

    # --- completion --------------------------------------------------------------------------
    def _last_item_done(self, t_reached: dict) -> bool:
        """Fallback completion for autopilots without mission_state."""
        r = self.rec
        if not self.nav_seqs:
            return True
        last = self.nav_seqs[-1]
        if last not in r.reached:
            return False
        it = self.items[last]
        if it.command == MAV_CMD_NAV_LAND:
            return r.landed_state == mv.MAV_LANDED_STATE_ON_GROUND or r.armed is False
        if it.command == MAV_CMD_NAV_LOITER_UNLIM:
            return True
        if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME):
            t0 = t_reached.get(last)
            return t0 is not None and r.t_last_s is not None and r.t_last_s - t0 >= it.param1
        return True

    def _ends_with_land(self) -> bool:
        return bool(self.nav_seqs) and self.items[self.nav_seqs[-1]].command == MAV_CMD_NAV_LAND

    def _on_ground(self) -> bool:
        r = self.rec
        return r.landed_state == mv.MAV_LANDED_STATE_ON_GROUND or r.armed is False

    def follow(self, max_wall_s: float | None = None) -> FlightSummary:
        """Wait for the end of the mission (MISSION_START already accepted)."""
        conn = self.conn
        r = self.rec
        start_wall = time.monotonic()
        bar = None
        if self.show_progress:
            from tqdm import tqdm

            bar = tqdm(total=len(self.items), desc=self.desc, unit="item", file=self.out, leave=True,
                       dynamic_ncols=True, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} items [{elapsed} wall{postfix}]")
        t_reached: dict[int, float] = {}
        left_mission_at = None
        disarmed_at = None
        landing_since = None
        last_nav = self.nav_seqs[-1] if self.nav_seqs else None
        shown = None
        last_refresh = 0.0
        ok, reason = False, ""
        try:
            while True:
                conn.poll(0.1)
                now = time.monotonic()
                for s in r.reached:
                    if s not in t_reached and r.t_last_s is not None:
                        t_reached[s] = r.t_last_s
                done_items = r.current if r.current is not None else 0
                complete = r.started_seen and r.mission_state == mv.MISSION_STATE_COMPLETE
                if not complete and r.mission_state in (0, None):
                    complete = self._last_item_done(t_reached)
                if not complete and r.armed is False and r.started_seen:
                    disarmed_at = disarmed_at or now
                    landed_at_end = last_nav is not None and self.items[last_nav].command == MAV_CMD_NAV_LAND and (
                        last_nav in r.reached
                        or (r.landed_state == mv.MAV_LANDED_STATE_ON_GROUND and (r.current or 0) >= last_nav))
                    if landed_at_end:
                        complete = True
                    elif now - disarmed_at > MODE_CHANGE_GRACE_S:
                        reason = f"vehicle disarmed before the end of the mission (at item {r.current})"
                        break
                else:
                    disarmed_at = None
                if complete:
                    done_items = len(self.items)
                if bar is not None:
                    sim = (r.t_last_s - r.t_start_s) if (r.t_last_s is not None and r.t_start_s is not None) else None
                    cur = self.items[r.current].name if r.current is not None and r.current < len(self.items) else "-"
                    state = (min(done_items, len(self.items)), cur, r.mode)
                    if state != shown or now - last_refresh >= 1.0 or complete:
                        shown, last_refresh = state, now
                        bar.n = state[0]
                        bar.set_postfix_str((f"t {sim:.1f} s sim, " if sim is not None else "") + f"item {cur}"
                                            + (f", {r.mode}" if r.mode else ""), refresh=False)
                        bar.refresh()
                if complete and self._ends_with_land() and not self._on_ground():
                    # the autopilot's mission ends when the command reaches the ground; the flight
                    # ends at touchdown (landed state ON_GROUND, or disarmed)
                    landing_since = landing_since or now
                    if now - landing_since <= max(conn.timeout_s, LANDING_WAIT_S):
                        complete = False
                    else:
                        ok, reason = True, (f"mission complete, but no touchdown reported within "
                                            f"{now - landing_since:.0f} s")
                        break
                if complete:
                    ok, reason = True, "mission complete" + (", landed" if self._ends_with_land() else "")
                    break
                if not conn.vehicle_alive:
                    raise LinkLost(f"vehicle {conn.vehicle_id}: no heartbeat for {LINK_LOST_S:g} s during the "
                                   f"mission (at item {r.current})")
                if r.started_seen and r.armed and r.mode not in ("MISSION", None):
                    left_mission_at = left_mission_at or now
                    if now - left_mission_at > MODE_CHANGE_GRACE_S:
                        reason = f"vehicle left MISSION mode for {r.mode} at item {r.current}"
                        break
                else:
                    left_mission_at = None
                if not r.started_seen and now - start_wall > max(conn.timeout_s, 5.0):
                    reason = "the vehicle accepted MISSION_START but the mission did not begin"
                    break
                if max_wall_s is not None and now - start_wall > max_wall_s:
                    reason = f"not complete after {max_wall_s:g} s (--max-time)"
                    break
        finally:
            if bar is not None:
                bar.close()
            conn.remove_listener(self._on_message)
        sim_time = (r.t_last_s - r.t_start_s) if (r.t_last_s is not None and r.t_start_s is not None) else None
        return FlightSummary(ok, reason, len(self.items), len(self.nav_seqs), sorted(r.reached), sim_time,
                             time.monotonic() - start_wall, r)


def require_ok(summary: FlightSummary) -> None:
    if not summary.ok:
        raise Rejected(summary.reason)
