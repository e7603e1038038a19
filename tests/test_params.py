"""The parameter schema: validation of every kind of value, for every block."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auvrig.shared.blocks import registry
from auvrig.shared.errors import ParamError
from auvrig.shared.model import load_model
from auvrig.shared.params import ParamSpec, parse_text_value

ALL_SPECS = [(t, s) for t, cls in sorted(registry().items()) for s in cls.params]


@pytest.mark.parametrize("type_name,spec", ALL_SPECS,
                         ids=[f"{t}.{s.name}" for t, s in ALL_SPECS])
def test_every_parameter_is_documented_bounded_and_valid_by_default(type_name, spec):
    assert spec.doc, f"{type_name}.{spec.name} has no doc"
    if spec.type in ("float", "int"):
        assert spec.min is not None and spec.max is not None
        assert math.isfinite(spec.min) and math.isfinite(spec.max)
    assert spec.validate(spec.default) == spec.default


values = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=5),
                   st.lists(st.integers(), max_size=2))


@settings(max_examples=400, deadline=None)
@given(pick=st.sampled_from(ALL_SPECS), value=values)
def test_validate_accepts_only_in_bounds_values_of_the_right_type(pick, value):
    _, spec = pick
    try:
        out = spec.validate(value)
    except ParamError as exc:
        assert "\n" not in str(exc) and spec.name in str(exc)
        return
    if spec.type == "float":
        assert isinstance(out, float) and math.isfinite(out)
        assert spec.min <= out <= spec.max
        assert not (spec.min_open and out == spec.min)
    elif spec.type == "int":
        assert isinstance(out, int) and spec.min <= out <= spec.max
    elif spec.type == "bool":
        assert isinstance(out, bool)
    else:
        assert isinstance(out, str) and (not spec.choices or out in spec.choices)


@settings(max_examples=200, deadline=None)
@given(pick=st.sampled_from(ALL_SPECS), text=st.text(max_size=12))
def test_command_line_text_never_crashes(pick, text):
    _, spec = pick
    try:
        spec.validate(parse_text_value(spec, text))
    except ParamError as exc:
        assert "\n" not in str(exc)


def test_batch_arrays_are_checked_elementwise():
    spec = ParamSpec("X_uu", "float", 0.75, min=0.0, max=10.0)
    np.testing.assert_array_equal(spec.validate(np.array([0.5, 1.0])), [0.5, 1.0])
    with pytest.raises(ParamError, match="out of bounds"):
        spec.validate(np.array([0.5, -1.0]))
    with pytest.raises(ParamError, match="finite"):
        spec.validate(np.array([0.5, np.nan]))


def test_with_params_is_all_or_nothing():
    spec = load_model("paper-pool")
    with pytest.raises(ParamError, match="out of bounds"):
        spec.with_params({"fin_ctrl.K": 1.0, "vehicle.m": -1.0})
    assert spec.block("fin_ctrl").params["K"] == 2.0  # unchanged
    new = spec.with_params({"fin_ctrl.K": 1.0}, {"vehicle.*dot": 1.1})
    assert new.block("fin_ctrl").params["K"] == 1.0
    assert new.block("vehicle").params["Y_vdot"] == pytest.approx(-29.4 * 1.1)
    assert spec.block("vehicle").params["Y_vdot"] == -29.4
    with pytest.raises(ParamError, match="no block"):
        spec.with_params({"nope.K": 1.0})
    with pytest.raises(ParamError, match="no parameter"):
        spec.with_params({"fin_ctrl.nope": 1.0})
    with pytest.raises(ParamError, match="matches no float"):
        spec.with_params({}, {"vehicle.zzz": 1.1})


def test_param_table_lists_schema_fields():
    rows = load_model("paper").param_table()
    row = next(r for r in rows if r["name"] == "vehicle.X_uu")
    assert {"name", "value", "min", "max", "units", "tunable", "doc"} <= set(row)
    assert row["units"] == "N s^2/m^2" and row["value"] == 0.75
