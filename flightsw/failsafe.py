"""Ground-station loss failsafe, PX4's NAV_DLL_ACT / COM_DL_LOSS_T (pure: no I/O, no clock).

    watch = GcsWatch()
    events = watch.heartbeat(peer, now)               # a GCS HEARTBEAT came: [(MAV_SEVERITY, text)]
    events, action = watch.check(now, timeout_s, configured_action, mode)     # every wall tick
    # action: None, "hold" or "land"; the caller (flightsw/process.py) commands the autopilot

peer is any hashable key of one ground station; the process uses (link index, system, component)
and names the ground station by peer[1] (its system id). Times are wall-clock seconds.

The link is lost when every ground station that ever sent a HEARTBEAT has been silent for longer
than timeout_s; a vehicle no ground station ever talked to has no failsafe (as PX4). The failsafe
engages once per loss and only in flight (TAKEOFF, MISSION, HOLD, LAND); a loss that began on the
ground engages when the vehicle takes off. A ground station heard again ends the loss (the next
loss engages again) but the mode stays until a ground station commands another (PX4: the
failsafe clears on a mode change).
"""
from __future__ import annotations

from protocol import mavlink_vamex as mav

from .modes import FLYING_MODES, Mode

# PX4 NAV_DLL_ACT values: 0 disabled, 1 hold, 2 return (not offered here: refused), 3 land
NAV_DLL_ACT = ("continue", "hold", "", "land")
ACTIONS = tuple(a for a in NAV_DLL_ACT if a)

SEV_CRITICAL = mav.MAV_SEVERITY_CRITICAL
SEV_WARNING = mav.MAV_SEVERITY_WARNING
SEV_INFO = mav.MAV_SEVERITY_INFO


def failsafe_action(action: str, mode: Mode) -> str | None:
    """The mode change the configured action asks for in this mode: "hold", "land" or None."""
    if action not in ACTIONS:
        raise ValueError(f"failsafe action {action!r} is not one of {', '.join(ACTIONS)}")
    if mode not in FLYING_MODES or action == "continue":
        return None
    if mode == Mode.LAND:                # a landing is never turned back into a hold
        return None
    if action == "hold" and mode == Mode.HOLD:
        return None
    return action


class GcsWatch:
    """Which ground stations are heard, whether the link is lost, whether the failsafe ran."""

    def __init__(self):
        self.heard: dict = {}        # peer -> time of its last HEARTBEAT
        self.lost: set = set()       # peers silent for longer than the timeout
        self.engaged = False         # the failsafe ran for the current loss

    @property
    def link_lost(self) -> bool:
        return bool(self.heard) and len(self.lost) == len(self.heard)

    def heartbeat(self, peer, now: float) -> list[tuple[int, str]]:
        events = []
        if peer in self.lost:
            self.lost.discard(peer)
            text = f"ground station {peer[1]} regained"
            if self.engaged:
                text += ": failsafe over"          # the mode stays until commanded
            events.append((SEV_INFO, text))
        self.engaged = False
        self.heard[peer] = now
        return events

    def check(self, now: float, timeout_s: float, action: str, mode: Mode) -> tuple[list[tuple[int, str]], str | None]:
        """Report ground stations that fell silent; (events, mode change to make) once per loss in flight."""
        events = []
        for peer, heard in self.heard.items():
            if peer not in self.lost and now - heard > timeout_s:
                self.lost.add(peer)
                events.append((SEV_WARNING, f"ground station {peer[1]} lost (no HEARTBEAT for {timeout_s:g} s)"))
        if self.engaged or not self.link_lost or mode not in FLYING_MODES:
            return events, None
        self.engaged = True
        change = failsafe_action(action, mode)
        if change == "hold":
            events.append((SEV_CRITICAL, "Failsafe: ground station lost, holding"))
        elif change == "land":
            events.append((SEV_CRITICAL, "Failsafe: ground station lost, landing"))
        elif action == "continue":
            events.append((SEV_WARNING, f"Failsafe: ground station lost, continuing {Mode(mode).name}"))
        else:                            # already in the mode asked for, or landing
            events.append((SEV_CRITICAL, f"Failsafe: ground station lost, staying in {Mode(mode).name}"))
        return events, change
