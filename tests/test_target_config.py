"""Target configuration files: every setting checked against its schema; a fault is one
line naming the file, the line and the setting, and the allowed range where it has one."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auvrig.shared.errors import AuvrigError
from auvrig.target.config import DaemonConfig
from conftest import run_cli

BAD = [
    ('[target]\ntelemetry_hz = "fast"\n', "cfg.toml:2: [target]", "telemetry_hz", "number"),
    ("[target]\nlog_dir = 5\n", "cfg.toml:2: [target]", "log_dir", "string"),
    ("[target]\nswitch_interval_us = 0\n", "cfg.toml:2", "switch_interval_us", "allowed"),
    ('[target]\nmax_overruns = "x"\n', "cfg.toml:2", "max_overruns", "number"),
    ("[target]\nrealtime_priority = 500\n", "cfg.toml:2", "realtime_priority", "[0, 99]"),
    ("[target]\nspin_us = -1.0\n", "cfg.toml:2", "spin_us", "allowed"),
    ('[target]\noverrun_action = "panic"\n', "cfg.toml:2", "overrun_action", "warn"),
    ('[target]\nlisten = "tcp/127.0.0.1:7447"\n', "cfg.toml:2", "listen", "list"),
    ("[target]\nspeed = 3\n", "cfg.toml:2", "unknown key 'speed'", ""),
    ("[telemetry]\nhz = 3\n", "cfg.toml", "unknown key 'telemetry'", ""),
    ('[[channel]]\nsignal = "x"\ndriver = "daq"\nscale = 0\n', "cfg.toml", "scale", "not be 0"),
    ('[[channel]]\nsignal = "x"\ndriver = "daq"\ntimeout_s = "soon"\n', "cfg.toml:4",
     "timeout_s", "number"),
    ('[[driver]]\nname = "d"\ntype = "warp-drive"\n', "cfg.toml:3", "unknown driver type",
     "sim-pc104"),
    ('[[driver]]\nname = "d"\ntype = "sim-pc104"\nbogus = 1\n', "cfg.toml", "unknown key",
     "bogus"),
]


@pytest.mark.parametrize(("text", "where", "setting", "detail"), BAD)
def test_bad_settings_are_one_line_naming_the_setting(tmp_path, text, where, setting, detail):
    path = tmp_path / "cfg.toml"
    path.write_text(text)
    with pytest.raises(AuvrigError) as err:
        DaemonConfig.from_file(path)
    msg = str(err.value).replace(str(tmp_path) + "/", "")
    assert "\n" not in msg and msg.startswith(where) and setting in msg and detail in msg, msg


def test_the_shipped_config_reads_and_the_cli_refuses_a_bad_one(tmp_path):
    cfg = DaemonConfig.from_file("sim-pool")
    assert cfg.drivers and cfg.channels and cfg.telemetry_hz == 20.0
    path = tmp_path / "cfg.toml"
    path.write_text("[target]\ntelemetry_hz = 0\n")
    r = run_cli("target", "serve", "--config", str(path))
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "telemetry_hz" in r.stderr and "internal error" not in r.stderr


@settings(max_examples=150, deadline=None)
@given(key=st.sampled_from(["name", "mode", "log_dir", "telemetry_hz", "spin_us",
                            "max_overruns", "grace_ticks", "overrun_action", "seed",
                            "switch_interval_us", "realtime_priority", "listen", "autostart"]),
       value=st.one_of(st.integers(-2**70, 2**70), st.floats(allow_nan=True),
                       st.text(max_size=20), st.booleans(),
                       st.lists(st.integers(), max_size=3)))
def test_any_value_of_any_setting_is_accepted_or_refused_in_one_line(key, value):
    import tempfile
    from pathlib import Path

    import tomli_w

    try:
        text = tomli_w.dumps({"target": {key: value}})
    except (TypeError, ValueError):
        return  # not representable in TOML
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cfg.toml"
        path.write_text(text)
        try:
            DaemonConfig.from_file(path)
        except AuvrigError as exc:
            assert "\n" not in str(exc) and key in str(exc)


def test_every_fault_of_a_config_file_is_said_at_once(tmp_path):
    # Three faults in three tables: one line names all three, each with its line, and
    # the daemon does not start (issue 26 point 12: a user fixing one should not meet
    # the next only on the next start).
    cfg = tmp_path / "three.toml"
    cfg.write_text('[target]\ntelemetry_hz = -5.0\n\n[[driver]]\nname = "daq"\n'
                   'type = "sim-pc104x"\n\n[[channel]]\nsignal = "thruster_cmd_v"\n'
                   'driver = "daq"\nscale = 0\n')
    with pytest.raises(AuvrigError) as err:
        DaemonConfig.from_file(cfg)
    said = str(err.value)
    assert "\n" not in said and "3 faults" in said, said
    for fault in ("line 2: [target]: parameter 'telemetry_hz'",
                  "line 6: driver 'daq': unknown driver type",
                  "channel 'thruster_cmd_v': scale must not be 0"):
        assert fault in said, (fault, said)
    r = run_cli("target", "serve", "--config", str(cfg), timeout=60)
    assert r.returncode != 0 and r.stderr.count("\n") == 1 and "3 faults" in r.stderr, r.stderr
    # one fault alone reads as before: the file, its line, the setting
    cfg.write_text('[target]\ntelemetry_hz = -5.0\n')
    with pytest.raises(AuvrigError, match=r"three.toml:2: \[target\]: parameter 'telemetry_hz'"):
        DaemonConfig.from_file(cfg)
