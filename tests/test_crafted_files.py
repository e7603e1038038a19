"""Crafted files and flags against the real CLI (issue 23, points 10 and 11): each is
refused within a second or two, with one line on standard error saying what is wrong,
never "internal error"; the ordinary files beside them are still accepted.

Parameter files go to ``param diff`` and ``param load`` of a real daemon on loopback;
models and campaigns to ``model check``, ``sim`` and ``campaign check``/``run``.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import time
from pathlib import Path

import pytest
import tomli_w
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auvrig.host.paramfiles import read_file
from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import parse_model
from conftest import DaemonProcess, run_cli, run_main

#: how long a refusal may take, the CLI's start and the target's parameter list included:
#: `campaign run` starts in 0.8 s on an idle 2-core machine and 2.1 s beside the suite's
#: other worker; what a crafted file could cost without its bound is minutes
REFUSED_WITHIN_S = 3.0

MODEL = """
[model]
name = "tiny"
rate_hz = 100.0
duration_s = 1.0

[[block]]
name = "cmd"
type = "constant"
params = { value = 1.0 }
outputs = { y = "volts" }

[log]
signals = ["volts"]
"""

CAMPAIGN = """
[campaign]
name = "crafted"
model = "fin-control"

[grid]
"select.select" = ["smc", "pid"]

[[scenario]]
name = "step"
duration_s = 1.0

[[metric]]
name = "overshoot_pct"
kind = "overshoot"
signal = "fin_rad"
reference = "fin_cmd_rad"
"""


def refused(*args: str, says: str = "") -> str:
    """Run the CLI's entry point in this process (:func:`conftest.run_main`: the refusal
    is what is under test, not the interpreter's start); assert it fails fast with one
    line on stderr (containing ``says``)."""
    t0 = time.monotonic()
    r = run_main(*args)
    took = time.monotonic() - t0
    lines = r.stderr.strip().splitlines()
    assert r.returncode != 0, (args, r.stdout[-300:])
    assert len(lines) == 1, (args, r.stderr[-2000:])
    assert "internal error" not in lines[0], lines[0]
    assert says.lower() in lines[0].lower(), lines[0]
    assert took < REFUSED_WITHIN_S, (args, f"{took:.2f} s", lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def target(tmp_path_factory):
    """fin-control running until stopped on a real daemon: its endpoint."""
    d = DaemonProcess(tmp_path_factory.mktemp("crafted"), "--autostart", "fin-control",
                      "--duration", "0")
    try:
        d.wait_ready()
        yield d.endpoint
    finally:
        d.stop()


def _ros2(params_yaml: str) -> str:
    return "auvrig:\n  ros__parameters:\n" + params_yaml


def _laughs() -> str:
    """The billion laughs: ten levels of nine aliases each, 10^9 strings from 1 kB."""
    lines = ['    a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 10):
        lines.append(f"    a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return _ros2("\n".join(lines) + "\n")


def _toml_entries(n: int) -> str:
    return "[params]\n" + "".join(f'"b{i}.p" = {i}\n' for i in range(n))


# Each crafted parameter file: (name, text, what the line says).
CRAFTED_PARAMS = [
    ("laughs.yaml", _laughs(), "alias"),
    ("one-alias.yaml", _ros2("    smc:\n      K: &k 1.5\n      K_d: *k\n"), "alias"),
    ("entries-200k.toml", _toml_entries(200_000), "larger than"),
    ("entries-10001.toml", _toml_entries(10_001), "more than 10000 values"),
    ("entries-10001.yaml", _ros2("".join(f"    b{i}: {i}\n" for i in range(10_001))),
     "more than 10000 values"),
    ("padded.toml", "[params]\n" + "#" * (2 << 20) + "\n", "larger than"),
    ("date.toml", '[params]\n"smc.K" = 1979-05-27\n', "a date"),
    ("datetime.toml", '[params]\n"smc.K" = 1979-05-27T07:32:00Z\n', "a date and time"),
    ("date.yaml", _ros2("    smc:\n      K: 2001-12-14\n"), "a date"),
    ("bytes.yaml", _ros2("    smc:\n      K: !!binary aGVsbG8=\n"), "binary data"),
    ("int4300.toml", '[params]\n"smc.K" = ' + "9" * 4300 + "\n", "too large"),
    ("int4300.yaml", _ros2("    smc:\n      K: " + "9" * 4300 + "\n"), "too large"),
    ("int4301.toml", '[params]\n"smc.K" = ' + "9" * 4301 + "\n", "too long"),
    ("int4301.yaml", _ros2("    smc:\n      K: " + "9" * 4301 + "\n"), "too long"),
    ("nan.toml", '[params]\n"smc.K" = nan\n', "finite"),
    ("inf.yaml", _ros2("    smc:\n      K: .inf\n"), "finite"),
    ("list.toml", '[params]\n"smc.K" = [1.0, 2.0]\n', "a list"),
    ("null.yaml", _ros2("    smc:\n      K: null\n"), "no value"),
    ("deep-arrays.toml", '[params]\n"smc.K" = ' + "[" * 5000 + "]" * 5000 + "\n", "nest"),
    ("deep-tables.toml", '[params]\n"smc.K" = ' + "{a = " * 400 + "1" + "}" * 400 + "\n",
     "nest"),
    ("deep-flow.yaml", _ros2("    x: " + "[" * 5000 + "]" * 5000 + "\n"), "nest"),
    ("deep-maps.yaml", _ros2("    x: " + "{a: " * 3000 + "1" + "}" * 3000 + "\n"), "nest"),
    ("deep-blocks.yaml", _ros2("".join("    " + "  " * i + f"k{i}:\n" for i in range(40))
                               + "    " + "  " * 40 + "v: 1\n"), "nest"),
    ("long-name.toml", '[params]\n"' + "x" * 100_000 + '" = 1\n', "longer than"),
    ("long-text.toml", '[params]\n"select.select" = "' + "x" * 100_000 + '"\n', "longer than"),
    ("not-utf8.yaml", None, "not UTF-8"),
    # a key twice: TOML refuses it, and so must YAML (the last had won silently)
    ("twice.yaml", _ros2("    smc:\n      K: 1.0\n      K: 2.0\n"), "given twice"),
    ("twice-nested.yaml", _ros2("    smc:\n      K: 1.0\n    smc.K: 2.0\n"), "given twice"),
    ("twice.toml", '[params]\n"smc.K" = 1.0\n"smc.K" = 2.0\n', "line 3"),
]


@pytest.mark.parametrize(("name", "text", "says"), CRAFTED_PARAMS,
                         ids=[c[0] for c in CRAFTED_PARAMS])
def test_a_crafted_parameter_file_is_refused_fast_in_one_line(target, tmp_path, name, text,
                                                               says):
    path = tmp_path / name
    if text is None:
        path.write_bytes(b"auvrig:\n  ros__parameters:\n    smc:\n      K: \xff\xfe\n")
    else:
        path.write_text(text)
    for verb in ("diff", "load"):
        line = refused("--connect", target, "param", verb, str(path), says=says)
        assert len(line) < 500, line


def test_special_files_as_parameter_files_are_refused(target, tmp_path):
    zero = tmp_path / "zero.toml"
    zero.symlink_to("/dev/zero")
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    for path in (zero, fifo, folder):
        refused("--connect", target, "param", "load", str(path), says="not a regular file")
    refused("--connect", target, "param", "diff", str(tmp_path / ("n" * 300 + ".toml")),
            says="File name too long")


def test_files_the_host_writes_are_never_written_through_a_link_or_into_a_fifo(target,
                                                                                 tmp_path):
    # param dump and foxglove --layout had written through a link and hung on a FIFO;
    # a figure had been written beside a folder or a device, the line naming another file
    # (all found by the hostile retest).
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    link = tmp_path / "link.toml"
    link.symlink_to(victim)
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    refused("--connect", target, "param", "dump", str(link), says="symbolic link")
    refused("--connect", target, "param", "dump", str(fifo), says="FIFO")
    json_link = tmp_path / "layout.json"
    json_link.symlink_to(victim)
    refused("foxglove", "--layout", str(json_link), says="symbolic link")
    lfifo = tmp_path / "layout-fifo.json"
    os.mkfifo(lfifo)
    refused("foxglove", "--layout", str(lfifo), says="FIFO")
    assert victim.read_text() == "precious\n"
    run = tmp_path / "run.mcap"
    assert run_cli("sim", "fin-control", "--duration", "0.2", "--out", str(run)).returncode == 0
    folder = tmp_path / "folder"
    folder.mkdir()
    fig_link = tmp_path / "fig.png"
    fig_link.symlink_to(victim)
    for out, says in ((tmp_path / "x.txt", "a figure is one of"), ("/dev/full", "device"),
                      (folder, "folder"), (fig_link, "symbolic link"),
                      (tmp_path / ("n" * 300 + ".png"), "File name too long")):
        refused("report", str(run), "--out", str(out), says=says)
    assert victim.read_text() == "precious\n"
    assert not (tmp_path / "folder.png").exists() and not Path("/dev/full.png").exists()
    refused("report", str(tmp_path / ("n" * 300 + ".mcap")), says="File name too long")
    plain = tmp_path / "figure"  # no suffix: a PNG at exactly that name
    r = run_cli("report", str(run), "--out", str(plain))
    assert r.returncode == 0 and plain.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", r.stderr
    afile = tmp_path / "afile"
    afile.write_text("x")
    refused("target", "serve", "--log-dir", str(afile), says="not a folder")


@pytest.mark.parametrize(("args", "says"), [
    (("--timeout", "nan", "status"), "finite"), (("--timeout", "inf", "status"), "range"),
    (("--timeout", "-1", "status"), "range"), (("--timeout", "1e300", "status"), "range"),
    (("watch", "fin_rad", "--rate", "0"), "range"), (("watch", "fin_rad", "--rate", "nan"),
                                                     "finite"),
    (("campaign", "run", "paper-fig13", "--workers", "99999999999999999999"), "range"),
    (("campaign", "run", "paper-fig13", "--workers", "1000000000"), "range"),
    (("target", "serve", "--name", ""), "empty"), (("target", "serve", "--log-dir", ""),
                                                  "empty"),
    (("sim", ""), "not an empty one"), (("model", "check", " "), "not an empty one"),
])
def test_numbers_and_names_out_of_range_are_one_line(args, says):
    # each had been an internal error, a hang or a silent default (hostile retest)
    refused(*args, says=says)


def test_a_json_output_is_checked_before_the_work_is_done(tmp_path):
    run = tmp_path / "run.mcap"
    assert run_cli("sim", "fin-control", "--duration", "0.2", "--out", str(run)).returncode == 0
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    link = tmp_path / "out.json"
    link.symlink_to(victim)
    refused("report", str(run), "--json", str(link), says="symbolic link")
    refused("report", str(run), "--json", str(tmp_path / "no" / "x.json"), says="no such folder")
    assert not run.with_suffix(".png").exists() and victim.read_text() == "precious\n"


def test_ordinary_parameter_files_still_load_and_diff(target, tmp_path):
    dump = tmp_path / "p.toml"
    r = run_cli("--connect", target, "param", "dump", str(dump))
    assert r.returncode == 0, r.stderr
    r = run_cli("--connect", target, "param", "diff", str(dump))
    assert r.returncode == 0 and "no differences" in r.stdout, r.stderr
    ros2 = tmp_path / "p.yaml"
    assert run_cli("--connect", target, "param", "dump", str(ros2)).returncode == 0
    assert run_cli("--connect", target, "param", "diff", str(ros2)).returncode == 0
    # TOML's dotted keys nest; they are the same names as the quoted ones.
    dotted = tmp_path / "dotted.toml"
    dotted.write_text('[params]\nsmc.K = 1.25\n"smc.K_d" = 0.75\n')
    r = run_cli("--connect", target, "param", "diff", str(dotted), "--json", "-")
    assert r.returncode == 1 and {d["name"] for d in json.loads(r.stdout)} == {"smc.K",
                                                                               "smc.K_d"}
    r = run_cli("--connect", target, "param", "load", str(dotted), "--json", "-")
    assert r.returncode == 0 and json.loads(r.stdout)["applied"] == {"smc.K": 1.25,
                                                                     "smc.K_d": 0.75}
    # a YAML anchor nobody refers to is harmless; back to the dump's values
    anchored = tmp_path / "anchored.yaml"
    anchored.write_text(_ros2("    smc:\n      K: &k 2.0\n      K_d: 0.5\n"))
    r = run_cli("--connect", target, "param", "load", str(anchored), "--json", "-")
    assert r.returncode == 0 and json.loads(r.stdout)["applied"] == {"smc.K": 2.0,
                                                                     "smc.K_d": 0.5}
    assert run_cli("--connect", target, "param", "diff", str(dump)).returncode == 0


# --- the same rules in-process, over families of values ----------------------------------
_NOT_VALUES = st.one_of(
    st.dates(), st.datetimes(), st.times(),
    st.integers(min_value=2**63 + 1), st.integers(max_value=-(2**63) - 1), st.just(10**4299),
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.lists(st.integers(0, 9), max_size=3),
    st.text(min_size=1025, max_size=1100),
)
_VALUES = st.one_of(st.booleans(), st.integers(-(2**63), 2**63),
                    st.floats(allow_nan=False, allow_infinity=False),
                    st.text(max_size=50))


def _toml_file(tmp_path, value, name="smc.K"):
    path = tmp_path / "f.toml"
    path.write_text(tomli_w.dumps({"params": {name: value}}))
    return path


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(value=_NOT_VALUES, as_yaml=st.booleans())
def test_no_value_a_parameter_cannot_be_gets_through(tmp_path, value, as_yaml):
    if as_yaml:
        if isinstance(value, datetime.time):  # YAML has no time of day: a list stands in
            value = [1]
        path = tmp_path / "f.yaml"
        path.write_text(yaml.safe_dump({"auvrig": {"ros__parameters": {"smc.K": value}}}))
    else:
        path = _toml_file(tmp_path, value)
    with pytest.raises(AuvrigError) as exc:
        read_file(path, [])
    assert "\n" not in str(exc.value) and "'smc.K'" in str(exc.value)
    assert len(str(exc.value)) < 300


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=_VALUES, as_yaml=st.booleans())
def test_every_value_a_parameter_can_be_is_read_as_written(tmp_path, value, as_yaml):
    if as_yaml:
        path = tmp_path / "f.yaml"
        path.write_text(yaml.safe_dump({"auvrig": {"ros__parameters": {"smc": {"K": value}}}}))
    else:
        path = _toml_file(tmp_path, value)
    assert read_file(path, []) == {"smc.K": value}


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(depth=st.integers(1, 3000), as_yaml=st.booleans())
def test_nesting_is_read_to_sixteen_tables_and_refused_beyond(tmp_path, depth, as_yaml):
    table: dict = {"v": 1.0}
    for i in range(depth - 1):
        table = {f"k{i}": table}
    if as_yaml:
        path = tmp_path / "f.yaml"
        # flow style: no recursion in the writer's output, one line per level
        body = "".join(f"{{k{i}: " for i in reversed(range(depth - 1))) + "{v: 1.0}" \
            + "}" * (depth - 1)
        path.write_text(_ros2(f"    top: {body}\n"))
    else:
        path = tmp_path / "f.toml"
        body = "".join(f"{{k{i} = " for i in reversed(range(depth - 1))) + "{v = 1.0}" \
            + "}" * (depth - 1)
        path.write_text(f"[params]\ntop = {body}\n")
    if depth <= 16:  # the tables "top.k...v" is in, as many as its dots
        (name, value), = read_file(path, []).items()
        assert value == 1.0 and name.count(".") == depth
    else:
        t0 = time.monotonic()
        with pytest.raises(AuvrigError, match="nest"):
            read_file(path, [])
        assert time.monotonic() - t0 < 1.0


# --- models -------------------------------------------------------------------------------
@pytest.mark.parametrize(("change", "says"), [
    (("duration_s = 1.0", "duration_s = 1e300"), "out of range"),
    (("duration_s = 1.0", "duration_s = 1000001.0"), "out of range"),
    (("duration_s = 1.0", "duration_s = inf"), "finite"),
    (("duration_s = 1.0", "duration_s = nan"), "finite"),
    (('signals = ["volts"]', "signals = []"), "names no signal"),
])
def test_a_model_no_run_could_finish_is_refused_at_check(target, tmp_path, change, says):
    path = tmp_path / "m.toml"
    path.write_text(MODEL.replace(*change))
    refused("model", "check", str(path), says=says)
    refused("sim", str(path), says=says)
    refused("--connect", target, "load", str(path), says=says)


@settings(max_examples=200, deadline=None)
@given(duration=st.floats(min_value=1e-3, max_value=1e6) | st.floats(min_value=1e6,
                                                                       exclude_min=True)
       | st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0]))
def test_model_durations_up_to_a_million_seconds_and_no_further(duration):
    text = MODEL.replace("duration_s = 1.0", f"duration_s = {duration!r}")
    if 0 < duration <= 1e6:
        assert parse_model(text).duration_s == duration
    else:
        with pytest.raises(AuvrigError, match="duration_s"):
            parse_model(text)


def test_ordinary_models_still_check_and_run(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(MODEL)
    r = run_cli("model", "check", str(path))
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr
    r = run_cli("sim", str(path), "--duration", "0.5")
    assert r.returncode == 0 and "51 ticks" in r.stdout, r.stderr
    path.write_text(MODEL.replace('signals = ["volts"]', 'signals = ["*"]')
                    .replace("duration_s = 1.0", "duration_s = 1e6"))
    assert run_cli("model", "check", str(path)).returncode == 0


# --- campaigns ----------------------------------------------------------------------------
def _grid_of(keys: int, values: int) -> str:
    names = ["smc.K", "smc.K_d", "smc.lambda_per_s", "command.final", "command.t0_s",
             "command.initial"][:keys]
    grid = "".join(f'"{k}" = [' + ", ".join(f"{0.1 + 0.01 * n:.2f}" for n in range(values))
                   + "]\n" for k in names)
    return CAMPAIGN.replace('"select.select" = ["smc", "pid"]\n', grid)


CRAFTED_CAMPAIGNS = [
    ("million-grid", _grid_of(6, 10), "1000000 runs"),
    ("million-draws", CAMPAIGN.replace(
        '[grid]\n"select.select" = ["smc", "pid"]\n',
        '[montecarlo]\nruns = 1000000\n[montecarlo.draw]\n'
        '"smc.K" = { dist = "uniform", low = 1.0, high = 2.0 }\n'),
     "runs: at most 100000"),
    ("grid-over-limit", _grid_of(5, 10).replace("0.19]", "0.19, 0.20]", 1),  # 110,000 runs
     "110000 runs (at most 100000)"),
    ("endless-scenario", CAMPAIGN.replace("duration_s = 1.0", "duration_s = 1e300"),
     "out of range"),
    ("nan-scenario", CAMPAIGN.replace("duration_s = 1.0", "duration_s = nan"), "finite"),
    ("no-such-choice", CAMPAIGN.replace('["smc", "pid"]', '["smc", "nosuch"]'),
     "'nosuch' is not one of smc, pid, lqr"),
    ("no-such-choice-set", CAMPAIGN.replace('duration_s = 1.0',
                                            'duration_s = 1.0\nset = { "select.select" = "x" }')
     .replace('"select.select" = ["smc", "pid"]\n', '"smc.K" = [1.0, 2.0]\n'),
     "'x' is not one of"),
    ("int4301", CAMPAIGN.replace('["smc", "pid"]', '["smc"]\n"smc.K" = [' + "9" * 4301 + "]"),
     "too long"),
]


@pytest.mark.parametrize(("name", "text", "says"), CRAFTED_CAMPAIGNS,
                         ids=[c[0] for c in CRAFTED_CAMPAIGNS])
def test_a_crafted_campaign_is_refused_at_check_fast(tmp_path, name, text, says):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    refused("campaign", "check", "--list", str(path), says=says)
    refused("campaign", "run", str(path), "--out", str(tmp_path / "out"), says=says)
    assert not (tmp_path / "out").exists()


def test_a_campaign_of_an_endless_model_is_refused(tmp_path):
    (tmp_path / "m.toml").write_text(MODEL.replace("duration_s = 1.0", "duration_s = 1e300"))
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN.replace('model = "fin-control"', 'model = "m.toml"'))
    refused("campaign", "check", str(path), says="duration_s")


def test_a_choice_that_does_not_exist_is_refused_from_set_too(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    refused("campaign", "check", str(path), "--set", "select.select=nosuch", says="nosuch")


def test_special_files_as_models_and_campaigns_are_refused(tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    for path in ("/dev/zero", str(tmp_path), str(fifo)):
        refused("campaign", "check", path, says="not a regular file")
        refused("model", "check", path, says="not a regular file")
    refused("model", "check", str(tmp_path / ("n" * 300 + ".toml")), says="too long")


def test_ordinary_campaigns_still_check_and_a_long_list_is_cut(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    r = run_cli("campaign", "check", "--list", str(path))
    assert r.returncode == 0 and "2 runs" in r.stdout, r.stderr
    assert "select.select=pid" in r.stdout
    r = run_cli("campaign", "check", str(path), "--set", "select.select=lqr")
    assert r.returncode == 0 and "1 runs" in r.stdout, r.stderr
    big = tmp_path / "big.toml"
    big.write_text(_grid_of(4, 10))  # 10,000 runs: checked, the table cut at 1000
    t0 = time.monotonic()
    r = run_cli("campaign", "check", "--list", str(big))
    assert r.returncode == 0 and "10000 runs" in r.stdout, r.stderr
    assert "and 9000 more runs" in r.stdout and time.monotonic() - t0 < 20
    r = run_cli("campaign", "check", "--list", str(big), "--json", "-")
    assert len(json.loads(r.stdout)["expanded"]) == 10_000


# --- durations on the command line ---------------------------------------------------------
@pytest.mark.parametrize("text", ["nan", "NaN", "-nan", "inf"])
def test_a_duration_that_is_no_number_of_seconds_is_refused_everywhere(target, tmp_path,
                                                                       text):
    path = tmp_path / "m.toml"
    path.write_text(MODEL)
    for args in (["--connect", target, "start", "--duration", text],
                 ["--connect", target, "watch", "fin_rad", "--duration", text],
                 ["sim", str(path), "--duration", text],
                 ["target", "serve", "--duration", text],
                 ["foxglove", "--duration", text],
                 ["demo", "--seconds", text]):
        refused(*args, says="--" + args[-2].lstrip("-"))


def test_json_output_is_never_written_through_a_link_or_into_a_fifo(tmp_path):
    """``--json FILE``: a link at FILE (to a file that exists, or dangling) is refused and
    nothing is written through it; a FIFO is refused at once; a regular file is written."""
    import os

    victim = tmp_path / "victim.txt"
    victim.write_text("keep me\n")
    link = tmp_path / "out.json"
    os.symlink(victim, link)
    refused("model", "check", "paper", "--json", str(link), says="symbolic link")
    assert victim.read_text() == "keep me\n"
    dangling = tmp_path / "dangling.json"
    os.symlink(tmp_path / "created-through-link.json", dangling)
    refused("model", "check", "paper", "--json", str(dangling), says="symbolic link")
    assert not (tmp_path / "created-through-link.json").exists()
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    refused("model", "check", "paper", "--json", str(fifo), says="FIFO")
    ok = tmp_path / "ok.json"
    r = run_cli("model", "check", "paper", "--json", str(ok))
    assert r.returncode == 0 and json.loads(ok.read_text())["name"] == "paper", r.stderr


@pytest.mark.parametrize(("args", "says"), [
    (("report", ""), "empty"),
    (("sim", "paper", "--duration", "1", "--out", "/dev/full"), "not a regular file"),
    (("sim", "paper", "--duration", "1", "--out", "FIFO"), "FIFO"),
    (("sim", "paper", "--duration", "1", "--out", "LONG.mcap"), "File name too long"),
    (("sysid", "compare", "--model", "paper", "--measured", "/dev/zero"),
     "not a regular file"),
    (("sysid", "discover", "--model", "paper", "--measured", "FIFO"), "FIFO"),
    (("sysid", "import-log", "/dev/zero", "--out", "OUT"), "not a regular file"),
    (("--zenoh-config", "DEEP", "--connect", "tcp/127.0.0.1:1", "status"), "nested too deep"),
    (("--zenoh-config", "/dev/zero", "--connect", "tcp/127.0.0.1:1", "status"),
     "not a regular file"),
    (("target", "serve", "--config", "DEEP"), "nested too deep"),
])
def test_special_and_empty_paths_as_inputs_and_outputs_are_refused(tmp_path, args, says):
    # Devices, FIFOs, empty and over-long names: one line saying so, within seconds
    # (/dev/zero read as a table used to hang; /dev/full took a log and said it was done).
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    deep = tmp_path / "deep.toml"
    deep.write_text("[zenoh]\na = " + "{b = " * 400 + "1" + "}" * 400 + "\n")
    subs = {"FIFO": str(fifo), "LONG.mcap": str(tmp_path / ("n" * 300 + ".mcap")),
            "OUT": str(tmp_path / "out.csv"), "DEEP": str(deep)}
    refused(*(subs.get(a, a) for a in args), says=says)


# --- MAVProxy .parm, held to pymavlink's own reader ----------------------------------------
_PARM_ROWS = None


def _parm_rows():
    global _PARM_ROWS
    if _PARM_ROWS is None:
        from auvrig.shared.model import load_model
        _PARM_ROWS = load_model("paper-pool").param_table()
    return _PARM_ROWS


_PARM_VALUE = st.one_of(
    st.floats(-1e6, 1e6, allow_nan=False).map(lambda v: f"{v:.9g}"),
    st.integers(0, 255).map(lambda v: f"{v}"),
    st.integers(0, 255).map(lambda v: f"0x{v:x}"))
_PARM_SEP = st.sampled_from([" ", "  ", "\t", ",", ", ", " ,"])


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(picks=st.lists(st.tuples(st.integers(0, 10**6), _PARM_SEP, _PARM_VALUE,
                                st.booleans(), st.booleans()), min_size=1, max_size=8))
def test_a_parm_file_reads_as_pymavlink_reads_it(tmp_path, picks):
    # Whatever MAVProxy's reader (pymavlink's MAVParmDict.load) makes of a .parm file of
    # valid lines, auvrig reads the same numbers: ids in any case, blanks or commas
    # between, hex values, comments on their own line and after a value, blank lines.
    from pymavlink.mavparm import MAVParmDict

    from auvrig.host.paramfiles import mavlink_ids
    from auvrig.shared.mavmap import from_wire
    from auvrig.shared.params import ParamSpec

    rows = {r["name"]: r for r in _parm_rows()}
    ids = mavlink_ids(list(rows.values()))
    names = sorted(ids)
    lines, wanted = [], {}
    for k, sep, value, lower, comment in picks:
        name = names[k % len(names)]
        pid = ids[name].lower() if lower else ids[name]
        lines.append(f"{pid}{sep}{value}" + ("  # a note" if comment else ""))
        if comment:
            lines.append("# a comment line")
            lines.append("")
        wanted[name] = pid
    path = tmp_path / "p.parm"
    path.write_text("\n".join(lines) + "\n")
    theirs = MAVParmDict()
    theirs.load(str(path))
    expected, refused = {}, False
    for name, pid in wanted.items():  # what each number pymavlink read means here
        try:
            expected[name] = from_wire(ParamSpec.from_dict(name, rows[name]), theirs[pid],
                                       tuple(rows[name].get("choices") or ()))
        except ValueError:  # a number the parameter cannot take
            refused = True
    if refused:
        with pytest.raises(AuvrigError) as exc:
            read_file(path, list(rows.values()))
        assert "\n" not in str(exc.value)
    else:
        assert read_file(path, list(rows.values())) == expected
