"""Campaign scale: runs per second for many short runs, on each executor.

A Monte-Carlo campaign of the fin loop (model ``fin-control``, SMC, the 2 Hz
disturbance on, servo K_m and tau_m each uniform within +-10 %), ``--runs``
runs (default 2000) of ``--duration`` s (default 10 s, 1001 ticks), executed
side by side in one invocation by

- ``local_1``: one local worker (in this process), every run logged to MCAP,
  read back and scored;
- ``local_2``: two local worker processes, the same;
- ``batch``: the batch path in this process (one group, stepped together,
  scored in memory on what each log would hold);
- ``plain_2``: two plain processes (no Dask), each stepping half the batch
  groups, with one BLAS thread each as Dask's workers have: the most this
  machine's two cores give the batch path, the ceiling of the Dask ratio
  (``plain_2_over_batch``);
- ``dask_1``, ``dask_2``: a ``distributed.LocalCluster`` of 1 and 2 worker
  processes on loopback (started before the clock starts, as a user's cluster
  is), the runs sent as chunks of the batch path.

Each figure is runs per second over the whole campaign (results files and
report excluded: the report would be the same for all); the batch and Dask
figures are medians of ``--repeat`` campaigns, run in turn (batch, dask_1,
dask_2, and again), so that a drift of the machine's load hits all three alike
(the local ones, slow, run once). ``speedup_*`` are ratios to ``local_1``;
``dask_2_over_batch`` is the median over the repeats of the Dask cluster's rate
over the batch path's in the same repeat (goal: at least 1.6), with its
``_min`` and ``_max``. At ``--duration 1`` a 2000-run campaign is about 0.1 s of
work on the batch path, near a cluster's fixed cost of sending and gathering
(about 0.05 s here): the ratio then measures Dask's overhead, not its scaling.
``identical_*`` says whether every run's metrics equal ``local_1``'s bit for
bit (the batch path's with ``--no-local``). ``dask_fixed_s`` and ``dask_work_s`` fit the two
Dask walls as ``fixed + work / workers`` (what does not shrink with more
workers: connecting, sending chunks, gathering; and what does), and
``dask_N_projected_runs_per_s`` extrapolate that to more workers of this speed.

``small_local_1_s`` and ``small_batch_s``: the whole command ``auvrig campaign
run`` (a fresh process each, medians of ``--repeat``) for a small campaign, 12
runs of 3 s of the pool test, on one local process and on the batch path.
``shipped_batch_s``, ``shipped_dask_local_2_s`` and ``shipped_local_1_s``: the same
for the shipped ``paper-pool-robustness`` (40 runs of 70 s) with ``--batch``, ``--dask
local:2`` and ``--workers 1``, once each.

    python benchmarks/campaign_scale.py [--runs 2000] [--duration 10] [--repeat 3]
        [--no-dask] [--no-local] [--no-shipped] [--json FILE|-]
"""

from __future__ import annotations

import contextlib
import multiprocessing
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from _report import emit, parser

from auvrig.host.campaign import parse_campaign
from auvrig.host.campaign.execute import (
    MAX_BATCH,
    BatchExecutor,
    DaskExecutor,
    LocalExecutor,
    batch_groups,
    one_blas_thread_in_children,
    run_batch,
)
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


#: the shipped campaign whose whole commands are timed (``shipped_*_s``)
SHIPPED = "paper-pool-robustness"

SMALL = """
[campaign]
name = "small"
model = "paper-pool"
seed = 5
[montecarlo]
runs = 12
[montecarlo.draw]
"vehicle.X_uu" = { dist = "uniform", low = 0.9, high = 1.1, relative = true }
"vehicle.N_rr" = { dist = "uniform", low = 0.9, high = 1.1, relative = true }
[[scenario]]
name = "short"
duration_s = 3.0
[[metric]]
name = "u_final"
kind = "final"
signal = "u_mps"
"""


def campaign_command_s(tmp: Path, option: str, repeat: int, campaign: str | None = None
                    ) -> float:
    """Wall time of ``auvrig campaign run`` for :data:`SMALL` (or the shipped
    ``campaign``), a fresh process each, median of ``repeat``."""
    path = tmp / "small.toml"
    path.write_text(SMALL)
    exe = Path(sys.executable).with_name("auvrig")
    walls = []
    for i in range(max(1, repeat)):
        t0 = time.perf_counter()
        done = subprocess.run([str(exe), "campaign", "run", campaign or str(path),
                               *option.split(), "--out",
                               str(tmp / f"{campaign or 'small'}-{option.strip('-')}-{i}")],
                              capture_output=True)
        if done.returncode not in (0, 3):  # 3: a criterion failed, the runs went
            raise SystemExit(done.stderr.decode()[-500:])
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


class PlainPair:
    """Two plain worker processes (no Dask), each stepping half the campaign's batch
    groups: what this machine's two cores give the batch path at best, the ceiling
    of ``dask_2_over_batch``."""

    def __init__(self, pool):
        self.pool = pool

    def run(self, jobs, log_dir, on_done) -> None:
        groups = batch_groups(jobs, MAX_BATCH)
        for fut in [self.pool.submit(run_groups, groups[k::2]) for k in (0, 1) if groups[k:]]:
            for res in fut.result():
                on_done(res)


def run_groups(groups) -> list[dict]:
    """The batch path on ``groups`` (:func:`batch_groups`' groups), one after another."""
    return [r for g in groups for r in run_batch(g)]


def main(argv=None) -> int:
    ap = parser(__doc__, runs=2000, duration=10.0, repeat=3)
    ap.add_argument("--no-dask", action="store_true", help="skip the LocalCluster figures")
    ap.add_argument("--no-shipped", action="store_true",
                    help="skip timing the shipped campaign's whole commands")
    ap.add_argument("--no-local", action="store_true",
                    help="skip the (slow) local executors: results are then checked "
                         "against the batch path's, and speedups are not printed")
    a = ap.parse_args(argv)
    camp = parse_campaign(CAMPAIGN.format(runs=a.runs, duration=a.duration), "scale.toml")
    jobs = jobs_for(camp, camp.cases)
    fig: dict[str, float | bool] = {"runs": a.runs, "duration_s": a.duration}
    out: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not a.no_local:
            fig["local_1_runs_per_s"], out["local_1"] = timed(LocalExecutor(1), jobs,
                                                              tmp / "l1")
            fig["local_2_runs_per_s"], out["local_2"] = timed(LocalExecutor(2), jobs,
                                                              tmp / "l2")
        # batch, dask_1 and dask_2 in turn, repeat after repeat: a drift of the
        # machine's load hits all three alike, and each repeat gives its own ratio
        execs = {"batch": BatchExecutor()}
        with contextlib.ExitStack() as stack:
            one_blas_thread_in_children()  # as Dask's workers and the local executor's
            pool = stack.enter_context(ProcessPoolExecutor(
                2, mp_context=multiprocessing.get_context("spawn")))
            execs["plain_2"] = PlainPair(pool)
            timed(execs["plain_2"], jobs[:100], tmp / "warm0")  # import and compile
            if not a.no_dask:
                from distributed import LocalCluster

                for n in (1, 2):
                    cluster = stack.enter_context(LocalCluster(
                        n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address="127.0.0.1:0", scheduler_port=0))
                    execs[f"dask_{n}"] = ex = DaskExecutor(cluster.scheduler_address)
                    timed(ex, jobs[:50], tmp / f"warm{n}")  # workers import and compile
            rates: dict[str, list[float]] = {k: [] for k in execs}
            for _ in range(max(1, a.repeat)):
                for name, ex in execs.items():
                    rate, out[name] = timed(ex, jobs, tmp / name)
                    rates[name].append(rate)
        for name, r in rates.items():
            fig[f"{name}_runs_per_s"] = statistics.median(r)
        for name in ("plain_2", "dask_2"):
            if name in rates:
                ratios = [d / b for d, b in zip(rates[name], rates["batch"], strict=True)]
                fig[f"{name}_over_batch"] = statistics.median(ratios)
                fig[f"{name}_over_batch_min"] = min(ratios)
                fig[f"{name}_over_batch_max"] = max(ratios)
        fig["small_local_1_s"] = campaign_command_s(tmp, "--workers 1", a.repeat)
        fig["small_batch_s"] = campaign_command_s(tmp, "--batch", a.repeat)
        if not a.no_shipped:  # the shipped 40 runs of 70 s, once each (a minute in all)
            for name, option in (("batch", "--batch"), ("dask_local_2", "--dask local:2"),
                                 ("local_1", "--workers 1")):
                if a.no_dask and name.startswith("dask") or a.no_local and name == "local_1":
                    continue
                fig[f"shipped_{name}_s"] = campaign_command_s(tmp, option, 1, SHIPPED)
    first = "batch" if a.no_local else "local_1"
    ref = {r["key"]: (r["status"], r["metrics"]) for r in out[first]}
    for name, results in out.items():
        if name != first:
            fig[f"identical_{name}"] = all(ref[r["key"]] == (r["status"], r["metrics"])
                                           for r in results)
    for k in ("local_2", "batch", "dask_1", "dask_2"):
        if f"{k}_runs_per_s" in fig and "local_1_runs_per_s" in fig:
            fig[f"speedup_{k}"] = fig[f"{k}_runs_per_s"] / fig["local_1_runs_per_s"]
    if "dask_2_runs_per_s" in fig:
        w1, w2 = a.runs / fig["dask_1_runs_per_s"], a.runs / fig["dask_2_runs_per_s"]
        work = max(2.0 * (w1 - w2), 1e-9)        # wall(N) = fixed + work / N
        fixed = max(w1 - work, 0.0)
        fig["dask_fixed_s"], fig["dask_work_s"] = fixed, work
        for n in (4, 8, 16):
            fig[f"dask_{n}_projected_runs_per_s"] = a.runs / (fixed + work / n)
    emit(fig, a.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
