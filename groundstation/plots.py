"""Plots from a tlog alone: tracking, tracking error, rope angle, rotor speeds (one PNG).

Read from the vehicle's messages in the log (vamex dialect, protocol.tlog.read_tlog):

    position      LOCAL_POSITION_NED          (time_boot_ms)
    setpoint      POSITION_TARGET_LOCAL_NED   (time_boot_ms; NaN components skipped)
    rope          ROPE_STATE gamma, chi, tension (time_usec)
    rotor speeds  HIL_ACTUATOR_CONTROLS (the lockstep answers, 250 Hz, in a log recorded with
                  --hil-tap) or else ACTUATOR_OUTPUT_STATUS (the vehicle's 10 Hz stream of the same
                  commands, flightsw/services/rotor_telemetry.py), channels 0..5 as the dialect
                  defines them: c = (omega_c / omega_max)^2 -> rpm = rpm_max sqrt(c), rpm_max from
                  the vehicle's HIL_ACTUATOR_SCALE in the log (without one: % of rpm_max)
                  (time_usec).

The rope angles are the vehicle's own ROPE_STATE.gamma/chi, which the dialect defines in the body
frame (eq. 15, protocol.rotation.rope_angles): the elevation above the rotor plane, not above the
horizon.

Each series is on the vehicle clock of its own message (in lockstep all are simulated time).
Messages from other systems (the ground station's own heartbeats, another vehicle) are left out:
the vehicle is the system that sent most position messages unless one is given.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.errors import BadFile
from groundstation.tlog_file import load_tlog

N_ROTORS = 6
AZIMUTH_MIN_TILT_DEG = 88.0  # the azimuth is drawn only where the rope is tilted more than 2 deg
_ROTOR_SOURCES = ("HIL_ACTUATOR_CONTROLS", "ACTUATOR_OUTPUT_STATUS")   # in order of preference
_PLOTTED = ("LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED", "ROPE_STATE") + _ROTOR_SOURCES


@dataclass
class TlogSeries:
    path: str
    system: int | None = None
    records: int = 0
    types: Counter = field(default_factory=Counter)
    pos_t: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    sp_t: list = field(default_factory=list)
    sp: list = field(default_factory=list)
    rope_t: list = field(default_factory=list)
    rope: list = field(default_factory=list)  # (gamma, chi, tension)
    rotor_t: list = field(default_factory=list)
    rotor_frac: list = field(default_factory=list)   # omega_c / omega_max = sqrt(controls)
    rotor_source: str | None = None
    rpm_max: float | None = None    # the vehicle's HIL_ACTUATOR_SCALE (last one in the log)

    @property
    def rotor_rpm(self) -> list:
        """Rotor speed commands in rpm, or in % of rpm_max when the log does not say rpm_max."""
        k = self.rpm_max if self.rpm_max is not None else 100.0
        return [[k * f for f in row] for row in self.rotor_frac]

    def arrays(self, name: str):
        t = np.asarray(getattr(self, f"{name}_t"), dtype=float)
        v = np.asarray(getattr(self, name if name != "rotor" else "rotor_rpm"), dtype=float)
        return t, v

    def tracking_error(self):
        """(t, |r - r_c|) at the position samples, r_c interpolated (None without both)."""
        if len(self.pos_t) < 1 or len(self.sp_t) < 1:
            return None
        tp, p = self.arrays("pos")
        ts, s = self.arrays("sp")
        inside = (tp >= ts[0]) & (tp <= ts[-1])
        if not inside.any():
            return None
        tp, p = tp[inside], p[inside]
        sp = np.column_stack([np.interp(tp, ts, s[:, k]) for k in range(3)])
        return tp, sp - p


def _speed_fraction(controls) -> list[float]:
    """omega_c / omega_max of channels 0..5 (controls = (omega_c / omega_max)^2, the dialect's)."""
    return [math.sqrt(min(max(float(c), 0.0), 1.0)) for c in controls[:N_ROTORS]]


def read_series(path: str | Path, system: int | None = None) -> TlogSeries:
    tl = load_tlog(path, _PLOTTED, system)
    s = TlogSeries(str(tl.path), records=len(tl.records), types=tl.types, system=tl.system)
    rotors: dict = {typ: ([], []) for typ in _ROTOR_SOURCES}
    for _, m in tl.vehicle_messages():
        typ = m.get_type()
        if typ == "LOCAL_POSITION_NED":
            s.pos_t.append(m.time_boot_ms / 1000.0)
            s.pos.append((m.x, m.y, m.z))
        elif typ == "POSITION_TARGET_LOCAL_NED":
            if all(math.isfinite(v) for v in (m.x, m.y, m.z)):
                s.sp_t.append(m.time_boot_ms / 1000.0)
                s.sp.append((m.x, m.y, m.z))
        elif typ == "ROPE_STATE":
            s.rope_t.append(m.time_usec / 1e6)
            s.rope.append((m.gamma, m.chi, m.tension))
        elif typ in rotors:
            values = m.controls if typ == "HIL_ACTUATOR_CONTROLS" else m.actuator
            rotors[typ][0].append(m.time_usec / 1e6)
            rotors[typ][1].append(_speed_fraction(values))
        elif typ == "HIL_ACTUATOR_SCALE":
            if math.isfinite(m.rpm_max) and m.rpm_max > 0.0:
                s.rpm_max = float(m.rpm_max)
    # one source only (a log of both links has both): the finer one, whatever the order in the log
    for typ in _ROTOR_SOURCES:
        if rotors[typ][0]:
            s.rotor_source = typ
            s.rotor_t, s.rotor_frac = rotors[typ]
            break
    if not (s.pos_t or s.rope_t or s.rotor_t):
        found = ", ".join(f"{k} {v}" for k, v in s.types.most_common(8))
        raise BadFile(f"{path}: nothing to plot: no LOCAL_POSITION_NED, ROPE_STATE or rotor messages "
                      f"from the vehicle (found: {found})")
    return s


def _no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in the log", ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def plot_tlog(path: str | Path, out: str | Path | None = None, system: int | None = None) -> tuple[Path, dict]:
    """Write the PNG; returns (png path, statistics)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = read_series(path, system)
    out = Path(out) if out else Path(path).with_suffix(".png")
    stats: dict = {"records": s.records, "system": s.system, "position_samples": len(s.pos_t),
                   "setpoint_samples": len(s.sp_t), "rope_samples": len(s.rope_t), "rotor_samples": len(s.rotor_t),
                   "rotor_source": s.rotor_source}
    fig, axes = plt.subplots(2, 3, figsize=(16, 9))
    ax_top, ax_pos, ax_err = axes[0]
    ax_rope, ax_rot, ax_txt = axes[1]

    if s.pos_t:
        tp, p = s.arrays("pos")
        ax_top.plot(p[:, 1], p[:, 0], "b", lw=1.2, label="vehicle r^R")
        for k, (lab, col) in enumerate((("N", "C0"), ("E", "C1"), ("D", "C2"))):
            ax_pos.plot(tp, p[:, k], color=col, lw=1.2, label=f"{lab}")
        stats["duration_s"] = float(tp[-1] - tp[0])
    else:
        _no_data(ax_top, "LOCAL_POSITION_NED")
        _no_data(ax_pos, "LOCAL_POSITION_NED")
    if s.sp_t:
        ts, sp = s.arrays("sp")
        ax_top.plot(sp[:, 1], sp[:, 0], "r--", lw=1, label="setpoint r_c")
        for k, col in enumerate(("C0", "C1", "C2")):
            ax_pos.plot(ts, sp[:, k], color=col, ls="--", lw=0.9)
    if s.pos_t:
        ax_top.set_xlabel("east [m]")
        ax_top.set_ylabel("north [m]")
        ax_top.set_aspect("equal", adjustable="datalim")
        ax_top.set_title("tracking, top view")
        ax_top.legend(fontsize=8)
        ax_top.grid(alpha=0.3)
        ax_pos.set_title("position (solid) and setpoint (dashed), NED")
        ax_pos.set_xlabel("t [s]")
        ax_pos.set_ylabel("[m]")
        ax_pos.legend(fontsize=8)
        ax_pos.grid(alpha=0.3)

    err = s.tracking_error()
    if err is not None:
        te, e = err
        norm = np.linalg.norm(e, axis=1)
        for k, lab in enumerate(("e_N", "e_E", "e_D")):
            ax_err.plot(te, e[:, k], lw=0.9, label=lab)
        ax_err.plot(te, norm, "k", lw=1.2, label="|r_c - r^R|")
        ax_err.set_title("tracking error")
        ax_err.set_xlabel("t [s]")
        ax_err.set_ylabel("[m]")
        ax_err.legend(fontsize=8)
        ax_err.grid(alpha=0.3)
        stats["max_error_m"] = float(norm.max())
        stats["rms_error_m"] = float(np.sqrt(np.mean(norm ** 2)))
    else:
        _no_data(ax_err, "position and setpoint")

    if s.rope_t:
        tr, r = s.arrays("rope")
        ax_rope.plot(tr, np.degrees(r[:, 0]), "C0", lw=1.2, label="elevation gamma")
        chi = np.degrees(r[:, 1])
        chi[np.degrees(r[:, 0]) > AZIMUTH_MIN_TILT_DEG] = np.nan  # undefined with the balloon overhead
        ax_rope.plot(tr, chi, "C1", ls="none", marker=".", ms=1.5, alpha=0.7, label="azimuth chi")
        ax_rope.set_title("rope angle (eq. 15, to the x_B-y_B plane) and tension")
        ax_rope.set_xlabel("t [s]")
        ax_rope.set_ylabel("[deg]")
        ax_rope.grid(alpha=0.3)
        ax_t = ax_rope.twinx()
        ax_t.plot(tr, r[:, 2], "C3", lw=0.8, label="tension")
        ax_t.set_ylabel("tension [N]", color="C3")
        lines = ax_rope.get_lines() + ax_t.get_lines()
        ax_rope.legend(lines, [ln.get_label() for ln in lines], fontsize=8, loc="lower right")
        stats["min_rope_elevation_deg"] = float(np.degrees(r[:, 0]).min())
        stats["max_tension_n"] = float(r[:, 2].max())
    else:
        _no_data(ax_rope, "ROPE_STATE")

    if s.rotor_t:
        tt, w = s.arrays("rotor")
        for k in range(w.shape[1]):
            ax_rot.plot(tt, w[:, k], lw=0.9, label=f"rotor {k + 1}")
        ax_rot.axhline(s.rpm_max if s.rpm_max is not None else 100.0, color="k", ls=":", lw=0.8, label="omega_max")
        ax_rot.set_title(f"rotor speed commands ({s.rotor_source})")
        ax_rot.set_xlabel("t [s]")
        ax_rot.set_ylabel("[rpm]" if s.rpm_max is not None else "[% of rpm_max, not in the log]")
        ax_rot.legend(fontsize=7, ncol=2)
        ax_rot.grid(alpha=0.3)
        if s.rpm_max is not None:
            stats["max_rotor_rpm"] = float(w.max())
        stats["max_rotor_fraction"] = float(np.max(s.rotor_frac))
    else:
        _no_data(ax_rot, "HIL_ACTUATOR_CONTROLS / ACTUATOR_OUTPUT_STATUS")

    ax_txt.axis("off")
    lines = [f"{Path(path).name}", f"{s.records} records, vehicle system {s.system}"]
    if "duration_s" in stats:
        lines.append(f"position span {stats['duration_s']:.1f} s")
    if "max_error_m" in stats:
        lines.append(f"tracking error max {stats['max_error_m']:.3f} m, rms {stats['rms_error_m']:.3f} m")
    if "min_rope_elevation_deg" in stats:
        lines.append(f"rope elevation min {stats['min_rope_elevation_deg']:.1f} deg, tension max "
                     f"{stats['max_tension_n']:.2f} N")
    if "max_rotor_rpm" in stats:
        lines.append(f"rotor command max {stats['max_rotor_rpm']:.0f} rpm")
    lines.append("")
    lines += [f"{k}: {v}" for k, v in s.types.most_common(10)]
    ax_txt.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", family="monospace", fontsize=8,
                transform=ax_txt.transAxes)
    fig.tight_layout()
    try:
        fig.savefig(out, dpi=100)
    except OSError as exc:
        raise BadFile(f"{out}: cannot write the plot: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return out, stats
