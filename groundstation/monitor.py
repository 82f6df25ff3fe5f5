"""The live view: what the vehicle says, in a few lines that refresh in place.

    mode MISSION  ARMED  in air           vehicle 1  t 23.40 s
    pos    N   12.31  E   25.00  D  -15.02 m   alt 15.02 m
    vel    N    2.95  E    0.01  D    0.00 m/s  |v| 2.95 m/s
    rope   elevation  86.7 deg  azimuth -179.6 deg  tension 0.17 N  length 5.36 m
    item   5 / 10 NAV_WAYPOINT  (ACTIVE)
    link   heartbeat 0.4 s ago  42 msg/s  lost 0.0 %  OK

Everything comes from the messages the vehicle sends (Connection.latest); a missing value is
shown as '-'. On a terminal the view is redrawn in place; otherwise one line per refresh.
"""

from __future__ import annotations

import math
import time

from protocol.missions import COMMAND_NAMES

from groundstation import modes
from groundstation.connection import LINK_LOST_S, Connection

NO_MISSION_TOTAL = 65535  # MISSION_CURRENT.total: UINT16_MAX = no mission on the vehicle
LANDED_WORDS = {0: "landed state ?", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}
MISSION_STATE_WORDS = {0: "", 1: "no mission", 2: "not started", 3: "active", 4: "paused", 5: "complete"}


def _num(v, fmt: str = "8.2f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-".rjust(len(format(0.0, fmt)))
    return format(v, fmt)


class MonitorView:
    def __init__(self, conn: Connection, mission_names: dict[int, str] | None = None) -> None:
        self.conn = conn
        self.mission_names = mission_names or {}

    def snapshot(self) -> dict:
        """The values shown, as numbers (None where nothing arrived yet)."""
        c = self.conn
        L = c.latest
        hb = c.heartbeat
        pos = L.get("LOCAL_POSITION_NED")
        rope = L.get("ROPE_STATE")
        cur = L.get("MISSION_CURRENT")
        ext = L.get("EXTENDED_SYS_STATE")
        now = time.monotonic()
        return {
            "mode": modes.mode_name(hb) if hb else None,
            "armed": modes.is_armed(hb) if hb else None,
            "landed_state": ext.landed_state if ext else None,
            "t_s": c.vehicle_time_s(),
            "position": (pos.x, pos.y, pos.z) if pos else None,
            "velocity": (pos.vx, pos.vy, pos.vz) if pos else None,
            "rope_elevation_deg": math.degrees(rope.gamma) if rope else None,
            "rope_azimuth_deg": math.degrees(rope.chi) if rope else None,
            "tension_n": rope.tension if rope else None,
            "rope_length_m": rope.length if rope else None,
            "item": cur.seq if cur else None,
            "items_total": getattr(cur, "total", None) if cur else None,
            "mission_state": getattr(cur, "mission_state", 0) if cur else None,
            "heartbeat_age_s": c.heartbeat_age_s,
            "rate_hz": c.health.rate_hz(now),
            "loss_percent": c.health.loss_percent,
            "link_ok": c.vehicle_alive,
        }

    def lines(self) -> list[str]:
        s = self.snapshot()
        armed = "-" if s["armed"] is None else ("ARMED" if s["armed"] else "disarmed")
        landed = LANDED_WORDS.get(s["landed_state"], "-") if s["landed_state"] is not None else "-"
        t = f"t {s['t_s']:.2f} s" if s["t_s"] is not None else "t -"
        out = [f"mode {s['mode'] or '-':<10} {armed:<8} {landed:<11} vehicle {self.conn.vehicle_id}  {t}"]
        p = s["position"] or (None, None, None)
        alt = f"alt {-p[2]:.2f} m" if p[2] is not None else "alt -"
        out.append(f"pos    N {_num(p[0])}  E {_num(p[1])}  D {_num(p[2])} m    {alt}")
        v = s["velocity"] or (None, None, None)
        speed = f"|v| {math.sqrt(sum(x * x for x in v)):.2f} m/s" if v[0] is not None else "|v| -"
        out.append(f"vel    N {_num(v[0])}  E {_num(v[1])}  D {_num(v[2])} m/s  {speed}")
        out.append(f"rope   elevation {_num(s['rope_elevation_deg'], '6.1f')} deg  azimuth "
                   f"{_num(s['rope_azimuth_deg'], '6.1f')} deg  tension {_num(s['tension_n'], '5.2f')} N  "
                   f"length {_num(s['rope_length_m'], '5.2f')} m")
        if s["item"] is None or s["items_total"] == NO_MISSION_TOTAL or s["mission_state"] == 1:
            out.append("item   -  (no mission)" if s["item"] is not None else "item   -")
        else:
            total = s["items_total"]
            name = self.mission_names.get(s["item"], "")
            state = MISSION_STATE_WORDS.get(s["mission_state"], "")
            total_text = f" / {total}" if total else ""
            out.append(f"item   {s['item']}{total_text} {name}" + (f"  ({state})" if state else ""))
        age = s["heartbeat_age_s"]
        status = "OK" if s["link_ok"] else ("LOST" if age is not None else "waiting")
        age_text = f"{age:.1f} s ago" if age is not None else "never"
        out.append(f"link   heartbeat {age_text}  {s['rate_hz']:.0f} msg/s  lost {s['loss_percent']:.1f} %  {status}"
                   + (f" (no heartbeat for > {LINK_LOST_S:g} s)" if status == "LOST" else ""))
        return out

    def one_line(self) -> str:
        s = self.snapshot()
        p = s["position"] or (math.nan,) * 3
        v = s["velocity"] or (math.nan,) * 3
        armed = "-" if s["armed"] is None else ("armed" if s["armed"] else "disarmed")
        t = f"{s['t_s']:.2f}" if s["t_s"] is not None else "-"
        gam = s["rope_elevation_deg"]
        ten = s["tension_n"]
        return (f"t={t} mode={s['mode'] or '-'} {armed} pos=({p[0]:.2f},{p[1]:.2f},{p[2]:.2f}) "
                f"vel=({v[0]:.2f},{v[1]:.2f},{v[2]:.2f}) rope={'-' if gam is None else f'{gam:.1f}'}deg "
                f"tension={'-' if ten is None else f'{ten:.2f}'}N item={s['item'] if s['item'] is not None else '-'} "
                f"link={'ok' if s['link_ok'] else 'lost'} loss={s['loss_percent']:.1f}%")


def mission_names(items) -> dict[int, str]:
    return {it.seq: COMMAND_NAMES.get(it.command, f"CMD_{it.command}") for it in items}
