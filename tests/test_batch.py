"""The batch path: many perturbed vehicles stepped together give what one-by-one runs give."""

from __future__ import annotations

import numpy as np
import pytest

from auvrig.shared.errors import ModelError, ParamError
from auvrig.shared.model import Engine, load_model
from conftest import history

SIGNALS = ["x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps"]


def test_batch_of_perturbed_vehicles_matches_scalar_runs():
    spec = load_model("paper").with_params({"thruster_v.value": 0.6, "fin_deg.value": 8.0})
    rng = np.random.default_rng(0)
    n = 5
    factors = {k: 1 + 0.1 * rng.uniform(-1, 1, n)
               for k in ("vehicle.X_uu", "vehicle.Y_vv", "vehicle.N_rr", "vehicle.Y_vdot")}
    batch = {k: spec.param_value(k) * f for k, f in factors.items()}
    e = Engine(spec, batch=n, batch_params=batch)
    hb = history(e, SIGNALS, 1500)
    for i in range(n):
        one = spec.with_params({k: float(v[i]) for k, v in batch.items()})
        hs = history(Engine(one), SIGNALS, 1500)
        for s in SIGNALS:  # the compiled batch plant and the Python one: bit for bit
            np.testing.assert_array_equal(hb[s][:, i] if hb[s].ndim > 1 else hb[s], hs[s])


def test_a_noisy_batch_with_each_runs_seed_is_each_run_bit_for_bit():
    # The pool test: compass and range noise, a mission, a controller. Each member
    # draws its noise from a generator seeded as its own run's.
    # 20 vehicles: the compiled loops (a batch of fewer steps in Python, the same function)
    spec = load_model("paper-pool")
    seeds = [3, 8, 11, 200, *range(1000, 1016)]
    signals = [s for b in spec.blocks for s in b.outputs.values()]
    hb = Engine(spec, batch=len(seeds), seeds=seeds).record(signals, 2000)
    for i, seed in enumerate(seeds):
        np.testing.assert_array_equal(hb[:, :, i], Engine(spec, seed=seed).record(signals,
                                                                                  2000))
    with pytest.raises(ModelError, match="one per vehicle"):
        Engine(spec, batch=2, seeds=[1, 2, 3])


def test_batch_closed_loop_fin_control_matches_scalar():
    spec = load_model("fin-control")
    scales = np.array([0.9, 1.0, 1.1])
    e = Engine(spec, batch=3, batch_params={"servo.K_m": 2.0 * scales})
    hb = history(e, ["fin_rad"], 400)
    for i, sc in enumerate(scales):
        hs = history(Engine(spec.with_params({"servo.K_m": 2.0 * sc})), ["fin_rad"], 400)
        np.testing.assert_allclose(np.asarray(hb["fin_rad"])[:, i], hs["fin_rad"], atol=1e-9)


def test_batch_pool_mission_runs():
    spec = load_model("paper-pool")
    n = 4
    e = Engine(spec, batch=n, batch_params={"vehicle.N_rr": 1.04 * np.linspace(0.9, 1.1, n)})
    e.run(3000)
    assert np.asarray(e.value("mission_phase")).shape == (n,)
    assert np.all(np.asarray(e.value("mission_phase")) >= 2)  # every vehicle saw the wall


def test_batch_params_are_validated():
    spec = load_model("paper")
    with pytest.raises(ParamError, match="shape"):
        Engine(spec, batch=3, batch_params={"vehicle.X_uu": np.ones(2)})
    with pytest.raises(ParamError, match="out of bounds"):
        Engine(spec, batch=2, batch_params={"vehicle.X_uu": np.array([1.0, -1.0])})


def test_every_float_parameter_of_the_presets_batches_or_says_why_not():
    # A Monte-Carlo batch may draw any float parameter per vehicle; one that shapes
    # the block itself (a delay line, an update schedule, a design) says so in one
    # line, and takes a common value for the whole batch.
    seen = set()
    for preset in ("paper", "paper-pool", "fin-control", "paper-tank"):
        spec = load_model(preset)
        for b in spec.blocks:
            for ps in b.cls.params:
                if ps.type != "float" or (b.type, ps.name) in seen:
                    continue
                seen.add((b.type, ps.name))
                full = f"{b.name}.{ps.name}"
                v = float(spec.param_value(full))
                lo = ps.min if ps.min is not None else v - 1.0
                hi = ps.max if ps.max is not None else v + 1.0
                vals = np.clip(np.array([v, v * 1.1 + 0.01, v * 0.9 + 0.02]),
                               lo + (1e-6 if ps.min_open else 0.0), hi)
                if ps.per_vehicle:
                    Engine(spec, batch=3, batch_params={full: vals}).run(30)
                else:
                    with pytest.raises(ParamError, match="cannot differ") as err:
                        Engine(spec, batch=3, batch_params={full: vals})
                    assert "\n" not in str(err.value)
                    Engine(spec, batch=3, batch_params={full: np.full(3, vals[1])}).run(30)
    assert len(seen) > 40


def test_keep_steps_only_what_the_kept_signals_need():
    spec = load_model("paper").with_params({"fin_deg.value": 5.0})
    whole = Engine(spec, batch=2)
    part = Engine(spec, batch=2, keep=["x_m", "psi_rad"])
    assert "compass" in whole.blocks and "compass" not in part.blocks
    for _ in range(200):
        whole.step()
        part.step()
    for sig in ("x_m", "psi_rad"):
        np.testing.assert_array_equal(whole.value(sig), part.value(sig))
    with pytest.raises(ModelError, match="no block writes"):
        Engine(spec, keep=["nonsense"])


def _lone_block_model(type_name: str) -> str:
    """A model of one block of ``type_name`` with defaults, each input fed by a constant."""
    from auvrig.shared.blocks import block_type

    cls = block_type(type_name)
    ins, _ = cls.ports(cls.defaults())
    lines = ["[model]", 'name = "lone"', "rate_hz = 50.0"]
    for p in ins:
        lines += ["[[block]]", f'name = "c_{p.name}"', 'type = "constant"',
                  'side = "controller"', f'outputs = {{ y = "in_{p.name}" }}']
    wiring = ", ".join(f'{p.name} = "in_{p.name}"' for p in ins)
    lines += ["[[block]]", 'name = "b"', f'type = "{type_name}"', 'side = "controller"',
              f"inputs = {{ {wiring} }}"]
    return "\n".join(lines) + "\n"


def test_every_float_parameter_of_every_block_type_batches_or_says_why_not():
    # Not only the presets' blocks: any block a model may hold. A per-vehicle float
    # parameter steps with one value per vehicle; the others refuse in one line.
    from auvrig.shared.blocks import registry
    from auvrig.shared.model import parse_model

    checked = 0
    for type_name, cls in sorted(registry().items()):
        spec = parse_model(_lone_block_model(type_name), f"{type_name}.toml")
        for ps in cls.params:
            if ps.type != "float":
                continue
            full = f"b.{ps.name}"
            v = float(spec.param_value(full))
            lo = ps.min if ps.min is not None else v - 1.0
            hi = ps.max if ps.max is not None else v + 1.0
            vals = np.clip(np.array([v, v * 1.1 + 0.01, v * 0.9 + 0.02]),
                           lo + (1e-6 if ps.min_open else 0.0),
                           hi - (1e-6 if ps.max_open else 0.0))
            try:
                if ps.per_vehicle:
                    e = Engine(spec, batch=3, batch_params={full: vals})
                    e.run(30)
                    for s in e.index:
                        assert np.shape(e.value(s)) == (3,), (type_name, ps.name, s)
                else:
                    with pytest.raises(ParamError, match="cannot differ") as err:
                        Engine(spec, batch=3, batch_params={full: vals})
                    assert "\n" not in str(err.value)
                    Engine(spec, batch=3, batch_params={full: np.full(3, vals[1])}).run(30)
            except ParamError as exc:  # a block rule refusing a perturbed vehicle: one line
                assert "vehicle" in str(exc) and "\n" not in str(exc), (type_name, ps.name, exc)
            except Exception as exc:
                raise AssertionError(f"{type_name}.{ps.name}: {type(exc).__name__}: {exc}") \
                    from None
            checked += 1
    assert checked > 80


@pytest.mark.parametrize("batch", [None, 4])
def test_an_open_loop_record_is_what_stepping_gives_and_leaves_the_state_so(batch):
    # A replay's engine (inputs driven, the plant alone) records in one compiled call;
    # an engine of the same model stepped tick by tick must give the same track, and
    # a record continued from where the first stopped the rest of it.
    spec = load_model("paper")
    t = np.arange(0.0, 30.0, spec.dt_s)
    volts = np.where(t > 1.0, 0.8, 0.0) + 0.2 * np.sin(0.3 * t)
    fin = 10.0 * np.sign(np.sin(0.4 * t))
    n = 1 if batch is None else batch
    params = None if batch is None else {"vehicle.current_mps": np.linspace(0, 0.2, n),
                                         "vehicle.N_r": np.linspace(0, 0.5, n)}
    plant = spec.block("vehicle")
    signals = [plant.outputs[k] for k in ("psi_rad", "x_m", "y_m", "u_mps")]

    def engine():  # the plant's own inputs driven, as a replay drives them
        return Engine(spec, batch=batch, batch_params=params, keep=signals,
                      drive={plant.inputs["thrust_n"]: (t, 4.03 * volts),
                             plant.inputs["fin_rad"]: (t, np.radians(fin))})

    fast = engine()
    assert fast._open_loop() is not None
    whole = np.concatenate([fast.record(signals, 1000), fast.record(signals, 2000)], axis=1)
    slow = engine()
    slow._open = None  # force the tick-by-tick loop
    stepped = slow.record(signals, 3000)
    # compiled (the whole run in one call) and Python (tick by tick), bit for bit
    np.testing.assert_array_equal(whole, stepped)
    assert fast.tick == slow.tick == 3000
    for s in signals:
        np.testing.assert_array_equal(fast.value(s), slow.value(s))


def test_a_thrusters_delay_and_lag_batch_per_vehicle_as_one_by_one_runs():
    # A Monte-Carlo draw of the thruster's dead time and lag stays one batch: each
    # vehicle as its own run gives, mixed with vehicles that have neither (the
    # block is then feedthrough for those) and with either alone.
    spec = load_model("paper").with_params({"thruster_v.value": 0.7, "fin_deg.value": 6.0})
    delay = np.array([0.0, 0.25, 0.0, 0.5, 0.013, 0.3])
    lag = np.array([0.0, 0.0, 0.8, 1.5, 0.0, 0.004])
    batch = {"thruster.delay_s": delay, "thruster.time_constant_s": lag}
    signals = ["thrust_n", "u_mps", "psi_rad", "x_m"]
    hb = history(Engine(spec, batch=delay.size, batch_params=batch), signals, 800)
    for i in range(delay.size):
        one = spec.with_params({"thruster.delay_s": float(delay[i]),
                                "thruster.time_constant_s": float(lag[i])})
        hs = history(Engine(one), signals, 800)
        for s in signals:
            np.testing.assert_allclose(hb[s][:, i], hs[s], rtol=1e-12, atol=1e-12,
                                       err_msg=f"{s} of vehicle {i}")


def test_the_compiled_plant_and_the_python_one_agree_bit_for_bit(monkeypatch):
    # One function, plant.rk4_tick: run as Python (a small batch before the compiled
    # loops are loaded) and compiled (numba), vehicle by vehicle the same numbers.
    from auvrig.shared.blocks import plant

    spec = load_model("paper").with_params({"thruster_v.value": 0.9, "fin_deg.value": -7.0})
    n = 6
    params = {"vehicle.current_mps": np.linspace(0.0, 0.3, n),
              "vehicle.N_r": np.linspace(0.0, 0.4, n), "vehicle.munk_moment": np.ones(n)}
    runs = {}
    for name, compiled in (("python", False), ("compiled", True)):
        monkeypatch.setattr(plant, "_compiled_loaded", lambda c=compiled: c)
        runs[name] = history(Engine(spec, batch=n, batch_params=params), SIGNALS, 1500)
    for s in SIGNALS:
        np.testing.assert_array_equal(runs["python"][s], runs["compiled"][s])
