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


def _takes(spec: ParamSpec, value) -> bool:
    """Whether ``spec`` should take ``value``, said from its schema alone."""
    def in_bounds(x: float) -> bool:
        lo_ok = spec.min is None or (x > spec.min if spec.min_open else x >= spec.min)
        hi_ok = spec.max is None or (x < spec.max if spec.max_open else x <= spec.max)
        return lo_ok and hi_ok

    if spec.type == "bool":
        return isinstance(value, bool)
    if spec.type == "str":
        return isinstance(value, str) and (not spec.choices or value in spec.choices)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    if spec.type == "int":
        if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
            return False
        return abs(value) <= 2**63 and in_bounds(value)
    try:
        x = float(value)
    except OverflowError:
        return False
    return math.isfinite(x) and in_bounds(x)


@st.composite
def _spec_and_value(draw):
    """A parameter of the library and a value: any at all, or one its schema takes
    (so that accepting is tested as often as refusing)."""
    _, spec = draw(st.sampled_from(ALL_SPECS))
    fits = {"bool": st.booleans(),
            "str": st.sampled_from(list(spec.choices)) if spec.choices else st.text(max_size=5),
            "int": st.integers(int(math.ceil(spec.min)), int(math.floor(spec.max)))
            if spec.type == "int" else st.nothing(),
            "float": st.floats(spec.min, spec.max, exclude_min=spec.min_open,
                               exclude_max=spec.max_open)
            if spec.type == "float" else st.nothing()}[spec.type]
    return spec, draw(values | fits)


@settings(max_examples=600, deadline=None)
@given(case=_spec_and_value())
def test_validate_accepts_only_in_bounds_values_of_the_right_type(case):
    spec, value = case
    takes = _takes(spec, value)
    try:
        out = spec.validate(value)
    except ParamError as exc:
        assert "\n" not in str(exc) and spec.name in str(exc)
        assert not takes, (spec, value, str(exc))  # a value it should take was refused
        return
    assert takes, (spec, value, out)
    if spec.type == "float":
        assert isinstance(out, float) and out == float(value)
    elif spec.type == "int":
        assert isinstance(out, int) and out == value
    else:
        assert out == value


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
