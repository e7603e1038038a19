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


def test_a_third_party_driver_is_registered_exactly_as_ours(tmp_path, monkeypatch):
    # A tiny distribution made here (a dist-info with an entry point, on the path; no
    # network): its driver is found as ours are, through the entry points, and one of
    # its entry points that takes the name of ours is refused and said.
    import sys

    from auvrig.drivers import registry

    pkg = tmp_path / "tinydrv"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "from auvrig.drivers.base import Driver\n"
        "class Tiny(Driver):\n"
        "    type_name, role, summary = 'tiny-compass', 'compass', 'a test compass'\n"
        "class Fake(Driver):\n"
        "    type_name, role, summary = 'sim-compass', 'compass', 'not ours'\n")
    info = tmp_path / "tinydrv-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: tinydrv\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[auvrig.drivers]\ntiny-compass = tinydrv:Tiny\nsim-compass = tinydrv:Fake\n")
    sys.path.insert(0, str(tmp_path))
    registry.drivers.cache_clear()
    monkeypatch.setattr(registry, "_BROKEN", {})
    try:
        found = registry.drivers()
        assert found["tiny-compass"].__module__ == "tinydrv"
        assert found["sim-compass"].__module__ == "auvrig.drivers.sim_compass"
        assert any("would shadow" in why for why in registry._BROKEN.values())
        assert registry.driver_type("tiny-compass").summary == "a test compass"
    finally:
        sys.path.remove(str(tmp_path))
        registry.drivers.cache_clear()
        sys.modules.pop("tinydrv", None)
    assert "tiny-compass" not in registry.drivers()  # gone with its distribution
