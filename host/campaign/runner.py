"""Running a campaign: resume, progress, results files, summary, report.

The results folder (``--out``, default ``campaign-<name>``) holds

- ``runs.jsonl``: one line per finished run, appended as each finishes (the
  resume record: a rerun skips every run whose key is in it);
- ``logs/<key>.mcap``: each run's log;
- ``results.csv`` and ``results.json``: one row per run (overrides, seed,
  metrics, pass/fail, log path);
- ``summary.json``: per group, counts and each metric's distribution;
- ``report.html`` with its figures.

A run's key is a hash of the model, its overrides, duration and seed, so a
changed campaign reruns only what changed. A run that errored is retried on
the next invocation; one that failed a criterion is a result and is kept.
If only the metrics changed, kept runs are rescored from their logs.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.runlog import read_run
from auvrig.shared.safefile import open_text_regular, write_regular

from .execute import Job, run_offline_job
from .metrics import Trace, score
from .report import write_report
from .results import Outcome, row_of, summarise, worst_rows
from .spec import Campaign, RunCase


def jobs_for(camp: Campaign, cases: list[RunCase]) -> list[Job]:
    m = camp.model
    return [Job(key=c.key(m.sha256), index=c.index, model_text=m.source_text,
                model_source=m.source_name, values=dict(c.values), scales=dict(c.scales),
                duration_s=c.duration_s, seed=c.seed, metrics=tuple(camp.metrics))
            for c in cases]


def read_record(path: Path) -> dict[str, dict[str, Any]]:
    """The runs already finished, by key (the last line of a key wins; a torn
    last line from an interrupted write is ignored)."""
    done: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and "key" in row:
            done[row["key"]] = row
    return done


def run_campaign(camp: Campaign, executor, out_dir: Path | None = None,
                 progress: bool | None = None, fresh: bool = False,
                 on_result: Callable[[dict], None] | None = None) -> Outcome:
    """Run every case not already in the record; write the results files.

    ``progress``: a tqdm bar on stderr (None: only when stderr is a terminal).
    ``fresh`` forgets the record and reruns everything. KeyboardInterrupt stops
    the executor; what finished is kept and the result says ``interrupted``.
    """
    out_dir = Path(out_dir or f"campaign-{camp.name}")
    log_dir = out_dir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    record_path = out_dir / "runs.jsonl"
    if fresh and record_path.exists():
        record_path.unlink()
    record = read_record(record_path)
    jobs = jobs_for(camp, camp.cases)
    msha = camp.metrics_sha256
    by_key: dict[str, dict[str, Any]] = {}
    todo, rescored, skipped = [], 0, 0
    with open(record_path, "a") as rec:
        if record_path.stat().st_size and not _ends_with_newline(record_path):
            rec.write("\n")  # a torn last line from an interrupted write stays on its own
        def keep(res: dict[str, Any]) -> None:
            res["metrics_sha256"] = msha
            rec.write(json.dumps(res, default=_plain) + "\n")
            rec.flush()
            by_key[res["key"]] = res

        for job in jobs:
            old = record.get(job.key)
            if old is None or old.get("status") == "error":
                todo.append(job)
            elif old.get("metrics_sha256") == msha:
                by_key[job.key] = old
                skipped += 1
            elif old.get("log") and Path(old["log"]).exists():
                keep(_rescore(old, job))
                rescored += 1
            else:
                todo.append(job)
        bar = _bar(len(jobs), len(jobs) - len(todo), progress, camp.name)
        failed = [sum(r["status"] != "passed" for r in by_key.values())]

        def done(res: dict[str, Any]) -> None:
            keep(res)
            failed[0] += res["status"] != "passed"
            if bar is not None:
                bar.set_postfix_str(f"failed {failed[0]}", refresh=False)
                bar.update(1)
            if on_result is not None:
                on_result(res)

        interrupted = False
        try:
            if todo:
                executor.run(todo, log_dir, done)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if bar is not None:
                bar.close()
    rows = [row_of(camp, c, by_key[j.key]) for c, j in zip(camp.cases, jobs, strict=True)
            if j.key in by_key]
    outcome = Outcome(camp, out_dir, rows, summarise(camp, rows), ran=len(todo),
                      skipped=skipped, rescored=rescored, interrupted=interrupted)
    outcome.files = write_results(outcome)
    return outcome


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as fh:
        fh.seek(-1, 2)
        return fh.read(1) == b"\n"


def _bar(total: int, initial: int, progress: bool | None, name: str):
    import sys

    if progress is False or (progress is None and not sys.stderr.isatty()):
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=name, unit="run", file=sys.stderr,
                dynamic_ncols=True, postfix="failed 0")


def _rescore(old: dict[str, Any], job: Job) -> dict[str, Any]:
    tr = Trace.from_log(read_run(old["log"]), job.duration_s)
    values, failed = score(tr, list(job.metrics))
    return {**old, "metrics": values, "failed": failed,
            "status": "failed" if failed else "passed"}


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not JSON: {v!r}")


def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def write_results(o: Outcome) -> dict[str, Path]:
    camp, out = o.campaign, o.out_dir
    label_keys = list(dict.fromkeys(k for r in o.rows for k in r["overrides"]))
    metric_names = [m.name for m in camp.metrics]
    files = {"record": out / "runs.jsonl"}
    path = out / "results.csv"
    with open_text_regular(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "key", "scenario", *label_keys, "seed", "status", "failed",
                    *metric_names, "log", "executor", "error"])
        for r in o.rows:
            w.writerow([r["run"], r["key"], r["scenario"],
                        *(_csv_value(r["overrides"].get(k)) for k in label_keys),
                        r["seed"], r["status"], ";".join(r["failed"]),
                        *(_csv_value(r["metrics"].get(n)) for n in metric_names),
                        r["log"] or "", r["executor"] or "", r["error"] or ""])
    files["csv"] = path
    doc = {"campaign": camp.name, "model": camp.model.name, "model_sha256": camp.model.sha256,
           "metrics": [m.as_dict() for m in camp.metrics], "runs": o.rows}
    files["json"] = _dump(out / "results.json", doc)
    files["summary"] = _dump(out / "summary.json", {
        "campaign": camp.name, "runs": len(camp.cases), "finished": len(o.rows),
        "passed": sum(r["status"] == "passed" for r in o.rows),
        "failed": sum(r["status"] == "failed" for r in o.rows),
        "errors": sum(r["status"] == "error" for r in o.rows),
        "group_by": camp.group_by, "groups": o.summary})
    try:
        _log_worst_runs(o)
        files["report"] = write_report(o)
    except AuvrigError as exc:  # the numbers stand without the figures
        files["report_error"] = Path(str(exc))
    return files


def _log_worst_runs(o: Outcome) -> None:
    """The report draws the worst runs' time histories: runs made without a log (the
    batch path keeps none) are made again offline, with one, into ``logs/``."""
    for row in worst_rows(o):
        if row.get("log") and Path(row["log"]).exists():
            continue
        job = jobs_for(o.campaign, [o.campaign.cases[row["run"]]])[0]
        res = run_offline_job(job, str(o.out_dir / "logs"))
        if res["status"] != "error":
            row["log"] = res["log"]


def _dump(path: Path, doc) -> Path:
    write_regular(path, (json.dumps(doc, indent=2, default=_plain, allow_nan=False)
                         + "\n").encode())
    return path
