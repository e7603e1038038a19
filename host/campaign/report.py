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

from ..figures import as_drawn, save, signal_units  # noqa: E402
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
    camp = o.campaign
    numeric = [m for m in camp.metrics if not m.is_flag]
    if not numeric or not o.rows:
        return None
    groups: dict[tuple, list[dict]] = {}
    for r in o.rows:
        if r["status"] != "error":
            groups.setdefault(group_of(camp, r), []).append(r)
    keys = list(groups)
    fig, axes = plt.subplots(len(numeric), 1, figsize=(max(6.0, 0.7 * len(keys) + 3), 2.4 *
                             len(numeric) + 0.8), squeeze=False, constrained_layout=True)
    for a, m in zip(axes[:, 0], numeric, strict=True):
        data = [[r["metrics"].get(m.name) for r in groups[k]] for k in keys]
        data = [[v for v in d if v is not None] or [math.nan] for d in data]
        a.boxplot(data, showfliers=True)
        for i, d in enumerate(data, 1):  # every run as a dot beside its box
            a.plot(np.full(len(d), i) + np.linspace(-0.15, 0.15, len(d)), d, ".", ms=3,
                   color="C0", alpha=0.5)
        for bound in (m.max, m.min):
            if bound is not None:
                a.axhline(bound, color="C3", ls="--", lw=0.8)
        a.set_ylabel(f"{m.name}" + (f" ({m.units})" if m.units else ""), fontsize=8)
        a.set_xticks(range(1, len(keys) + 1))
        a.set_xticklabels([_label(camp, k) for k in keys], fontsize=7, rotation=20,
                          ha="right")
    fig.suptitle(f"{camp.name}: metric distributions per group")
    return save(fig, path, 90)


def worst_figure(o: Outcome, rows: list[dict], path: Path) -> Path | None:
    camp = o.campaign
    if not rows or not camp.report_signals:
        return None
    sigs = camp.report_signals
    fig, axes = plt.subplots(len(sigs), 1, figsize=(9, 1.9 * len(sigs) + 0.8), sharex=True,
                             squeeze=False, constrained_layout=True)
    units: dict[str, str] = {}
    starts: dict[str, float | None] = {}
    for r in rows:
        if not r.get("log"):
            continue  # no history of this run (it could not be made again)
        try:
            log = read_run(r["log"])
        except Exception:  # noqa: BLE001 (a missing history leaves the rest of the report)
            continue
        lab = f"run {r['run']}: {_label(camp, group_of(camp, r))}"
        units.update(signal_units(log))
        for a, s in zip(axes[:, 0], sigs, strict=True):
            if s in log.signals:
                # every run's heading on the first one's branch (either side of north)
                y = as_drawn(s, log.signal(s), starts.get(s))
                starts.setdefault(s, float(y[0]) if y.size else None)
                a.plot(log.t_s, y, lw=1, label=lab)
    for a, s in zip(axes[:, 0], sigs, strict=True):
        a.set_ylabel(f"{s} ({units[s]})" if units.get(s) else s, fontsize=8)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(f"{camp.name}: the {len(rows)} worst runs by {camp.worst_by}")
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
