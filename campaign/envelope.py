"""The wind envelope of each configuration from a sweep campaign's results (campaigns/wind_envelope.toml).

For each configuration and each swept axis (steady wind speed, gust amplitude): the success rate
at every grid value (success: campaign.flight.success, gamma >= 20 deg and not lost), and the
envelope, the largest grid value up to which every point's observed rate is >= 99 %. With N
flights per point the observed rate only resolves steps of 1/N, and a 99 % claim needs a Wilson
lower bound of 99 %, which takes 383 successes out of 383; the page says which of the two the
numbers give. The physics beside it (docs/wind_envelope.md): the relative air speed at which the
balloon's drag (eq. 45) tilts the rope of a balloon held still by its net lift (eqs. 43-44) to 20 deg.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from sitl.results import LABEL, NEVER_EXCEED_GAMMA_DEG

from .report import load
from .stats import flights_for_lower_bound, wilson

REQUIRED_RATE = 0.99
MANEUVER_SPEED_M_S = 3.0        # the digital-8's horizontal speed (missions/digital8.plan, docs/missions.md)


def axis_table(rows: list[dict]) -> dict:
    """{sweep label: {"axis": input name, "cells": {mode: {value: [successes, flights, lost, errors,
    [min gamma of each flight that flew]]}}}}"""
    out: dict = {}
    for r in rows:
        swept = json.loads(r["flight_json"]).get("swept", {})
        if len(swept) != 1:
            continue
        (name, value), = swept.items()
        t = out.setdefault(r["sweep"], {"axis": name, "cells": {}})
        cell = t["cells"].setdefault(r["mode"], {}).setdefault(float(value), [0, 0, 0, 0, []])
        ok = r["status"] == "ok" and bool(r["success"])
        cell[0] += ok
        cell[1] += 1
        cell[2] += r["status"] == "ok" and bool(r["lost"])
        cell[3] += r["status"] != "ok"
        if r["status"] == "ok":
            cell[4].append(r["min_gamma_deg"])
    return out


def envelope(cells: dict[float, list], rate: float = REQUIRED_RATE, lower_bound: bool = False):
    """(largest value up to which every point passes, first value that fails or None)."""
    last = None
    for v in sorted(cells):
        k, n = cells[v][0], cells[v][1]
        ok = (wilson(k, n)[0] >= rate) if lower_bound else (n > 0 and k / n >= rate)
        if not ok:
            return last, v
        last = v
    return last, None


def static_tilt_airspeed(vehicle_file, height_m: float, gamma_deg: float = NEVER_EXCEED_GAMMA_DEG) -> dict:
    """The relative air speed at which a balloon held on its rope tilts to gamma_deg above the
    horizontal: net lift L (eqs. 43-44) against drag D = 0.5 rho |C_D| S v^2 (eq. 45), tan gamma = L / D.
    The vehicle's own tilt against the pull and its drag (eq. 41) lowers the rope angle in the body
    frame (eq. 15) by a few degrees more; given too."""
    from simulator import plant
    from simulator.atmosphere import atmosphere, gravity
    from simulator.balloon import net_lift
    from simulator.params import load_vehicle
    vp = load_vehicle(vehicle_file)
    p = plant.pack(vp)
    h = vp.site.takeoff_height_m + height_m
    temp, pres, rho = atmosphere(h, p)
    g = gravity(h, p)
    lift = float(net_lift(temp, pres, rho, g, p))
    b = vp.balloon
    k_bal = 0.5 * rho * abs(b.drag_coefficient) * b.drag_area_m2
    v = math.sqrt(lift / (math.tan(math.radians(gamma_deg)) * k_bal))
    mc = vp.multicopter
    drag_vehicle = 0.5 * rho * abs(mc.drag_coefficients[0]) * mc.drag_area_m2 * v * v
    weight = mc.mass_kg * g - lift
    tilt = math.degrees(math.atan((k_bal * v * v + drag_vehicle) / weight))
    return {"rho": rho, "lift_N": lift, "airspeed_m_s": v, "vehicle_tilt_deg": tilt, "height_m": height_m,
            "rope_m": vp.rope.rest_length_m, "balloon_mass_kg": b.mass_kg}


def _pct(x):
    return f"{100 * x:.1f} %"


def thrust_to_weight(vehicle_file, inputs: dict, height_m: float) -> float:
    """Full thrust of six rotors at omega_max (eqs. 36, 46: rho pi r^4 C_T / 2 omega^2) over the
    weight less the balloon's net lift, for the vehicle file with inputs (vehicle.* names) applied."""
    import tomllib
    from simulator import plant
    from simulator.atmosphere import atmosphere, gravity
    from simulator.balloon import net_lift
    from simulator.params import load_vehicle
    from . import inputs as I
    from .tomlwrite import dumps
    import tempfile
    tree = tomllib.loads(Path(vehicle_file).read_text())
    tree, _, _, _ = I.apply({k: v for k, v in inputs.items() if k.startswith("vehicle.")}, tree, I.wind_dict())
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(dumps(tree))
    vp = load_vehicle(fh.name)
    Path(fh.name).unlink(missing_ok=True)
    p = plant.pack(vp)
    h = vp.site.takeoff_height_m + height_m
    temp, pres, rho = atmosphere(h, p)
    g = gravity(h, p)
    pr = vp.propulsion
    w_max = pr.rpm_max * math.pi / 30.0
    thrust = 6 * rho * math.pi * pr.blade_radius_m ** 4 * pr.thrust_coefficient / 2.0 * w_max ** 2
    return thrust / (vp.multicopter.mass_kg * g - float(net_lift(temp, pres, rho, g, p)))


def thrust_margin_section(results) -> list[str]:
    """From a campaign that disperses mass and thrust coefficient (campaigns/digital8_dispersed.toml):
    how many flights are lost, and what separates them (the thrust-to-weight ratio)."""
    rows, _, run_ = load(results)
    import tempfile
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(rows[0]["file_vehicle"])
    nominal = thrust_to_weight(fh.name, {}, 15.0)
    tw = {}
    for r in rows:
        key = (r["sample"],)
        if key not in tw:
            tw[key] = thrust_to_weight(fh.name, json.loads(r["flight_json"])["inputs"], 15.0)
    Path(fh.name).unlink(missing_ok=True)
    speeds = [r.get("wind.speed_m_s") for r in rows if r.get("wind.speed_m_s") is not None]
    wind = (f"in a steady wind of {min(speeds):.1f}-{max(speeds):.1f} m/s" if speeds else "in its own wind")
    out = ["## The thrust margin", "",
           f"From `vamex-campaign envelope --thrust-margin`: {len(rows)} flights of campaign `{rows[0]['campaign']}` "
           f"(digest `{rows[0]['digest']}`), which disperses the mass and the rotors' thrust coefficient too, {wind}. "
           f"The nominal vehicle's full thrust is {nominal:.3f} x its weight less the balloon's lift at "
           "15 m (eqs. 36, 43-44).", "",
           "| configuration | flights | successes (Wilson 95 %) | lost | thrust/weight of the lost: highest | "
           "of the successful: lowest |", "|---|---|---|---|---|---|"]
    sentences, n_lost = [], {}
    for m in ("none", "pca", "tva"):
        rs = [r for r in rows if r["mode"] == m and r["status"] == "ok"]
        if not rs:
            continue
        k = sum(1 for r in rs if r["success"])
        lost = [tw[(r["sample"],)] for r in rs if r["lost"]]
        n_lost[m] = (len(lost), len(rs))
        good = [tw[(r["sample"],)] for r in rs if r["success"]]
        lo, hi = wilson(k, len(rs))
        out.append(f"| {LABEL[m]} | {len(rs)} | {k} ({_pct(lo)} - {_pct(hi)}) | {len(lost)} | "
                   f"{max(lost):.3f} | {min(good):.3f} |" if lost and good else
                   f"| {LABEL[m]} | {len(rs)} | {k} ({_pct(lo)} - {_pct(hi)}) | {len(lost)} | - | - |")
        if lost and good:
            below = sum(1 for x in lost if x < min(good))
            upright = sum(1 for r in rs if r["lost"] and r["min_gamma_deg"] >= NEVER_EXCEED_GAMMA_DEG)
            sentences.append(f"With {LABEL[m]}, {len(lost)} of {len(rs)} flights were lost, {below} of them below the "
                             f"lowest thrust-to-weight ratio of a successful flight ({min(good):.3f}); {upright} of the "
                             f"{len(lost)} kept gamma >= {NEVER_EXCEED_GAMMA_DEG:g} deg and were lost by their tracking "
                             "error alone (over 5 m at the end: they fell behind the reference).")
    out += ["", " ".join(sentences) + f" A full thrust of {nominal:.2f} x the weight leaves little margin for the "
            "maneuver's climbs and accelerations, so a few per cent less thrust or more mass loses the vehicle in "
            "a light wind" + (" in every configuration" if all(k for k, _ in n_lost.values()) else "") + " ("
            + ", ".join(f"{LABEL[m]} {k} of {n} lost" for m, (k, n) in n_lost.items()) + "). A 99 % envelope in wind needs that margin known first: the "
            "wind campaign above holds the mass and the thrust coefficient at their nominal values.", ""]
    return out


def write_envelope(results, out: Path, campaign: str | None = None, thrust_margin=None) -> Path:
    rows, inputs, run_ = load(results)
    tables = axis_table(rows)
    modes = [m for m in ("none", "pca", "tva") if any(r["mode"] == m for r in rows)]
    n_per = min(c[1] for t in tables.values() for cm in t["cells"].values() for c in cm.values())
    n_needed = flights_for_lower_bound(REQUIRED_RATE)
    lo_all = wilson(n_per, n_per)[0]
    md = ["# Wind envelope of each configuration", "",
          f"Generated by `vamex-campaign envelope` from {len(rows)} flights"
          + (f" of `{campaign}`" if campaign else "") + f" (campaign digest `{rows[0]['digest']}`): "
          f"the digital-8 (`{run_.get('mission_name')}`, {run_.get('t_end_s'):g} s, {run_.get('control_rate_hz'):g} Hz "
          f"control, navigation on the {run_.get('navigation')}), dispersed vehicle parameters and wind directions, "
          f"{n_per} dispersed flights per configuration and grid point (the same draws at every point and in every "
          "configuration). A flight succeeds when it keeps gamma >= "
          f"{NEVER_EXCEED_GAMMA_DEG:g} deg (gamma_ne, Sect. 5) and is not lost.", "",
          scenario_sentence(run_.get("scenario"), [n for n in inputs if n not in {t["axis"] for t in tables.values()}]), "",
          "## What the numbers can say", "",
          f"The envelope below is the largest grid value up to which every grid point's observed success rate is at "
          f"least {_pct(REQUIRED_RATE)}. With {n_per} flights per point an observed rate >= {_pct(REQUIRED_RATE)} "
          f"means all {n_per} succeeded, and {n_per} of {n_per} give a Wilson 95 % lower bound of {_pct(lo_all)}: "
          f"the grid shows a success rate of at least ~{_pct(lo_all)} inside the envelope, not 99 %. "
          f"Showing 99 % at 95 % confidence takes {n_needed} flights per point without a failure; "
          "the envelope with that standard (Wilson lower bound >= 99 %) is given beside it.", ""]
    intro_end = len(md)
    summary = {}
    for label, t in tables.items():
        axis = t["axis"]
        values = sorted({v for cm in t["cells"].values() for v in cm})
        md += [f"## Sweep `{label}`: `{axis}`", "",
               "| " + axis.split(".")[-1] + " | " + " | ".join(f"{LABEL[m]}: ok / n (Wilson 95 %) [lost]" for m in modes) + " |",
               "|---|" + "---|" * len(modes)]
        for v in values:
            cells = []
            for m in modes:
                c = t["cells"].get(m, {}).get(v)
                if c is None:
                    cells.append("-")
                    continue
                lo, hi = wilson(c[0], c[1])
                cells.append(f"{c[0]}/{c[1]} ({_pct(lo)} - {_pct(hi)}) [{c[2]}]" + (f" {c[3]} errors" if c[3] else ""))
            md.append(f"| {v:g} | " + " | ".join(cells) + " |")
        md.append("")
        sentences = []
        for m in modes:
            cm = t["cells"].get(m, {})
            env, fail = envelope(cm)
            env_lb, _ = envelope(cm, lower_bound=True)
            summary.setdefault(m, {})[label] = (env, fail)
            unit = "m/s"
            if env is None:
                s = (f"{LABEL[m]}: already the lowest grid value, {fail:g} {unit}, fails "
                     f"({cm[fail][0]} of {cm[fail][1]} succeed): the envelope lies below it.")
            elif fail is None:
                s = (f"{LABEL[m]}: every grid value up to the largest, {env:g} {unit}, passes: the envelope lies at or "
                     "beyond the grid.")
            else:
                k, n = cm[fail][0], cm[fail][1]
                s = (f"{LABEL[m]}: envelope {env:g} {unit} (all points up to it pass; at {fail:g} {unit} {k} of {n} "
                     f"succeed, {_pct(k / n)}, {cm[fail][2]} lost).")
            s += (" With the Wilson standard: " + ("no grid value qualifies." if env_lb is None else f"{env_lb:g} {unit}.")
                  if n_per < n_needed else "")
            sentences.append(s)
        md += [" ".join(sentences), ""]
        md += median_table(t, values, modes)
    md[intro_end:intro_end] = findings(tables, summary, modes)
    md += comparison(summary, modes)
    png = out.with_suffix(".png")
    plot(tables, modes, png)
    md += [f"![success rate and min gamma along each axis]({png.name})", ""]
    md += physics(run_, rows, summary, modes)
    if thrust_margin is not None:
        md += thrust_margin_section(thrust_margin)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(md))
    return out


def plot(tables: dict, modes: list[str], path: Path) -> None:
    """Per axis: the success rate with its Wilson interval, and the median min gamma with its 5 %."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    labels = list(tables)
    fig, axes = plt.subplots(2, len(labels), figsize=(5.5 * len(labels), 6.5), squeeze=False)
    for j, label in enumerate(labels):
        t = tables[label]
        for i, m in enumerate(modes):
            cm = t["cells"].get(m, {})
            v = np.array(sorted(cm)) + (i - 1) * 0.04 * (max(cm) - min(cm) if len(cm) > 1 else 1)
            rates = np.array([cm[x][0] / cm[x][1] for x in sorted(cm)])
            ci = np.array([wilson(cm[x][0], cm[x][1]) for x in sorted(cm)])
            axes[0, j].errorbar(v, 100 * rates, yerr=100 * np.abs(ci.T - rates), marker="o", capsize=3, label=LABEL[m])
            med = [np.median(cm[x][4]) if cm[x][4] else np.nan for x in sorted(cm)]
            p5 = [np.percentile(cm[x][4], 5) if cm[x][4] else np.nan for x in sorted(cm)]
            line, = axes[1, j].plot(sorted(cm), med, marker="o", label=f"{LABEL[m]} median")
            axes[1, j].plot(sorted(cm), p5, linestyle="--", color=line.get_color(), label=f"{LABEL[m]} 5 %")
        axes[0, j].axhline(100 * REQUIRED_RATE, color="k", linewidth=1, linestyle=":")
        axes[0, j].set_ylabel("success [%] (Wilson 95 %)")
        axes[0, j].set_title(f"{label}: {t['axis']}")
        axes[1, j].axhline(NEVER_EXCEED_GAMMA_DEG, color="k", linewidth=1, linestyle=":")
        axes[1, j].set_ylabel("min gamma [deg]")
        axes[1, j].set_xlabel(t["axis"].split(".")[-1])
        for a in axes[:, j]:
            a.grid(alpha=0.3)
            a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def median_table(t: dict, values: list[float], modes: list[str]) -> list[str]:
    """The lowest rope angle's median and 5 % quantile per point: finer than the pass/fail rate."""
    out = ["| " + t["axis"].split(".")[-1] + " | " + " | ".join(f"{LABEL[m]}: min gamma median / 5 % [deg]" for m in modes)
           + " |", "|---|" + "---|" * len(modes)]
    higher = {m: 0 for m in modes}
    spread, medians = {}, {}
    for v in values:
        cells, med = [], {}
        for m in modes:
            g = np.array(t["cells"].get(m, {}).get(v, [0, 0, 0, 0, []])[4])
            if g.size:
                med[m] = float(np.median(g))
                cells.append(f"{med[m]:.1f} / {np.percentile(g, 5):.1f}")
                spread.setdefault(m, []).append(med[m] - float(np.percentile(g, 5)))
                medians.setdefault(m, []).append(med[m])
            else:
                cells.append("-")
        if med:
            higher[max(med, key=med.get)] += 1
        out.append(f"| {v:g} | " + " | ".join(cells) + " |")
    best = max(higher, key=higher.get)
    text = (f"The median lowest rope angle is highest with {LABEL[best]} at {higher[best]} of {len(values)} grid values"
            + ("; " + ", ".join(f"{LABEL[m]} at {higher[m]}" for m in modes if m != best) if len(modes) > 1 else "")
            + ".")
    first = float(np.mean([sp[0] for sp in spread.values()]))
    last = float(np.mean([sp[-1] for sp in spread.values()]))
    drop = float(np.mean([m_[0] - m_[-1] for m_ in medians.values()]))
    text += (f" From the lowest to the highest grid value the median falls by {drop:.1f} deg and the gap between the "
             f"median and the 5 % quantile goes from {first:.1f} to {last:.1f} deg (means over the configurations)"
             + (": the dispersed inputs (the wind's direction and timing against the legs, the vehicle) decide a "
                "growing part of the outcome." if last - first > 0.2 * drop else "."))
    return out + ["", text, ""]


def scenario_sentence(sc: dict | None, dispersed: list[str]) -> str:
    if not sc:
        return f"Dispersed: {', '.join(f'`{n}`' for n in dispersed)}."
    st = sc.get("steady", {})
    prof = st.get("profile", "uniform")
    return (f"The wind: scenario `{sc.get('name')}`, a steady wind with a {prof} profile"
            + (f" (roughness length {st.get('roughness_length_m'):g} m)" if prof == "log" else "")
            + f", its speed given at {st.get('reference_height_m', 10):g} m, "
            + ("and turbulence" if sc.get("turbulence") else "no turbulence")
            + (f", {len(sc.get('gusts', []))} 1-cosine gust(s)" if sc.get("gusts") else "")
            + f". Dispersed in every flight: {', '.join(f'`{n}`' for n in dispersed)}.")


def findings(tables: dict, summary: dict, modes: list[str]) -> list[str]:
    """The page's answer in a few lines, from the same numbers as the sections below."""
    out = ["## Findings", "", "| configuration | " + " | ".join(f"envelope, `{lb}` axis" for lb in tables) + " |",
           "|---|" + "---|" * len(tables)]
    for m in modes:
        cells = []
        for lb in tables:
            env, fail = summary.get(m, {}).get(lb, (None, None))
            cells.append(("below the grid" if env is None else f"{env:g} m/s") + ("" if fail is None else
                                                                                 f" (fails at {fail:g})"))
        out.append(f"| {LABEL[m]} | " + " | ".join(cells) + " |")
    top = {}
    for lb, t in tables.items():
        for v in {v for cm in t["cells"].values() for v in cm}:
            med = {m: float(np.median(t["cells"][m][v][4])) for m in modes if t["cells"].get(m, {}).get(v, [0] * 5)[4]}
            if med:
                top.setdefault(max(med, key=med.get), []).append(1)
    n_points = sum(len({v for cm in t["cells"].values() for v in cm}) for t in tables.values())
    leader = max(top, key=lambda m: len(top[m])) if top else None
    close = []
    for lb, t in tables.items():
        vals = sorted({v for cm in t["cells"].values() for v in cm})
        step = min(b - a for a, b in zip(vals, vals[1:])) if len(vals) > 1 else math.inf
        envs = [summary[m][lb][0] for m in modes if lb in summary.get(m, {})]
        if envs and all(e is not None for e in envs) and max(envs) - min(envs) <= step:
            close.append(lb)
    out += ["", (f"On the {' and '.join(f'`{lb}`' for lb in close)} axis the configurations' envelopes lie within one "
                 "grid step of each other. " if close else "")
            + (f"{LABEL[leader]} keeps the highest median lowest rope angle at {len(top[leader])} of {n_points} grid "
               "points of both axes. " if leader else "")
            + "Each envelope value is the last grid value at which all flights succeeded; see \"What the numbers can "
              "say\" for what that proves.", ""]
    return out


def comparison(summary: dict, modes: list[str]) -> list[str]:
    out = ["## The configurations compared", ""]
    for label in sorted({lb for s in summary.values() for lb in s}):
        vals = {m: summary[m][label][0] for m in modes if label in summary[m]}
        known = {m: (-math.inf if v is None else v) for m, v in vals.items()}
        order = sorted(known, key=lambda m: -known[m])
        if len(set(known.values())) == 1:
            out.append(f"On the `{label}` axis all configurations reach the same grid value "
                       f"({'none' if vals[order[0]] is None else f'{vals[order[0]]:g} m/s'}): the grid does not "
                       "separate them.")
        else:
            groups = []
            for m in order:
                if groups and known[groups[-1][0]] == known[m]:
                    groups[-1].append(m)
                else:
                    groups.append([m])
            out.append(f"On the `{label}` axis the envelopes rank " + " > ".join(
                " = ".join(LABEL[m] for m in g) + f" ({'below the grid' if vals[g[0]] is None else f'{vals[g[0]]:g} m/s'})"
                for g in groups) + ".")
    out.append("")
    return out


def physics(run_: dict, rows: list[dict], summary: dict, modes: list[str]) -> list[str]:
    """Why: the static tilt of the rope in a steady relative wind, against the envelope found."""
    import tempfile
    vehicle_text = rows[0]["file_vehicle"]
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(vehicle_text)
    flight_h, rope = 15.0, 5.0               # the digital-8's height (missions/digital8.plan), the rope's rest length
    st = static_tilt_airspeed(fh.name, flight_h + rope)
    Path(fh.name).unlink(missing_ok=True)
    scenario = run_.get("scenario") or {}
    steady = scenario.get("steady", {})
    factor = 1.0
    if steady.get("profile") == "log":
        z0, href = steady["roughness_length_m"], steady["reference_height_m"]
        factor = math.log((flight_h + rope) / z0) / math.log(href / z0)
    v_ref = st["airspeed_m_s"] / factor
    out = ["## Why", "",
           f"The balloon is held up by its net lift, {st['lift_N']:.3f} N at the flight height (eqs. 43-44, density "
           f"{st['rho']:.4f} kg/m^3), and pushed sideways by its drag, 0.5 rho |C_D| S v^2 (eq. 45) with v the air's speed "
           f"relative to it. Held still, its rope leans to gamma = atan(L / D), which reaches {NEVER_EXCEED_GAMMA_DEG:g} deg at "
           f"a relative air speed of {st['airspeed_m_s']:.1f} m/s; the vehicle tilts against the pull and its own drag "
           f"(eq. 41) by another {st['vehicle_tilt_deg']:.1f} deg at that speed, which the body-frame angle of eq. (15) "
           "loses too. "
           + (f"With the log profile the balloon ({flight_h + rope:g} m up) sees {factor:.2f} x the wind at "
              f"{steady.get('reference_height_m', 10):g} m, so that speed is a reference-height wind of {v_ref:.1f} m/s. "
              if factor != 1.0 else "")
           + "The maneuver adds the vehicle's own speed (3 m/s on the legs) and its accelerations to the "
             "relative wind, and the balloon swings past its static angle after every change of the command.", ""]
    steady_env = {m: summary.get(m, {}).get("steady", (None, None))[0] for m in modes}
    passed = {m: v for m, v in steady_env.items() if v is not None}
    if passed:
        top = max(passed.values())
        best = [m for m in modes if passed.get(m) == top]
        gap = v_ref - top
        if abs(gap - MANEUVER_SPEED_M_S) <= 1.0:
            why = f"about the {MANEUVER_SPEED_M_S:g} m/s of the maneuver."
        elif gap > MANEUVER_SPEED_M_S:
            why = (f"more than the {MANEUVER_SPEED_M_S:g} m/s of the maneuver: the balloon's swings after the "
                   "maneuver's turns and stops take the rest.")
        else:
            why = f"less than the {MANEUVER_SPEED_M_S:g} m/s of the maneuver."
        out.append(f"Measured, the largest steady envelope is {top:g} m/s at the reference height "
                   f"({', '.join(LABEL[m] for m in best)}), {gap:.1f} m/s below the static {v_ref:.1f} m/s: " + why)
        out.append("")
    gust_env = {m: summary.get(m, {}).get("gust", (None, None))[0] for m in modes}
    pairs = [(m, steady_env.get(m), gust_env.get(m)) for m in modes if steady_env.get(m) is not None
             and gust_env.get(m) is not None]
    if pairs:
        same = [m for m, a, b in pairs if a == b]
        lengths = [json.loads(r["flight_json"])["inputs"].get("scenario.gusts.0.length_m") for r in rows
                   if r["sweep"] == "gust"]
        lengths = [x for x in lengths if x is not None]
        swing = 2 * math.pi * math.sqrt(st["rope_m"] * st["balloon_mass_kg"] / st["lift_N"])
        dur = (f"lasts 2 d_m / V, {2 * min(lengths) / MANEUVER_SPEED_M_S:.0f}-{2 * max(lengths) / MANEUVER_SPEED_M_S:.0f} s "
               f"for the dispersed d_m = {min(lengths):.0f}-{max(lengths):.0f} m at V = {MANEUVER_SPEED_M_S:g} m/s (the "
               f"scenario's reference airspeed without a mean wind), against a swing of the balloon on its rope of "
               f"~{swing:.0f} s (2 pi sqrt(l0 m_Bal / L), the net lift as the restoring force)" if lengths else "")
        out.append("A 1-cosine gust adds up to its amplitude to the relative wind; it " + dur + ": "
                   + ("the gust envelope equals the steady one for " + ", ".join(LABEL[m] for m in same) if same else
                      "the gust and steady envelopes differ")
                   + " (" + ", ".join(f"{LABEL[m]} {a:g} m/s steady, {b:g} m/s gust" for m, a, b in pairs) + ").")
        out.append("")
    return out
