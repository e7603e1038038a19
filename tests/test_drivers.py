"""DAQ converters, the analog altimeter and the driver registry."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from auvrig.drivers.altimeter import AnalogAltimeter
from auvrig.drivers.daq import ADC16, DAC12, Converter, QuadratureCounter
from auvrig.drivers.registry import driver_type, drivers
from auvrig.shared.errors import ParamError


def test_converter_resolution_and_saturation():
    assert DAC12.lsb_v == pytest.approx(20.0 / 4096)
    assert ADC16.lsb_v == pytest.approx(20.0 / 65536)
    assert DAC12.quantise(0.0) == 0.0 and DAC12.code(0.0) == 2048  # mid-scale is 0 V
    assert DAC12.quantise(10.0) == pytest.approx(10.0 - 20.0 / 4096)
    uni = Converter(12, "0-10")
    assert uni.code(-3.0) == 0 and uni.code(12.0) == 4095 and uni.code(5.0) == 2048
    assert uni.quantise(math.nan) == 0.0


@given(v=st.floats(min_value=-10, max_value=9.99))
def test_quantisation_error_is_at_most_half_an_lsb(v):
    for conv in (DAC12, ADC16):
        assert abs(conv.quantise(v) - v) <= conv.lsb_v / 2 + 1e-12


def test_quadrature_counter_counts_and_wraps():
    c = QuadratureCounter(cpr=24, bits=16)
    assert c.update(1.0) == 24 and c.update(-0.5) == -12
    assert c.update(2**15 / 24) == -(2**15)  # wraps like a 16-bit register


def test_altimeter_converts_flags_and_hysteresis():
    a = AnalogAltimeter("alt", {"m_per_v": 5.0, "detect_m": 2.0, "release_m": 2.5})
    r = a.convert(a.volts_for(10.0))
    assert r.valid and r.value == pytest.approx(10.0) and not a.obstacle
    assert not a.convert(0.0).valid and a.dropouts == 1          # no echo
    assert not a.convert(a.volts_for(0.1)).valid                 # below min range
    assert a.convert(a.volts_for(1.9)).valid and a.obstacle      # line on
    a.convert(a.volts_for(2.3))
    assert a.obstacle                                            # still on: hysteresis
    a.convert(a.volts_for(2.6))
    assert not a.obstacle                                        # off above release_m
    a.convert(math.nan)
    assert not a.obstacle                                        # a dropout changes nothing


def test_driver_configs_are_validated():
    with pytest.raises(ParamError, match="release_m"):
        AnalogAltimeter("a", {"detect_m": 3.0, "release_m": 2.0})
    with pytest.raises(ParamError, match="out of bounds"):
        AnalogAltimeter("a", {"m_per_v": -1.0})
    assert {"serial-compass", "analog-altimeter"} <= set(drivers())
    assert driver_type("serial-compass").role == "compass"
    with pytest.raises(ParamError, match="unknown driver type"):
        driver_type("warp-core")


def test_built_in_back_ends_are_registered_by_entry_point():
    from importlib.metadata import entry_points

    names = {e.name for e in entry_points(group="auvrig.drivers")}
    assert {"serial-compass", "sim-compass", "sim-pc104", "analog-altimeter"} <= names
    for name in names:
        assert driver_type(name).type_name == name
