"""Tuning speed: two gains of the pool test over Monte-Carlo draws, on the batch path.

``auvrig tune`` as a library call (the CLI's own steps: the start and each gain at
the ends of its range as one batch, the differential evolution, the check at the
best): the pool test (preset ``paper-pool``, the shipped ``paper-pool-robustness``
campaign: +-10 % in damping and added mass) with ``--draws`` draws (default 200),
tuning the heading hold's ``mission.hold_kp`` and ``mission.hold_kd`` for
``--generations`` generations of ``--popsize`` members per gain, the batches on
``--workers`` processes (default: one a core).

It prints the wall time of the whole tuning (goal, issue 28: under 60 s on 2
cores), the runs it made and the batch path's runs per second (each run 60 s of the
pool test at 100 Hz, 6001 ticks), the cost before and after, and ``repeatable``:
whether a second tuning with the same seed found the same values (common random
numbers make the cost deterministic; with ``--repeat 2`` the times are medians).

    python benchmarks/tune_speed.py [--draws 200] [--generations 6] [--popsize 5]
        [--workers 0] [--repeat 1] [--json FILE|-]
"""

from __future__ import annotations

import os
import statistics
import sys
import time

from _report import emit, parser

from auvrig.host.campaign import load_campaign
from auvrig.host.tune.objective import Aggregate, Objective
from auvrig.host.tune.search import Evaluator, insensitive, knobs_for, tune
from auvrig.shared.model import load_model

GAINS = ["mission.hold_kp", "mission.hold_kd"]


def one(args) -> tuple[float, dict]:
    t0 = time.perf_counter()
    camp = load_campaign("paper-pool-robustness", model=load_model("paper-pool"),
                         draws=args.draws)
    knobs = knobs_for(camp, GAINS, {})
    objective = Objective(camp.metrics, Aggregate("mean"))
    with Evaluator(camp, knobs, objective, workers=args.workers or os.cpu_count() or 1) as ev:
        if insensitive(ev):
            raise SystemExit("the pool test's cost does not depend on the gains")
        t = tune(ev, generations=args.generations, popsize=args.popsize, seed=1)
    return time.perf_counter() - t0, {"runs": t.runs, "runs_per_s": t.runs / t.sim_wall_s,
                                      "cost_before": t.cost_before, "cost_after": t.cost_after,
                                      "best": [float(v) for v in t.best]}


def main(argv=None) -> int:
    ap = parser(__doc__, draws=200, generations=6, popsize=5, workers=0, repeat=1)
    args = ap.parse_args(argv)
    walls, runs = [], []
    for _ in range(max(1, args.repeat)):
        wall, r = one(args)
        walls.append(wall)
        runs.append(r)
        print(f"tuned in {wall:.1f} s: {r['runs']} runs, {r['runs_per_s']:.0f} runs/s, cost "
              f"{r['cost_before']:.4g} -> {r['cost_after']:.4g}, best {r['best']}", flush=True)
    fig = {"draws": args.draws, "tune_wall_s": statistics.median(walls),
           "runs": runs[0]["runs"],
           "runs_per_s": statistics.median(r["runs_per_s"] for r in runs),
           "cost_before": runs[0]["cost_before"], "cost_after": runs[0]["cost_after"],
           "goal_s": 60.0}
    if len(runs) > 1:
        fig["repeatable"] = all(r["best"] == runs[0]["best"] for r in runs)
    emit(fig, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
