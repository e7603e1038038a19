"""`sysid discover` on blind cases: runs of the tests' own simulator, drawn at random.

Each case is drawn from ``--seed`` (a case's own seed, rate, noise, effects): every
library effect alone, random pairs and triples, runs with no effect, compass
glitches, high noise, a fin logged with noise, weak excitation, closed-loop runs,
dropped rows, 5-50 Hz, and disturbances and model errors no library effect
describes. The simulator is tests/own_sim.py, written from docs/model.md, not from
the engine discover uses.

Per class and overall it prints:
- ``right``: the effects named are the hidden ones, their key parameters within 15 %
  (a current's direction within 15 deg);
- ``wrong``: an effect named that is not there (on a disturbance or a model error:
  any effect named with verdict ``effects``; on a run with none: any verdict but
  ``none``);
- ``miss``: the hidden effects not all named, nothing wrong named (an honest miss:
  ``partial``, ``unexplained`` or ``insufficient``);
- ``alias``: a hidden effect not named, but stated as an alias of one named in its
  place ("cannot be told from"): the run cannot decide between them, and says so;
- ``decided.right_share``: ``right`` among the cases the run decides (not ``alias``);
- ``coverage``: the share of stated 95 % intervals that hold the true value (each
  interval that misses is printed under its case: truth, estimate, by how much);
- the median wall time of a case.

Goals (issue 24): right >= 95 % where the data can decide
(``decided.right_share``); no wrong names on runs
with none, a disturbance or a model error; coverage 85-99 %; median under 10 s for a
90 s run at 20 Hz on 2 cores.

    python benchmarks/identify_blind.py [--cases 40] [--seed 1] [--seconds 90] [--json FILE|-]
        [--setting NAME=VALUE ...]   (a discover constant changed: its sensitivity)
        [--only K ...]   (only case K of the draw, with the search's steps and its effects)
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _report import emit, parser

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from auvrig.host.sysid.discover import Settings, discover  # noqa: E402
from auvrig.shared.model import load_model  # noqa: E402
from own_sim import RANGES, effect_kwargs, random_effects, simulate  # noqa: E402

CLASSES = ("single", "pair", "triple", "none", "glitches", "high_noise", "weak",
           "closed_loop", "disturbance", "model_error", "noisy_fin")
#: key parameters judged (the others of an effect are reported, not judged)
TOLERANCE, DIRECTION_DEG = 0.15, 15.0


def draw(rng: np.random.Generator, klass: str) -> tuple[dict, dict]:
    """A case of ``klass``: (the hidden effects as random_effects gives them, the
    simulator's keywords)."""
    names = list(RANGES)
    kw: dict = {"rate_hz": float(rng.choice([5, 10, 20, 50])),
                "drop_share": float(rng.choice([0.0, 0.0, 0.05]))}
    hidden: list[str] = []
    if klass == "single":
        hidden = [str(rng.choice(names))]
    elif klass == "pair":
        hidden = [str(n) for n in rng.choice(names, 2, replace=False)]
    elif klass == "triple":
        hidden = [str(n) for n in rng.choice(names, 3, replace=False)]
    elif klass in ("glitches", "high_noise", "closed_loop", "noisy_fin"):
        hidden = [str(rng.choice(names))]
        kw |= {"glitches": {"outlier_share": 0.01},
               "high_noise": {"heading_noise_deg": 1.0, "position_noise_m": 0.1},
               "closed_loop": {"closed_loop": True},
               "noisy_fin": {"fin_noise_deg": float(rng.uniform(0.1, 0.4))}}[klass]
    elif klass == "weak":
        kw["inputs"] = str(rng.choice(["constant_fin", "one_thrust", "constant"]))
        hidden = [str(rng.choice(["current", "fin_offset", "thrust_lag"]))]
    elif klass == "disturbance":
        kw |= [{"wave_nm": float(rng.uniform(0.02, 0.08))},
               {"yaw_moment_nm": float(rng.uniform(0.01, 0.04))},
               {"rudder_gain": float(rng.uniform(1.0, 4.0))},
               {"current_mps": 0.1, "current_swing_deg": 90.0}][int(rng.integers(4))]
    elif klass == "model_error":
        key = str(rng.choice(["M", "IZ", "A22", "XUU", "NRR", "FT"]))
        kw["plant_scale"] = {key: float(rng.choice([0.6, 1.5]))}
    truth = random_effects(rng, hidden)
    return truth, kw | effect_kwargs(truth)


def interval_misses(truth: dict, rep: dict) -> tuple[list[bool], list[str]]:
    """Per stated interval of a hidden parameter, whether it holds the true value; and a
    line for each that does not (truth, estimate, interval, by how many half-widths)."""
    covered, misses = [], []
    for e in rep["effects"]:
        for p in e["detail"]:
            want = truth.get(e["name"], {}).get(p["name"])
            if want is not None and p.get("interval"):
                lo, hi = (float(x) for x in p["interval"])
                covered.append(bool(lo <= want <= hi))
                if not covered[-1]:
                    half = max((hi - lo) / 2.0, 1e-300)
                    misses.append(f"{e['name']}.{p['name']} truth {want:.4g}, estimate "
                                  f"{float(e['params'][p['name']]):.4g} in [{lo:.4g}, {hi:.4g}]"
                                  f": {abs(want - (lo + hi) / 2.0) / half:.1f} half-widths")
    return covered, misses


def judge(truth: dict, rep: dict, klass: str) -> tuple[str, list[bool]]:
    """The case's outcome (right / wrong / miss) and, per stated interval of a hidden
    parameter, whether it holds the true value."""
    named = {e["name"]: e for e in rep["effects"]}
    covered = interval_misses(truth, rep)[0]
    if klass == "none":  # a right model: "none", nothing named (nor anything missing)
        return ("right" if rep["verdict"] == "none" and not named else "wrong"), covered
    if klass in ("disturbance", "model_error"):
        return ("wrong" if rep["verdict"] == "effects" and named else "right"), covered
    extra, missing = set(named) - set(truth), set(truth) - set(named)
    if extra and missing and len(extra) == len(missing) and all(
            any(m in named[e]["aliases"] for e in extra) for m in missing) and all(
            any(m in named[e]["aliases"] for m in missing) for e in extra):
        return "alias", covered
    if extra:
        return "wrong", covered
    if set(named) != set(truth):
        return "miss", covered
    for name, params in truth.items():
        for par, want in params.items():
            got = named[name]["params"].get(par)
            if got is None:
                return "miss", covered
            if par == "direction_deg":
                if abs((got - want + 180) % 360 - 180) > DIRECTION_DEG:
                    return "wrong", covered
            elif abs(want) > 0 and abs(got - want) > TOLERANCE * abs(want):
                return "wrong", covered
    return "right", covered


def main(argv=None) -> int:
    ap = parser(__doc__, cases=40, seed=1, seconds=90.0)
    ap.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE",
                    help="a discover Settings constant changed (sensitivity); repeatable")
    ap.add_argument("--only", action="append", type=int, default=[], metavar="K",
                    help="run only case K of the draw (the others drawn, not run), printing "
                         "the search's steps and what it named; repeatable")
    args = ap.parse_args(argv)
    settings = Settings()
    for item in args.setting:
        name, _, value = item.partition("=")
        if name not in Settings.__dataclass_fields__ or name == "effects":
            ap.error(f"--setting: no constant {name!r} (known: "
                     + ", ".join(k for k in Settings.__dataclass_fields__ if k != "effects")
                     + ")")
        was = getattr(settings, name)
        settings = replace(settings, **{name: tuple(float(v) for v in value.split(",") if v)
                                        if isinstance(was, tuple)
                                        else type(was or 0.0)(value)})
    spec = load_model("paper")
    rng = np.random.default_rng(args.seed)
    rows = []
    for k in range(args.cases):
        klass = CLASSES[k % len(CLASSES)]
        truth, kw = draw(rng, klass)
        run_seed = int(rng.integers(1 << 30))
        if args.only and k not in args.only:
            continue
        run = simulate(run_seed, args.seconds, **kw)
        t0 = time.perf_counter()
        rep = discover(spec, run, settings, progress=print if args.only else None).report
        wall = time.perf_counter() - t0
        outcome, covered = judge(truth, rep, klass)
        rows.append({"class": klass, "outcome": outcome, "covered": covered, "wall_s": wall,
                     "truth": sorted(truth), "named": [e["name"] for e in rep["effects"]],
                     "verdict": rep["verdict"]})
        if args.only:
            print(f"truth {truth}\nsimulated with {kw}\n{rep['summary']}\nleft "
                  f"{rep['residual']['times_noise']} floor {rep['residual']['floor_times_noise']}")
            for e in rep["effects"]:
                print(f"  {e['name']} {e['params']} aliases {e['aliases']}")
                for p in e["detail"]:
                    want = truth.get(e["name"], {}).get(p["name"])
                    print(f"    {p['name']} interval {p.get('interval')} truth {want}")
        print(f"{k:3d} {klass:12s} {outcome:6s} {rep['verdict']:12s} {wall:5.1f} s  "
              f"hidden {sorted(truth)} named {rows[-1]['named']}", flush=True)
        for line in interval_misses(truth, rep)[1]:  # what the coverage figure counts
            print(f"      interval missed: {line}", flush=True)
    fig: dict = {}
    for klass in (*CLASSES, "all"):
        mine = [r for r in rows if klass in ("all", r["class"])]
        if not mine:
            continue
        for outcome in ("right", "wrong", "miss", "alias"):
            fig[f"{klass}.{outcome}_share"] = sum(r["outcome"] == outcome
                                                  for r in mine) / len(mine)
        cov = [c for r in mine for c in r["covered"]]
        fig[f"{klass}.coverage"] = sum(cov) / len(cov) if cov else float("nan")
        fig[f"{klass}.cases"] = len(mine)
    decided = [r for r in rows if r["outcome"] != "alias"]
    fig["decided.right_share"] = (sum(r["outcome"] == "right" for r in decided) / len(decided)
                                  if decided else float("nan"))
    fig["median_wall_s"] = statistics.median(r["wall_s"] for r in rows)
    emit(fig, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
