"""A model split into its controller and vehicle sides, run in lockstep, is the whole model."""

from __future__ import annotations

import pytest

from auvrig.shared.errors import ModelError
from auvrig.shared.model import Engine, load_model, parse_model


@pytest.mark.parametrize("preset", ["paper-pool", "fin-control"])
def test_sides_in_lockstep_equal_the_whole_model(preset):
    spec = load_model(preset)
    whole = Engine(spec, seed=5)
    ctrl = Engine(spec, seed=5, side="controller")
    veh = Engine(spec, seed=5, side="vehicle")
    assert set(ctrl.boundary_in) == set(veh.boundary_out)
    assert set(veh.boundary_in) == set(ctrl.boundary_out)
    sensors = [(ctrl.index[s], veh.index[s]) for s in ctrl.boundary_in]
    commands = [(veh.index[s], ctrl.index[s]) for s in veh.boundary_in]
    for _ in range(3000):
        veh.sense()                       # the drivers read the sensors ...
        for ci, vi in sensors:
            ctrl.signals[ci] = veh.signals[vi]
        ctrl.step()                       # ... the controller runs ...
        for vi, ci in commands:
            veh.signals[vi] = ctrl.signals[ci]
        veh.act()                         # ... the drivers write the commands
        whole.step()
        for name, i in whole.index.items():
            side = ctrl if name in ctrl.boundary_out or _writes(ctrl, name) else veh
            assert side.signals[side.index[name]] == whole.signals[i], name


def _writes(engine, name):
    return any(name in b.outputs.values() for b in engine.spec.blocks
               if b.side == engine.side)


def test_boundary_of_the_pool_test():
    spec = load_model("paper-pool")
    ctrl = Engine(spec, side="controller")
    assert set(ctrl.boundary_in) == {"prop_counts", "fin_meas_rad", "heading_deg", "range_m"}
    assert set(ctrl.boundary_out) == {"thruster_cmd_v", "fin_cmd_v"}


def test_a_sensor_that_sees_the_same_ticks_command_is_refused():
    text = """
[model]
name = "instant"
rate_hz = 10.0
[[block]]
name = "cmd"
type = "constant"
[[block]]
name = "amp"
type = "amplifier"
inputs = { input_v = "cmd.y" }
[[block]]
name = "meter"
type = "sensor"
side = "vehicle"
inputs = { value = "amp.output_v" }
[[block]]
name = "ctrl"
type = "gain"
inputs = { u = "meter.measured" }
"""
    spec = parse_model(text, "instant.toml")
    Engine(spec)  # fine as a whole model
    with pytest.raises(ModelError, match="depends on a command of the same tick"):
        Engine(spec, side="vehicle")
