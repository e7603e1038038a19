"""``auvrig tune``: a campaign's metrics as a cost (goals, weights, constraints), bad input
refused in one line before anything runs, the tuning itself on the batch path, its
files, and its values applied to a live target (the real daemon) only when it runs the
tuned model. The workflow the README documents, identify then tune, is checked on a
vehicle with hidden effects drawn at random, its measured run from the tests' own
simulator (tests/own_sim.py), not from the engine."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auvrig.host.campaign import load_campaign
from auvrig.host.campaign.metrics import MetricSpec
from auvrig.host.paramfiles import read_file
from auvrig.host.sysid.synthetic import write_csv
from auvrig.host.tune.objective import PENALTY, Aggregate, Objective, TuneError
from auvrig.host.tune.search import Evaluator, knobs_for
from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import load_model, parse_model
from auvrig.shared.runlog import read_run
from conftest import run_cli, run_main
from own_sim import simulate

POOL = ("--objective", "paper-pool-robustness")


def _metric(**kw) -> MetricSpec:
    return MetricSpec.from_dict({"name": "m", "kind": "final", "signal": "x", **kw})


def _res(**values):
    return {"status": "passed", "metrics": values}


# --- the cost ------------------------------------------------------------------------
def test_goals_in_units_of_the_starts_typical_size_and_criteria_as_constraints():
    low = MetricSpec.from_dict({"name": "err", "kind": "final", "signal": "x", "goal": "min"})
    high = MetricSpec.from_dict({"name": "speed", "kind": "final", "signal": "x",
                                 "goal": "max", "weight": 2.0})
    near = MetricSpec.from_dict({"name": "turn", "kind": "final", "signal": "x",
                                 "goal": 90.0, "max": 100.0})
    effort = MetricSpec.from_dict({"name": "effort", "kind": "final", "signal": "x"})
    obj = Objective([low, high, near, effort], Aggregate.parse("mean"))
    start = [_res(err=2.0, speed=0.5, turn=86.0, effort=1.0),
             _res(err=4.0, speed=0.5, turn=94.0, effort=9.0)]
    obj.calibrate(start)
    assert obj.ref == {"err": 3.0, "speed": 0.5, "turn": 4.0, "effort": 5.0}
    # per run: err/3 - 2 * speed/0.5 + |turn - 90|/4; effort has no goal, no term
    assert obj.run_terms(start[0]) == pytest.approx((2 / 3 - 2 + 1, 0.0))
    cost, o, v = obj.cost(start)
    assert v == 0 and cost == o == pytest.approx(((2 / 3 - 1) + (4 / 3 - 1)) / 2)
    assert obj.run_terms(_res(err=2.0, speed=0.5, turn=86.0, effort=1e9)) == \
        obj.run_terms(start[0])  # an effort without a goal drives nothing
    # a criterion failed: its distance past the bound in typical sizes (at least 1)
    assert obj.run_terms(_res(err=0.0, speed=0.0, turn=112.0))[1] == pytest.approx(3.0)
    assert obj.run_terms(_res(err=0.0, speed=0.0, turn=101.0))[1] == pytest.approx(1.0)
    failing = [start[0], _res(err=0.0, speed=0.0, turn=112.0)]
    assert obj.cost(failing)[0] == pytest.approx(obj.cost(failing)[1] + PENALTY * 1.5)
    assert obj.failing(failing) == ["turn"] and obj.failing(start) == []
    # a value the run lacks, an errored run: costly, and a failure of the criterion
    none = obj.run_terms(_res(err=None, speed=0.5, turn=None))
    assert none[0] > 10 and none[1] == 1.0
    assert obj.run_terms({"status": "error", "metrics": {}})[1] == 1.0


def test_the_robust_aggregate_is_the_mean_the_worst_or_a_quantile():
    x = np.arange(11.0)
    assert Aggregate.parse("mean")(x) == 5.0 and Aggregate.parse("worst")(x) == 10.0
    assert Aggregate.parse("q90")(x) == Aggregate.parse("q0.9")(x) == pytest.approx(9.0)
    assert Aggregate.parse("quantile:0.5")(x) == 5.0


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=20))
def test_a_bad_robust_aggregate_is_one_line(text):
    try:
        Aggregate.parse(text)
    except TuneError as exc:
        assert "\n" not in str(exc) and "--robust" in str(exc)


@settings(max_examples=300, deadline=None)
@given(goal=st.one_of(st.none(), st.text(max_size=8), st.floats(allow_nan=True),
                      st.booleans(), st.integers()),
       weight=st.one_of(st.none(), st.floats(allow_nan=True), st.booleans(),
                        st.integers(-5, 5), st.text(max_size=3)))
def test_a_metrics_goal_and_weight_are_checked(goal, weight):
    d = {k: v for k, v in (("goal", goal), ("weight", weight)) if v is not None}
    try:
        m = _metric(**d)
    except AuvrigError as exc:
        assert "\n" not in str(exc)
        return
    assert m.goal in ("min", "max") or isinstance(m.goal, float) or m.goal is None
    assert m.weight > 0 and np.isfinite(m.weight)
    if m.goal is None:
        assert weight is None  # a weight needs a goal
    assert (m.as_dict().get("goal") is None) == (m.goal is None)


def test_a_model_changed_in_memory_only_is_refused_not_run_as_its_text():
    m = load_model("paper-pool")
    with pytest.raises(AuvrigError, match="differs from its own text"):
        load_campaign("paper-pool-robustness", model=m.with_params({"fin.offset": 2.0}))
    again = parse_model(m.text_with({"fin.offset": 2.0}, "offset"), "offset.toml")
    assert load_campaign("paper-pool-robustness", model=again).model.param_value(
        "fin.offset") == 2.0


def test_a_yes_no_metric_is_a_constraint_not_a_goal():
    with pytest.raises(AuvrigError, match="constraint"):
        MetricSpec.from_dict({"name": "hit", "kind": "hit_wall", "goal": "min"})
    # a metric without a goal hashes as it did before goals existed (results kept)
    assert "goal" not in _metric().as_dict()


# --- bad input: one line, before any run ----------------------------------------------
@pytest.mark.parametrize(("args", "needle"), [
    (("paper-pool", "--tune", "prop_speed.window_s", *POOL), "not tunable"),
    (("paper-pool", "--tune", "vehicle.substeps", *POOL), "only float"),
    (("paper-pool", "--tune", "fin_ctrl.nope", *POOL), "fin_ctrl.nope"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--range", "fin_ctrl.K=-1:5", *POOL), "bounds"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--range", "fin_ctrl.K=3:5", *POOL),
     "model's value"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--range", "fin_ctrl.K=5:3", *POOL), "LO < HI"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--range", "fin_ctrl.K_d=0:1", *POOL),
     "not one of"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--range", "fin_ctrl.K=a:b", *POOL), "NAME=LO:HI"),
    (("paper-pool", "--tune", "vehicle.X_uu", *POOL), "sets it itself"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--robust", "median", *POOL), "--robust"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--out", "x.json", *POOL), "parameter file"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--plot", "x.docx", *POOL), "figure"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--objective", "paper-fig13"),
     "has no block 'select'"),
    (("fin-control", "--tune", "smc.K", "--draws", "5", "--objective", "paper-fig13"),
     "no [montecarlo]"),
    (("paper-pool", "--tune", "fin_ctrl.K", "--draws", "100000", "--generations", "1000",
      *POOL), "runs"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, needle):
    r = run_main("tune", *args, cwd=tmp_path)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr
    assert r.stdout == "" and list(tmp_path.iterdir()) == []


def test_a_campaign_without_goals_has_nothing_to_tune_for(tmp_path):
    camp = tmp_path / "c.toml"
    camp.write_text('[campaign]\nname = "c"\nmodel = "paper-pool"\n[[scenario]]\n'
                    'duration_s = 1.0\n[[metric]]\nname = "e"\nkind = "control_effort"\n'
                    'signal = "fin_cmd_v"\n')
    r = run_cli("tune", "paper-pool", "--tune", "fin_ctrl.K", "--objective", str(camp))
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "no metric a goal" in r.stderr


def test_an_objective_that_does_not_depend_on_the_parameter_is_said_not_optimised(tmp_path):
    # The brake switch's threshold, anywhere between its two inputs' levels (0 and 1),
    # switches at the same ticks: nothing the campaign measures can change.
    r = run_cli("tune", "paper-pool", "--tune", "thrust_select.threshold", "--range",
                "thrust_select.threshold=0.1:0.9", *POOL, "--draws", "2", cwd=tmp_path,
                timeout=300)
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "does not depend on thrust_select.threshold" in r.stderr


# --- a tuning ------------------------------------------------------------------------------
def test_a_tuning_never_ends_worse_and_writes_what_it_found(tmp_path):
    out = tmp_path / "tuned.parm"
    r = run_cli("tune", "paper-pool", "--tune", "mission.hold_kp,mission.hold_kd", *POOL,
                "--draws", "3", "--generations", "2", "--popsize", "3", "--workers", "2",
                "--out", str(out), "--plot", str(tmp_path / "t.png"), "--json", "-",
                cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc["best"]) == {"mission.hold_kp", "mission.hold_kd"}
    assert doc["cost_after"] <= doc["cost_before"]
    assert {"cost_before", "cost_after", "runs", "metrics_before", "metrics_after"} <= set(doc)
    # every candidate ran every run: the start and the ends (5), 3 x 2 members for 3
    # populations, the check at the best (5), each with 3 draws
    assert doc["runs"] == 3 * (5 + 18 + 5) and doc["runs_per_case"] == 3
    assert doc["metrics_after"]["turn_deg"]["failing"] == 0
    rows = load_model("paper-pool").param_table()
    assert read_file(out, rows) == pytest.approx(doc["best"], rel=1e-6)
    assert (tmp_path / "t.png").stat().st_size > 20_000
    for name, (lo, hi) in doc["ranges"].items():
        assert lo <= doc["best"][name] <= hi


def test_criteria_no_gains_can_meet_exit_3_with_the_best_found(tmp_path):
    from auvrig.host.campaign.spec import SHIPPED

    camp = tmp_path / "tight.toml"
    text = (SHIPPED / "paper-pool-robustness.toml").read_text()
    assert "min = 0.2" in text
    camp.write_text(text.replace("min = 0.2", "min = 30.0"))  # a clearance no pool allows
    out = tmp_path / "best.toml"
    r = run_cli("tune", "paper-pool", "--tune", "mission.hold_kp", "--objective", str(camp),
                "--draws", "2", "--generations", "1", "--popsize", "3", "--out", str(out),
                "--json", "-", cwd=tmp_path, timeout=600)
    assert r.returncode == 3, r.stderr
    doc = json.loads(r.stdout)
    assert doc["criteria_failing"] == ["clearance_m"] and out.exists()


def test_a_tuning_is_repeatable_and_the_same_on_any_number_of_workers():
    camp = load_campaign("paper-pool-robustness", model=load_model("paper-pool"), draws=2)
    from auvrig.host.tune.search import insensitive, tune

    found = []
    for workers in (1, 2):
        knobs = knobs_for(camp, ["mission.hold_kp"], {})
        with Evaluator(camp, knobs, Objective(camp.metrics, Aggregate("mean")),
                       workers=workers) as ev:
            assert insensitive(ev) == []
            t = tune(ev, generations=1, popsize=2, seed=4)
        found.append((list(t.best), t.cost_after))
    assert found[0] == found[1]


# --- identify, then tune -------------------------------------------------------------------
def _turn_errors(model, gains: dict[str, float], draws: int) -> np.ndarray:
    """The heading error of the pool test's turn (deg: the RMS of the true heading's
    error from the one the mission holds, where the turn is judged) on ``model`` with
    ``gains``, per uncertainty draw (inf where the wall is never seen)."""
    camp = load_campaign("paper-pool-robustness", model=model, draws=draws)
    knobs = knobs_for(camp, list(gains), {"mission.cruise_fin_deg": (-5.0, 5.0)})
    ev = Evaluator(camp, knobs, Objective(camp.metrics, Aggregate("mean")))
    res = ev.results(np.array([[gains[k.name] for k in knobs]]))[0]
    return np.array([r["metrics"]["hold_error_deg"] if r["metrics"].get("hold_error_deg")
                     is not None else np.inf for r in res])


@pytest.mark.parametrize("k", range(1))
def test_gains_tuned_on_the_model_discover_corrected_beat_the_shipped_and_the_uncorrected(
        tmp_path, k):
    rng = np.random.default_rng([2026, 28, k])
    truth = {"fin.offset": float(rng.uniform(1.5, 3.0)) * rng.choice([-1, 1]),
             "thruster.time_constant_s": float(rng.uniform(0.4, 1.2))}
    run = simulate(int(rng.integers(1 << 30)), 90.0, rate_hz=20.0,
                   fin_offset_deg=truth["fin.offset"],
                   lag_s=truth["thruster.time_constant_s"])
    shipped = load_model("paper-pool")
    # the README's workflow: discover writes the corrected model, tune reads it
    csv = write_csv(run, tmp_path / "measured.csv")
    fixed = tmp_path / "fixed.toml"
    r = run_cli("sysid", "discover", "--model", "paper-pool", "--measured", str(csv),
                "--write-model", str(fixed), "--json", str(tmp_path / "found.json"),
                timeout=600)
    assert r.returncode == 0, r.stderr
    found = json.loads((tmp_path / "found.json").read_text())
    assert {e["name"] for e in found["effects"]} == {"fin_offset", "thrust_lag"}, found
    corrected = load_model(fixed)
    # The vehicle in the water: the pool test needs its mission and controllers, which the
    # tests' own simulator does not have, so it is the engine's with the true effects set
    # (the values drawn here, not discover's).
    hidden = parse_model(shipped.text_with(truth, "the hidden vehicle"), "hidden.toml")
    knob_names = ["mission.cruise_fin_deg", "mission.hold_kp"]
    gains = {"shipped": {n: shipped.param_value(n) for n in knob_names}}
    for name, model in (("corrected", corrected), ("uncorrected", shipped)):
        path = tmp_path / f"{name}.toml"
        path.write_text(model.source_text)
        out = tmp_path / f"{name}-gains.toml"
        r = run_cli("tune", str(path), "--tune", ",".join(knob_names), "--range",
                    "mission.cruise_fin_deg=-5:5", *POOL, "--draws", "4", "--generations",
                    "3", "--popsize", "4", "--out", str(out), "--json", "-", cwd=tmp_path,
                    timeout=900)
        assert r.returncode in (0, 3), r.stderr
        gains[name] = json.loads(r.stdout)["best"]
    errors = {name: _turn_errors(hidden, g, draws=10) for name, g in gains.items()}
    for other in ("shipped", "uncorrected"):
        assert errors["corrected"].mean() < errors[other].mean(), errors
        assert errors["corrected"].max() < errors[other].max(), errors
    assert np.isfinite(errors["corrected"]).all(), errors


# --- applied to a live target ---------------------------------------------------------------
def test_tuned_values_go_to_a_live_target_only_if_it_runs_the_tuned_model(daemon, tmp_path):
    d = daemon()
    base = ["--connect", d.endpoint, "--target", d.name]
    assert run_cli(*base, "load", "fin-control").returncode == 0
    tune_args = ["tune", "paper-pool", "--tune", "mission.hold_kp", *POOL, "--draws", "2",
                 "--generations", "1", "--popsize", "3", "--apply", "--json", "-"]
    r = run_cli(*base, *tune_args, cwd=tmp_path, timeout=600)
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "another model" in r.stderr and "nothing changed" in r.stderr
    assert run_cli(*base, "load", "paper-pool").returncode == 0
    assert run_cli(*base, "start", "--duration", "0").returncode == 0
    r = run_cli(*base, *tune_args, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    best = doc["best"]["mission.hold_kp"]
    assert doc["applied"]["tick"] is not None
    listed = json.loads(run_cli(*base, "param", "list", "--json", "-").stdout)
    assert {p["name"]: p["value"] for p in listed}["mission.hold_kp"] == best
    assert run_cli(*base, "stop").returncode == 0
    with d.client() as t:
        (run,) = t.closed_runs()
        path = t.pull(run["run"], tmp_path)
    history = read_run(path).param_history("mission.hold_kp")
    assert history[-1][1] == best and history[-1][0] == doc["applied"]["tick"], history


def test_the_before_and_after_figure_draws_a_heading_from_north_and_one_legend(tmp_path):
    """A heading that starts just west of north is drawn from about 0 (not 360), the
    tuned run on the same branch; before and after both show where they agree (wide
    grey under thin); one legend for the figure, none over a panel; the start marked."""
    from auvrig.host import figures
    from conftest import drawn_figure

    t = np.linspace(0.0, 10.0, 101)
    before = {"x_m": t, "y_m": 0 * t, "heading_deg": (359.5 + 9.0 * t) % 360.0}
    after = {"x_m": t, "y_m": 0 * t, "heading_deg": (0.4 + 9.0 * t) % 360.0}
    fig = drawn_figure(figures, lambda: figures.before_after_figure(
        t, before, after, tmp_path / "t.png", title="c: cost 1 -> 0.5"))
    track, heading = fig.axes[0], fig.axes[1]
    b, a = heading.get_lines()
    assert abs(b.get_ydata()[0] + 0.5) < 1e-9 and abs(a.get_ydata()[0] - 0.4) < 1e-9
    assert np.all(np.diff(b.get_ydata()) > 0)  # through 0 and on, no jump
    assert b.get_linewidth() > a.get_linewidth()
    assert len(fig.legends) == 1 and all(x.get_legend() is None for x in fig.axes)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["before", "after", "start"]
    assert heading.get_ylabel() == "heading_deg (deg)" and len(track.get_lines()) == 3
