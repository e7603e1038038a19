"""The campaign's HTML report: summary table, metric distributions per group,
and the worst runs' time histories. It only reads results (:mod:`.results`)
and the runs' logs; the runner makes sure the worst runs have one."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from auvrig.shared.runlog import read_run  # noqa: E402
from auvrig.shared.safefile import write_regular  # noqa: E402

from ..figures import as_drawn, near_north, save, signal_units  # noqa: E402
from ..templates import render  # noqa: E402
from .results import Outcome, group_of, worst_rows  # noqa: E402


def _label(camp, g: tuple) -> str:
    parts = []
    for k, v in zip(camp.group_by, g, strict=True):
        # the parameter's whole name ("disturbance.enabled"), without the axis kind
        # ("set:"): two blocks' "enabled" must not read alike
        parts.append(f"{k.split(':', 1)[-1]}={v}")
    return ", ".join(parts) or "all"


def distributions_figure(o: Outcome, path: Path) -> Path | None:
    """Each numeric metric's values per group (a box and every run as a dot), its
    criterion's bounds drawn and named, a group without a value said so; the groups
    named once, under the last panel, one setting a line."""
    camp = o.campaign
    numeric = [m for m in camp.metrics if not m.is_flag]
    if not numeric or not o.rows:
        return None
    groups: dict[tuple, list[dict]] = {}
    for r in o.rows:
        if r["status"] != "error":
            groups.setdefault(group_of(camp, r), []).append(r)
    keys = list(groups)
    names = [_label(camp, k).replace(", ", "\n") for k in keys]
    lines = max(n.count("\n") + 1 for n in names)
    fig, axes = plt.subplots(len(numeric), 1, figsize=(max(6.0, 1.6 * len(keys) + 1.5),
                             1.9 * len(numeric) + 0.5 + 0.15 * lines), squeeze=False,
                             sharex=True, constrained_layout=True)
    for a, m in zip(axes[:, 0], numeric, strict=True):
        data = [[r["metrics"].get(m.name) for r in groups[k]] for k in keys]
        data = [[v for v in d if v is not None] or [math.nan] for d in data]
        a.boxplot(data, whis=(0, 100), showfliers=False)
        for i, d in enumerate(data, 1):  # every run as a dot beside its box
            a.plot(np.full(len(d), i) + np.linspace(-0.15, 0.15, len(d)), d, ".", ms=3,
                   color="C0", alpha=0.5)
            if all(math.isnan(v) for v in d):
                a.text(i, 0.5, f"no value\nin {len(groups[keys[i - 1]])} runs", ha="center",
                       va="center", fontsize=7, color="0.4",
                       transform=a.get_xaxis_transform())
        unit = f" {m.units}" if m.units else ""
        for bound, word in ((m.max, "max"), (m.min, "min")):
            if bound is not None:
                a.axhline(bound, color="C3", ls="--", lw=0.8)
                a.annotate(f"{word} {bound:g}{unit}", (1.0, bound),
                           xycoords=("axes fraction", "data"), xytext=(-3, 2),
                           textcoords="offset points", ha="right", va="bottom",
                           fontsize=7, color="C3")
        a.set_ylabel(f"{m.name}" + (f" ({m.units})" if m.units else ""), fontsize=8)
    axes[-1, 0].set_xticks(range(1, len(keys) + 1))
    axes[-1, 0].set_xticklabels(names, fontsize=7)
    fig.suptitle(f"{camp.name}: each metric per group ({len(o.rows)} runs; dots: runs, "
                 "boxes: quartiles, whiskers: the range)", fontsize=10)
    return save(fig, path, 90)


def _scaled(k: str, v) -> str:
    """An override as a label says it: a scale factor as ``x1.1``."""
    name = k.split(":", 1)[-1]
    if k.startswith("scale:"):
        return f"{name} x{v:g}"
    return f"{name} {v:.4g}" if isinstance(v, float) else f"{name}={v}"


def _worst_unit(camp) -> str:
    """The unit of the metric the worst runs are chosen by (" deg"; "" without one)."""
    m = next((x for x in camp.metrics if x.name == camp.worst_by), None)
    return f" {m.units}" if m is not None and m.units else ""


def _run_label(camp, r: dict, rows: list[dict]) -> str:
    """What tells a worst run from the others drawn: its metric's value, its group and
    the overrides that differ between the runs drawn (a Monte-Carlo draw by its
    number)."""
    v = r["metrics"].get(camp.worst_by)
    unit = _worst_unit(camp)
    parts = [f"run {r['run']}: {camp.worst_by} " +
             (f"{v:.3g}{unit}" if isinstance(v, float) else str(v))]
    group = _label(camp, group_of(camp, r))
    if group != "all":
        parts.append(group)
    over = r.get("overrides", {})
    if "draw" in over:
        parts.append(f"draw {over['draw']}")
    else:
        differ = [k for k in over if k not in camp.group_by and
                  len({repr(x.get("overrides", {}).get(k)) for x in rows}) > 1]
        parts += [_scaled(k, over[k]) for k in differ[:3]]
    return "; ".join(parts)


def worst_figure(o: Outcome, rows: list[dict], path: Path) -> Path | None:
    """The worst runs' report signals against time, each run labelled with what tells
    it from the others drawn (its value, its overrides), in a line style of its own so
    runs that coincide are still seen as several; headings unwrapped on one branch."""
    camp = o.campaign
    if not rows or not camp.report_signals:
        return None
    sigs = camp.report_signals
    fig, axes = plt.subplots(len(sigs), 1, figsize=(9, 1.9 * len(sigs) + 1.2), sharex=True,
                             squeeze=False, constrained_layout=True)
    units: dict[str, str] = {}
    starts: dict[str, float | None] = {}
    styles = ["-", "--", "-.", ":"]
    drawn = 0
    for r in rows:
        if not r.get("log"):
            continue  # no history of this run (it could not be made again)
        try:
            log = read_run(r["log"])
        except Exception:  # noqa: BLE001 (a missing history leaves the rest of the report)
            continue
        units.update(signal_units(log))
        lab = _run_label(camp, r, rows)
        for a, s in zip(axes[:, 0], sigs, strict=True):
            if s in log.signals:
                # every run's heading on the first one's branch (either side of north),
                # the first one's about north from 0 (not 360)
                raw = log.signal(s)
                y = as_drawn(s, raw, starts.get(s, near_north(s, raw)))
                starts.setdefault(s, float(y[0]) if y.size else None)
                a.plot(log.t_s, y, lw=1.2, ls=styles[drawn % len(styles)], label=lab)
        drawn += 1
    for a, s in zip(axes[:, 0], sigs, strict=True):
        a.set_ylabel(f"{s} ({units[s]})" if units.get(s) else s, fontsize=8)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center",
               fontsize=7, ncols=1 if drawn > 2 else drawn)
    axes[-1, 0].set_xlabel("t (s)")
    unit = _worst_unit(camp).strip()
    fig.suptitle(f"{camp.name}: the {len(rows)} worst runs by {camp.worst_by}" +
                 (f" ({unit})" if unit else ""), fontsize=10)
    return save(fig, path, 90)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def write_report(o: Outcome) -> Path:
    camp, out = o.campaign, o.out_dir
    dist = distributions_figure(o, out / "distributions.png")
    worst = worst_rows(o)
    wfig = worst_figure(o, worst, out / "worst-runs.png")
    rows = []
    for s in o.summary:
        row = [_fmt(v) for v in s["group"].values()]
        row += [s["runs"], s["passed"], s["failed"], s["errors"]]
        for m in camp.metrics:
            st = s["metrics"][m.name]
            if m.is_flag:
                txt = f"{st['true']} yes / {st['false']} no"
            elif st.get("n"):
                txt = f"{st['mean']:.4g} \u00b1 {st['std']:.3g} [{st['max']:.4g}]"
                if st["missing"]:
                    txt += f" ({st['missing']} none)"
            else:
                txt = "-"
            row.append(txt)
        rows.append(row)
    errors = [r for r in o.rows if r["status"] == "error"]
    page = out / "report.html"
    write_regular(page, render(
        "campaign_report.html", name=camp.name, description=camp.description,
        model=camp.model.name, model_sha=camp.model.sha256[:12], cases=len(camp.cases),
        finished=len(o.rows), passed=sum(r["status"] == "passed" for r in o.rows),
        criteria=[{"name": m.name, "kind": m.kind, "signal": m.signal,
                   "reference": m.reference,
                   "max": None if m.max is None else _fmt(m.max),
                   "min": None if m.min is None else _fmt(m.min),
                   "expect": None if m.expect is None else str(m.expect).lower()}
                  for m in camp.metrics],
        group_by=list(camp.group_by),
        metric_heads=[m.name + (f" ({m.units})" if m.units else "") for m in camp.metrics],
        rows=rows, distributions=dist.name if dist else None,
        worst=[{"run": r["run"], "group": _label(camp, group_of(camp, r)), "seed": r["seed"],
                "value": _fmt(r["metrics"].get(camp.worst_by))} for r in worst],
        worst_by=camp.worst_by, worst_figure=wfig.name if wfig else None,
        errors=[{"run": r["run"], "error": str(r["error"])} for r in errors[:20]]).encode())
    return page
