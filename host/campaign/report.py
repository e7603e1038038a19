"""The campaign's HTML report: summary table, metric distributions per group,
and the worst runs' time histories. It only reads results (:mod:`.results`)
and the runs' logs; the runner makes sure the worst runs have one."""

from __future__ import annotations

import html
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from auvrig.shared.runlog import read_run  # noqa: E402
from auvrig.shared.safefile import write_regular  # noqa: E402

from ..figures import as_drawn, save  # noqa: E402
from .results import Outcome, group_of, worst_rows  # noqa: E402


def _label(camp, g: tuple) -> str:
    parts = []
    for k, v in zip(camp.group_by, g, strict=True):
        short = k.split(":", 1)[-1].rsplit(".", 1)[-1]
        parts.append(f"{short}={v}")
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
    for r in rows:
        if not r.get("log"):
            continue  # no history of this run (it could not be made again)
        try:
            log = read_run(r["log"])
        except Exception:  # noqa: BLE001 (a missing history leaves the rest of the report)
            continue
        lab = f"run {r['run']}: {_label(camp, group_of(camp, r))}"
        for a, s in zip(axes[:, 0], sigs, strict=True):
            if s in log.signals:
                a.plot(log.t_s, as_drawn(s, log.signal(s)), lw=1, label=lab)
    for a, s in zip(axes[:, 0], sigs, strict=True):
        a.set_ylabel(s, fontsize=8)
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
    metric_cols = [m for m in camp.metrics]
    head = "".join(f"<th>{html.escape(g)}</th>" for g in camp.group_by)
    head += "<th>runs</th><th>passed</th><th>failed</th><th>errors</th>"
    for m in metric_cols:
        unit = f" ({m.units})" if m.units else ""
        head += f"<th>{html.escape(m.name + unit)}<br><small>mean &plusmn; std [max]</small></th>"
    body = ""
    for s in o.summary:
        cells = "".join(f"<td>{html.escape(_fmt(v))}</td>" for v in s["group"].values())
        cells += f"<td>{s['runs']}</td><td>{s['passed']}</td><td>{s['failed']}</td>" \
                 f"<td>{s['errors']}</td>"
        for m in metric_cols:
            st = s["metrics"][m.name]
            if m.is_flag:
                txt = f"{st['true']} yes / {st['false']} no"
            elif st.get("n"):
                txt = f"{st['mean']:.4g} &plusmn; {st['std']:.3g} [{st['max']:.4g}]"
                if st["missing"]:
                    txt += f" ({st['missing']} none)"
            else:
                txt = "-"
            cells += f"<td>{txt}</td>"
        body += f"<tr>{cells}</tr>\n"
    crit = "".join(
        f"<li><code>{html.escape(m.name)}</code>: {html.escape(m.kind)}"
        f"{' of ' + html.escape(m.signal) if m.signal else ''}"
        f"{' against ' + html.escape(m.reference) if m.reference else ''}"
        f"{'; pass if <= ' + _fmt(m.max) if m.max is not None else ''}"
        f"{'; pass if >= ' + _fmt(m.min) if m.min is not None else ''}"
        f"{'; pass if ' + str(m.expect).lower() if m.expect is not None else ''}</li>"
        for m in camp.metrics)
    worst_list = "".join(
        f"<li>run {r['run']} ({html.escape(_label(camp, group_of(camp, r)))}, seed "
        f"{r['seed']}): {camp.worst_by} = {html.escape(_fmt(r['metrics'].get(camp.worst_by)))}"
        f"</li>" for r in worst)
    errors = [r for r in o.rows if r["status"] == "error"]
    err_list = "".join(f"<li>run {r['run']}: {html.escape(str(r['error']))}</li>"
                       for r in errors[:20])
    n_pass = sum(r["status"] == "passed" for r in o.rows)
    page = out / "report.html"
    write_regular(page, f"""<!doctype html>
<html><head><meta charset="utf-8"><title>auvrig campaign: {html.escape(camp.name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:1em auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:3px 6px;font-size:90%}}
</style></head><body>
<h1>Campaign {html.escape(camp.name)}</h1>
<p>{html.escape(camp.description)}</p>
<p>Model <code>{html.escape(camp.model.name)}</code> ({camp.model.sha256[:12]}),
{len(camp.cases)} runs: {len(o.rows)} finished, {n_pass} passed,
{len(o.rows) - n_pass} failed or errored.</p>
<h2>Criteria</h2><ul>{crit}</ul>
<h2>Summary per group</h2>
<table><tr>{head}</tr>
{body}</table>
{f'<h2>Distributions</h2><img src="{dist.name}" alt="metric distributions">' if dist else ''}
{f'<h2>Worst runs</h2><ul>{worst_list}</ul>' if worst else ''}
{f'<img src="{wfig.name}" alt="worst runs">' if wfig else ''}
{f'<h2>Errors</h2><ul>{err_list}</ul>' if errors else ''}
<p>One row per run: <a href="results.csv">results.csv</a>, <a href="results.json">results.json</a>;
per group: <a href="summary.json">summary.json</a>.</p>
</body></html>
""".encode())
    return page
