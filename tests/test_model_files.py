"""Model files: every bad one is refused with one line naming the file and the fault."""

from __future__ import annotations

import tomllib

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auvrig.shared.errors import AuvrigError, ModelError
from auvrig.shared.model import load_model, parse_model
from auvrig.shared.model.spec import preset_names
from conftest import run_cli

GOOD = """
[model]
name = "tiny"
rate_hz = 100.0

[[block]]
name = "cmd"
type = "constant"
params = { value = 1.0 }
outputs = { y = "volts" }

[[block]]
name = "thruster"
type = "thruster"
inputs = { voltage_v = "volts" }
outputs = { thrust_n = "thrust_n" }

[[block]]
name = "fin"
type = "constant"
outputs = { y = "fin_rad" }

[[block]]
name = "vehicle"
type = "auv3dof"
params = { m = 14.0 }
inputs = { thrust_n = "thrust_n", fin_rad = "fin_rad" }

[log]
signals = ["volts", "vehicle.x_m"]
"""


def test_good_model_parses():
    spec = parse_model(GOOD, "tiny.toml")
    assert spec.name == "tiny" and spec.log_signals == ("volts", "vehicle.x_m")
    assert spec.block("vehicle").params["X_uu"] == 0.75  # default filled in


def _mutate(old, new):
    assert old in GOOD
    return GOOD.replace(old, new, 1)


BAD = [
    ("not toml", "[model\nname=", "not valid TOML"),
    ("no model table", GOOD.replace("[model]", "[modelx]"), "unknown key 'modelx'"),
    ("unknown block type", _mutate('type = "thruster"', 'type = "warp_drive"'),
     "unknown block type 'warp_drive'"),
    ("unconnected input", _mutate('inputs = { voltage_v = "volts" }', ""),
     "input 'voltage_v' is not connected"),
    ("reads unknown signal", _mutate('inputs = { voltage_v = "volts" }',
                                     'inputs = { voltage_v = "amps" }'),
     "reads signal 'amps' that no block writes"),
    ("two writers", _mutate('outputs = { y = "fin_rad" }', 'outputs = { y = "volts" }'),
     "signal 'volts' has two writers"),
    ("out of bounds", _mutate("params = { m = 14.0 }", "params = { X_uu = -3.0 }"),
     "parameter 'X_uu': -3"),
    ("nan", _mutate("params = { m = 14.0 }", "params = { X_uu = nan }"), "finite"),
    ("inf", _mutate("params = { m = 14.0 }", "params = { I_z = inf }"), "finite"),
    ("zero mass", _mutate("params = { m = 14.0 }", "params = { m = 0.0 }"),
     "parameter 'm': 0 kg out of bounds"),
    ("negative mass", _mutate("params = { m = 14.0 }", "params = { m = -14.0 }"),
     "parameter 'm'"),
    ("zero rate", _mutate("rate_hz = 100.0", "rate_hz = 0.0"), "rate_hz: must be positive"),
    ("negative rate", _mutate("rate_hz = 100.0", "rate_hz = -5"), "rate_hz"),
    ("rate not a number", _mutate("rate_hz = 100.0", 'rate_hz = "fast"'), "expected a number"),
    ("unknown param", _mutate("params = { m = 14.0 }", "params = { mass = 14.0 }"),
     "has no parameter 'mass'"),
    ("wrong param type", _mutate("params = { value = 1.0 }", 'params = { value = "one" }'),
     "expected a number"),
    ("unknown port", _mutate('outputs = { thrust_n = "thrust_n" }',
                             'outputs = { thrust_n = "thrust_n", torque = "q" }'),
     "output port 'torque' does not exist"),
    ("duplicate block", _mutate('name = "fin"', 'name = "cmd"'), "name used twice"),
    ("bad side", _mutate('type = "thruster"', 'type = "thruster"\nside = "left"'), "side"),
    ("log unknown", _mutate('signals = ["volts", "vehicle.x_m"]', 'signals = ["speed"]'),
     "no block writes signal 'speed'"),
    ("log decimation", _mutate('signals = ["volts", "vehicle.x_m"]',
                               'signals = ["volts"]\ndecimation = 0'), "decimation"),
    ("no blocks", "[model]\nname = 'x'\nrate_hz = 10.0\n", "no [[block]]"),
    ("scale unknown", GOOD + '\n[scale]\n"vehicle.nothing" = 1.1\n', "matches no float"),
    ("scale factor", GOOD + '\n[scale]\n"vehicle.X_uu" = -1.0\n', "positive finite"),
    ("scale out of bounds", GOOD + '\n[scale]\n"vehicle.X_udot" = 1e9\n', "X_udot"),
    ("bad name", _mutate('name = "tiny"', 'name = "a b"'), "identifier"),
    ("algebraic loop", """
[model]
name = "loop"
rate_hz = 10.0
[[block]]
name = "a"
type = "gain"
inputs = { u = "b.y" }
[[block]]
name = "b"
type = "gain"
inputs = { u = "a.y" }
""", "algebraic loop without a state"),
    ("controller sees the plant", """
[model]
name = "cheat"
rate_hz = 10.0
[[block]]
name = "thrust"
type = "constant"
outputs = { y = "thrust_n" }
[[block]]
name = "vehicle"
type = "auv3dof"
inputs = { thrust_n = "thrust_n", fin_rad = "fin" }
[[block]]
name = "pilot"
type = "gain"
inputs = { u = "vehicle.psi_rad" }
outputs = { y = "fin" }
""", "only sensors cross to the controller"),
    ("selector select", """
[model]
name = "sel"
rate_hz = 10.0
[[block]]
name = "a"
type = "constant"
[[block]]
name = "s"
type = "selector"
params = { options = "a", select = "b" }
inputs = { a = "a.y" }
""", "'b' is not one of a"),
]


@pytest.mark.parametrize("label,text,expected", BAD, ids=[b[0] for b in BAD])
def test_bad_model_is_refused_with_one_line(label, text, expected):
    with pytest.raises(ModelError) as err:
        parse_model(text, "bad.toml")
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("bad.toml")
    assert expected in msg


def test_error_names_the_line():
    text = _mutate("params = { m = 14.0 }", "params = { X_uu = -3.0 }")
    line = next(i for i, s in enumerate(text.splitlines(), 1) if "X_uu = -3.0" in s)
    with pytest.raises(ModelError, match=rf"^bad.toml:{line}: block 'vehicle'"):
        parse_model(text, "bad.toml")


def test_cli_refuses_a_bad_file_with_one_line_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(_mutate("rate_hz = 100.0", "rate_hz = -1.0"))
    for args in (["sim", str(bad)], ["model", "check", str(bad)]):
        r = run_cli(*args)
        assert r.returncode == 1
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in r.stderr
        assert "rate_hz" in lines[0] and str(bad) in lines[0]


def test_oversized_model_is_refused(tmp_path):
    big = tmp_path / "big.toml"
    big.write_text(GOOD + "#" * (1 << 20))
    with pytest.raises(ModelError, match="larger than"):
        load_model(big)


@pytest.mark.parametrize("name", preset_names())
def test_presets_validate(name):
    spec = load_model(name)
    assert spec.name == name


# ---- fuzzing -----------------------------------------------------------------
toml_scalars = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=12),
)
toml_values = st.recursive(
    toml_scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=3),
                            st.dictionaries(st.text(max_size=8), inner, max_size=3)),
    max_leaves=6,
)
BASE = tomllib.loads(load_model("paper-pool").source_text)


def _paths(doc, prefix=()):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield (*prefix, i)
            yield from _paths(v, (*prefix, i))


PATHS = list(_paths(BASE))


def _set(doc, path, value, delete):
    import copy

    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


def _assert_clean_refusal_or_valid(text):
    try:
        parse_model(text, "fuzz.toml")
    except ModelError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.toml")
    except AuvrigError as exc:  # pragma: no cover - must not happen
        pytest.fail(f"non-model error {type(exc).__name__}: {exc}")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(PATHS), value=toml_values, delete=st.booleans())
def test_fuzzed_model_values_are_refused_cleanly(path, value, delete):
    doc = _set(BASE, path, value, delete)
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return  # not representable as TOML (e.g. a NaN tomli-w will not write)
    _assert_clean_refusal_or_valid(text)


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=400))
def test_fuzzed_text_is_refused_cleanly(text):
    _assert_clean_refusal_or_valid(text)


@settings(max_examples=200, deadline=None)
@given(cut=st.integers(min_value=0, max_value=len(GOOD)), junk=st.text(max_size=20))
def test_fuzzed_splices_are_refused_cleanly(cut, junk):
    _assert_clean_refusal_or_valid(GOOD[:cut] + junk + GOOD[cut:])


def test_nan_in_numbers_is_never_accepted():
    for v in ("nan", "inf", "-inf"):
        with pytest.raises(ModelError) as err:
            parse_model(_mutate("params = { value = 1.0 }", f"params = {{ value = {v} }}"),
                        "x.toml")
        msg = str(err.value)
        assert "\n" not in msg and "finite" in msg and "'value'" in msg, msg
    # The model's own numbers too, with the line they stand on.
    for key, text in (("rate_hz", _mutate("rate_hz = 100.0", "rate_hz = nan")),
                      ("duration_s", _mutate("rate_hz = 100.0",
                                             "rate_hz = 100.0\nduration_s = inf"))):
        with pytest.raises(ModelError, match=rf"x.toml:\d+: \[model\] {key}: .*finite"):
            parse_model(text, "x.toml")
