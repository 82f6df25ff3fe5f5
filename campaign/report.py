"""vamex-campaign report: a results file -> report.md and PNGs, every verdict computed from its numbers.

Success (campaign.flight.success): the flight flew (status ok), gamma never fell below gamma_ne =
20 deg (Sect. 5) and it was not lost. Per configuration: the success rate with its Wilson 95 %
interval, the distribution of min gamma, the gamma(t) envelope (median, 5-95 %, of the per-interval
minima stored with each row), the rank correlation (Spearman) of min gamma with each input, and
the worst flights by id (replay them with vamex-campaign replay ID).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from sitl.results import LABEL, NEVER_EXCEED_GAMMA_DEG

from .stats import MIN_FLIGHTS_CORRELATION, spearman, spearman_p, wilson
from .store import read_results

N_WORST = 10
SIGNIFICANT_P = 0.01


def _label(mode: str) -> str:
    return LABEL.get(mode, mode)


def load(results) -> tuple[list[dict], list[str], dict]:
    t = read_results(results)
    meta = t.schema.metadata or {}
    inputs = json.loads(meta.get(b"vamex.inputs", b"[]"))
    rows = t.to_pylist()
    run_ = json.loads(rows[0]["run_json"]) if rows else {}
    return rows, inputs, run_


def rate_rows(rows: list[dict]) -> dict:
    k = sum(1 for r in rows if r["status"] == "ok" and r["success"])
    n = len(rows)
    lo, hi = wilson(k, n)
    return {"n": n, "k": k, "rate": k / n if n else math.nan, "lo": lo, "hi": hi,
            "errors": sum(1 for r in rows if r["status"] != "ok"),
            "lost": sum(1 for r in rows if r["status"] == "ok" and r["lost"])}


def by_mode(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r["mode"], []).append(r)
    return out


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def success_section(rows: list[dict]) -> list[str]:
    modes = by_mode(rows)
    stats = {m: rate_rows(rs) for m, rs in modes.items()}
    out = ["## Success per configuration", "",
           ("All sweep points pooled (per point: below). " if len({r["point"] for r in rows}) > 1 else "") +
           f"Success: the flight flew, gamma stayed >= {NEVER_EXCEED_GAMMA_DEG:g} deg (gamma_ne, Sect. 5) and it "
           "was not lost. Interval: Wilson score, 95 %.", "",
           "| configuration | flights | successes | rate | 95 % interval | lost | errors |", "|---|---|---|---|---|---|---|"]
    for m, s in stats.items():
        out.append(f"| {_label(m)} | {s['n']} | {s['k']} | {_pct(s['rate'])} | {_pct(s['lo'])} - {_pct(s['hi'])} | "
                   f"{s['lost']} | {s['errors']} |")
    out.append("")
    out += success_verdicts(stats)
    return out


def success_verdicts(stats: dict[str, dict]) -> list[str]:
    """Sentences from the rates: the best configuration, and whether the intervals separate it."""
    if not stats:
        return []
    top = max(s["rate"] for s in stats.values())
    tied = [m for m in stats if stats[m]["rate"] == top]
    best = max(tied, key=lambda m: stats[m]["lo"])
    s = stats[best]
    if len(tied) == len(stats) and len(stats) > 1:
        each = ", ".join(f"{_label(m)} {stats[m]['k']} of {stats[m]['n']}" for m in stats)
        return [f"All configurations have the same success rate, {_pct(top)} ({each}).", ""]
    out = [f"{' and '.join(_label(m) for m in tied)} {'has' if len(tied) == 1 else 'share'} the highest success "
           f"rate, {s['k']} of {s['n']} ({_pct(s['rate'])}, 95 % interval {_pct(s['lo'])} - {_pct(s['hi'])})."]
    for m, o in stats.items():
        if m in tied:
            continue
        if o["hi"] < s["lo"]:
            out.append(f"{_label(m)}'s {_pct(o['rate'])} lies below it with intervals apart: the difference is "
                       f"larger than the sampling error of {o['n']} and {s['n']} flights.")
        else:
            out.append(f"{_label(m)}'s {_pct(o['rate'])} lies within reach: the intervals overlap, so "
                       f"{o['n']} and {s['n']} flights do not separate the two.")
    return [" ".join(out), ""]


def gamma_section(rows: list[dict], fig_dir: Path, rel: str) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    modes = by_mode(rows)
    ok = {m: [r for r in rs if r["status"] == "ok"] for m, rs in modes.items()}
    out = ["## Lowest rope angle", "",
           "| configuration | lowest | 1 % | 5 % | median | flights below gamma_ne |", "|---|---|---|---|---|---|"]
    fig, ax = plt.subplots(figsize=(7, 4))
    all_g = np.concatenate([[r["min_gamma_deg"] for r in rs] for rs in ok.values() if rs] or [np.zeros(0)])
    bins = np.linspace(min(all_g.min(), NEVER_EXCEED_GAMMA_DEG - 5) if all_g.size else 0, all_g.max() + 1 if all_g.size else 90, 40)
    for m, rs in ok.items():
        g = np.array([r["min_gamma_deg"] for r in rs])
        if not g.size:
            continue
        ax.hist(g, bins=bins, histtype="step", linewidth=1.5, label=_label(m))
        q = np.percentile(g, [1, 5, 50])
        out.append(f"| {_label(m)} | {g.min():.1f} deg | {q[0]:.1f} deg | {q[1]:.1f} deg | {q[2]:.1f} deg | "
                   f"{int(np.sum(g < NEVER_EXCEED_GAMMA_DEG))} |")
    ax.axvline(NEVER_EXCEED_GAMMA_DEG, color="k", linestyle="--", linewidth=1, label="gamma_ne = 20 deg")
    ax.set_xlabel("min gamma over the flight [deg]")
    ax.set_ylabel("flights")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(fig_dir / "min_gamma_hist.png", dpi=110)
    plt.close(fig)
    out += ["", f"![min gamma histogram]({rel}/min_gamma_hist.png)", ""]
    # gamma(t) envelopes
    fig, ax = plt.subplots(figsize=(8, 4))
    for m, rs in ok.items():
        recs = [r["gamma_t"] for r in rs if r["gamma_t"]]
        if not recs:
            continue
        n = max(len(x) for x in recs)
        a = np.full((len(recs), n), np.nan)
        for i, x in enumerate(recs):
            a[i, :len(x)] = x
        dt = rs[0]["gamma_dt_s"]
        t = np.arange(n) * dt
        med = np.nanmedian(a, axis=0)
        lo, hi = np.nanpercentile(a, 5, axis=0), np.nanpercentile(a, 95, axis=0)
        line, = ax.plot(t, med, label=f"{_label(m)} median")
        ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.2, label=f"{_label(m)} 5-95 %")
    ax.axhline(NEVER_EXCEED_GAMMA_DEG, color="k", linestyle="--", linewidth=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("gamma [deg] (lowest per interval)")
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(fig_dir / "gamma_envelope.png", dpi=110)
    plt.close(fig)
    out += [f"![gamma(t) envelopes]({rel}/gamma_envelope.png)", ""]
    return out


def numeric_inputs(rows: list[dict], inputs: list[str]) -> list[str]:
    out = []
    for n in inputs:
        vals = [r.get(n) for r in rows]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals) and len(set(vals)) > 1:
            out.append(n)
    return out


def sensitivity(rows: list[dict], inputs: list[str]) -> dict[str, dict[str, tuple[float, float]]]:
    """{mode: {input: (rho, p)}} of min gamma against each numeric, varying input (ok flights)."""
    res = {}
    for m, rs in by_mode(rows).items():
        ok = [r for r in rs if r["status"] == "ok"]
        g = [r["min_gamma_deg"] for r in ok]
        res[m] = {}
        for n in numeric_inputs(ok, inputs):
            rho = spearman([r[n] for r in ok], g)
            res[m][n] = (rho, spearman_p(rho, len(ok)))
    return res


def sensitivity_section(rows: list[dict], inputs: list[str]) -> list[str]:
    sens = sensitivity(rows, inputs)
    names = sorted({n for s in sens.values() for n in s})
    if not names:
        return ["## Sensitivity", "", "No input varies: nothing to correlate.", ""]
    modes = list(sens)
    out = ["## Sensitivity of min gamma to each input", "",
           "Spearman rank correlation of min gamma with the input, over the flights of one configuration "
           f"(in brackets: two-sided p; |rho| counts as a finding at p < {SIGNIFICANT_P:g}).", "",
           "| input | " + " | ".join(_label(m) for m in modes) + " |", "|---|" + "---|" * len(modes)]
    for n in names:
        cells = []
        for m in modes:
            rho, p = sens[m].get(n, (math.nan, math.nan))
            cells.append("-" if not math.isfinite(rho) else f"{rho:+.2f} ({p:.1g})")
        out.append(f"| `{n}` | " + " | ".join(cells) + " |")
    out.append("")
    sentences = []
    for m in modes:
        found = {n: v for n, v in sens[m].items() if math.isfinite(v[1]) and v[1] < SIGNIFICANT_P}
        n_ok = sum(1 for r in rows if r["mode"] == m and r["status"] == "ok")
        if n_ok < MIN_FLIGHTS_CORRELATION:
            sentences.append(f"With {_label(m)}, {n_ok} flights are too few to correlate (fewer than "
                             f"{MIN_FLIGHTS_CORRELATION}).")
            continue
        if not found:
            sentences.append(f"With {_label(m)}, no input correlates with min gamma at p < {SIGNIFICANT_P:g}.")
            continue
        top = max(found, key=lambda n: abs(found[n][0]))
        rho = found[top][0]
        sentences.append(f"With {_label(m)}, min gamma depends most on `{top}` (rho = {rho:+.2f}: "
                         f"more of it, a {'higher' if rho > 0 else 'lower'} rope angle)"
                         + (f"; {len(found) - 1} other input(s) too." if len(found) > 1 else "."))
    out += [" ".join(sentences), ""]
    return out


def worst_section(rows: list[dict], inputs: list[str]) -> list[str]:
    ok = sorted((r for r in rows if r["status"] == "ok"), key=lambda r: r["min_gamma_deg"])[:N_WORST]
    shown = [n for n in inputs if any(r.get(n) is not None for r in ok)]
    out = [f"## The {len(ok)} flights with the lowest rope angle", "",
           "Fly one again: `vamex-campaign replay ID --results RESULTS.parquet` (add `--processes` for "
           "vamex-sim + vamex-fsw).", "",
           "| id | configuration | min gamma [deg] | lost | " + " | ".join(f"`{n}`" for n in shown) + " |",
           "|---|---|---|---|" + "---|" * len(shown)]
    for r in ok:
        vals = [(f"{r[n]:.4g}" if isinstance(r[n], float) else str(r[n])) for n in shown]
        out.append(f"| `{r['id']}` | {_label(r['mode'])} | {r['min_gamma_deg']:.1f} | {r['lost']} | " + " | ".join(vals) + " |")
    out.append("")
    errors = [r for r in rows if r["status"] != "ok"]
    if errors:
        kinds: dict[str, list[str]] = {}
        for r in errors:
            kinds.setdefault(r["error"].splitlines()[0][:200], []).append(r["id"])
        out += [f"## Flights that raised ({len(errors)})", "", "| error | flights | ids |", "|---|---|---|"]
        for msg, ids in kinds.items():
            out.append(f"| {msg.replace('|', '/')} | {len(ids)} | {', '.join(f'`{i}`' for i in ids[:5])}"
                       f"{' ...' if len(ids) > 5 else ''} |")
        out.append("")
    return out


def points_section(rows: list[dict]) -> list[str]:
    pts = sorted({(r["point"], r["sweep"]) for r in rows})
    if len(pts) <= 1:
        return []
    modes = list(by_mode(rows))
    out = ["## Success per sweep point", "", "| point | sweep | swept values | " + " | ".join(_label(m) for m in modes) + " |",
           "|---|---|---|" + "---|" * len(modes)]
    for p, label in pts:
        rs = [r for r in rows if r["point"] == p]
        swept = json.loads(rs[0]["flight_json"]).get("swept", {})
        cells = []
        for m in modes:
            s = rate_rows([r for r in rs if r["mode"] == m])
            cells.append(f"{s['k']}/{s['n']} ({_pct(s['lo'])} - {_pct(s['hi'])})")
        out.append(f"| {p} | {label} | {', '.join(f'{k} = {v}' for k, v in swept.items())} | " + " | ".join(cells) + " |")
    out.append("")
    return out


def write_report(results, out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, inputs, run_ = load(results)
    if not rows:
        raise ValueError(f"{results}: no rows")
    md = [f"# Campaign {rows[0]['campaign']}: {len(rows)} flights", "",
          f"Written by `vamex-campaign report` from `{Path(results).name}` (campaign digest `{rows[0]['digest']}`): "
          f"mission `{run_.get('mission_name')}`, {run_.get('t_end_s'):g} s, control at {run_.get('control_rate_hz'):g} Hz, "
          f"navigation on the {run_.get('navigation')}; configurations "
          f"{', '.join(_label(m) for m in by_mode(rows))}; inputs {', '.join(f'`{n}`' for n in inputs) or 'none'}.", ""]
    md += success_section(rows)
    md += points_section(rows)
    md += gamma_section(rows, out_dir, ".")
    md += sensitivity_section(rows, inputs)
    md += worst_section(rows, inputs)
    path = out_dir / "report.md"
    path.write_text("\n".join(md))
    return path
