"""A campaign's results: one row per run, groups and their summary, the worst runs.

Both the runner (which makes the results) and the report (which only reads
them) use this module; neither imports the other's internals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .spec import Campaign, RunCase


@dataclass
class Outcome:
    """A campaign's results: ``rows`` (one per finished run, in run order), ``summary``
    (per group), how many runs ran, were skipped (already done) or rescored, and the
    files written."""

    campaign: Campaign
    out_dir: Path
    rows: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    ran: int
    skipped: int
    rescored: int
    interrupted: bool = False
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def n_failed(self) -> int:
        return sum(r["status"] != "passed" for r in self.rows)


def row_of(camp: Campaign, case: RunCase, res: dict[str, Any]) -> dict[str, Any]:
    return {"run": case.index, "key": res["key"], "scenario": case.scenario,
            "overrides": {k: v for k, v in case.labels.items() if k != "scenario"},
            "seed": case.seed, "status": res["status"], "failed": res.get("failed", []),
            "metrics": res.get("metrics", {}), "error": res.get("error"),
            "log": res.get("log"), "executor": res.get("executor"),
            "wall_s": res.get("wall_s")}


def group_of(camp: Campaign, row: dict[str, Any]) -> tuple:
    return tuple(row["scenario"] if g == "scenario" else row["overrides"].get(g)
                 for g in camp.group_by)


def summarise(camp: Campaign, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per group (``group_by``): runs, passed, failed, errors, each metric's spread."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(group_of(camp, r), []).append(r)
    out = []
    for g, members in groups.items():
        entry: dict[str, Any] = {
            "group": dict(zip(camp.group_by, g, strict=True)), "runs": len(members),
            "passed": sum(r["status"] == "passed" for r in members),
            "failed": sum(r["status"] == "failed" for r in members),
            "errors": sum(r["status"] == "error" for r in members), "metrics": {}}
        for m in camp.metrics:
            vals = [r["metrics"].get(m.name) for r in members if r["status"] != "error"]
            if m.is_flag:
                entry["metrics"][m.name] = {"true": sum(v is True for v in vals),
                                            "false": sum(v is False for v in vals)}
                continue
            x = np.array([v for v in vals if v is not None], float)
            entry["metrics"][m.name] = {
                "n": int(x.size), "missing": len(vals) - int(x.size),
                **({"mean": float(x.mean()), "std": float(x.std()), "min": float(x.min()),
                    "median": float(np.median(x)), "max": float(x.max())} if x.size else {})}
        out.append(entry)
    return out


def worst_rows(o: Outcome) -> list[dict]:
    camp = o.campaign
    if camp.worst_by is None or camp.worst_n == 0:
        return []
    m = next(x for x in camp.metrics if x.name == camp.worst_by)
    rows = [r for r in o.rows if r["status"] != "error"]
    if m.is_flag:
        bad = [r for r in rows if m.expect is not None and r["metrics"].get(m.name) is not
               m.expect]
        return bad[:camp.worst_n]
    # Worst = furthest past the bound the criterion sets (largest if no min is given).
    lower_is_better = m.min is None
    def badness(r):
        v = r["metrics"].get(m.name)
        if v is None:
            return math.inf
        return v if lower_is_better else -v
    return sorted(rows, key=badness, reverse=True)[:camp.worst_n]


