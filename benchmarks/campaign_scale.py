"""Campaign scale: runs per second for many short runs, on each executor.

A Monte-Carlo campaign of the fin loop (model ``fin-control``, SMC, the 2 Hz
disturbance on, servo K_m and tau_m each uniform within +-10 %), ``--runs``
runs (default 1000) of ``--duration`` s (default 1 s, 101 ticks), executed
side by side in one invocation by

- ``local_1``: one local worker (in this process), every run logged to MCAP,
  read back and scored;
- ``local_2``: two local worker processes, the same;
- ``dask_2``: a 2-worker ``distributed.LocalCluster`` on loopback (logs sent
  back to the host with the results);
- ``batch``: the numpy batch path (all runs stepped together, scored in memory).

Each figure is runs per second over the whole campaign (results files and
report excluded: the report would be the same for all). ``speedup_*`` are
ratios to ``local_1`` measured in the same invocation.

    python benchmarks/campaign_scale.py [--runs 1000] [--duration 1] [--json FILE|-]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from _report import emit, parser

from auvrig.host.campaign import parse_campaign
from auvrig.host.campaign.execute import BatchExecutor, DaskExecutor, LocalExecutor
from auvrig.host.campaign.runner import jobs_for

CAMPAIGN = """
[campaign]
name = "scale"
model = "fin-control"
seed = 11
[montecarlo]
runs = {runs}
[montecarlo.draw]
"servo.K_m" = {{ dist = "uniform", low = 0.9, high = 1.1, relative = true }}
"servo.tau_m_s" = {{ dist = "uniform", low = 0.9, high = 1.1, relative = true }}
[[scenario]]
name = "step"
duration_s = {duration}
[[metric]]
name = "sse_deg"
kind = "steady_state_error"
signal = "fin_rad"
reference = "fin_cmd_rad"
window_s = 0.3
scale = 57.29577951308232
[[metric]]
name = "overshoot_pct"
kind = "overshoot"
signal = "fin_rad"
reference = "fin_cmd_rad"
"""


def timed(executor, jobs, log_dir: Path) -> tuple[float, list[dict]]:
    results: list[dict] = []
    log_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    executor.run(jobs, log_dir, results.append)
    wall = time.perf_counter() - t0
    errors = [r["error"] for r in results if r["status"] == "error"]
    if errors or len(results) != len(jobs):
        raise SystemExit(f"runs failed: {errors[:1]}")
    return len(jobs) / wall, results


def main(argv=None) -> int:
    ap = parser(__doc__, runs=1000, duration=1.0)
    ap.add_argument("--no-dask", action="store_true", help="skip the LocalCluster figure")
    a = ap.parse_args(argv)
    camp = parse_campaign(CAMPAIGN.format(runs=a.runs, duration=a.duration), "scale.toml")
    jobs = jobs_for(camp, camp.cases)
    fig: dict[str, float] = {"runs": a.runs, "duration_s": a.duration}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fig["local_1_runs_per_s"], ref = timed(LocalExecutor(1), jobs, tmp / "l1")
        fig["local_2_runs_per_s"], _ = timed(LocalExecutor(2), jobs, tmp / "l2")
        if not a.no_dask:
            from distributed import LocalCluster

            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                              host="127.0.0.1", dashboard_address=None,
                              scheduler_port=0) as cluster:
                fig["dask_2_runs_per_s"], _ = timed(DaskExecutor(cluster.scheduler_address),
                                                    jobs, tmp / "d2")
        fig["batch_runs_per_s"], batch = timed(BatchExecutor(), jobs, tmp / "b")
    by_key = {r["key"]: r["metrics"]["sse_deg"] for r in ref}
    fig["batch_max_sse_diff_deg"] = max(abs(r["metrics"]["sse_deg"] - by_key[r["key"]])
                                        for r in batch)
    fig["batch_seconds_for_runs"] = a.runs / fig["batch_runs_per_s"]
    for k in ("local_2", "dask_2", "batch"):
        if f"{k}_runs_per_s" in fig:
            fig[f"speedup_{k}"] = fig[f"{k}_runs_per_s"] / fig["local_1_runs_per_s"]
    emit(fig, a.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
