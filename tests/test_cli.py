"""The real ``auvrig`` console script, as a user runs it."""

from __future__ import annotations

import json
import time

from conftest import drawn_figure, run_cli


def test_version_and_help():
    r = run_cli("--version")
    assert r.returncode == 0 and "auvrig" in r.stdout
    r = run_cli("--help")
    assert r.returncode == 0 and "sim" in r.stdout and "demo" in r.stdout
    # alone: the same help, and success (it had printed "error: Usage:" and exited 2)
    alone = run_cli()
    assert alone.returncode == 0 and alone.stdout == r.stdout and alone.stderr == ""


def test_no_help_summary_is_cut_short():
    from click.testing import CliRunner

    from auvrig.host.cli import cli

    groups = [("", cli)] + [(n, c) for n, c in cli.commands.items() if hasattr(c, "commands")]
    for name, group in groups:
        r = CliRunner().invoke(cli, [*([name] if name else []), "--help"], terminal_width=80)
        listing = r.output.split("Commands:", 1)[1]
        assert "..." not in listing, (name, listing)
        for sub in group.commands.values():  # each summary is the first sentence, whole
            first = sub.get_short_help_str(limit=1_000)
            assert " ".join(first.split()[-2:]) in " ".join(listing.split()), (name, first)


def test_sim_json_summary(tmp_path):
    out = tmp_path / "run.mcap"
    r = run_cli("sim", "paper", "--duration", "20", "--set", "thruster_v.value=0.5",
                "--out", str(out), "--json", "-")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["model"] == "paper" and data["ticks"] == 2001 and data["log"] == str(out)
    assert data["final"]["thrust_n"] == 0.5 * 4.03
    assert data["real_time_factor"] > 1 and out.exists()


def test_sim_plot_and_report(tmp_path):
    out, fig = tmp_path / "pool.mcap", tmp_path / "pool.png"
    r = run_cli("sim", "paper-pool", "--duration", "30", "--out", str(out), "--plot", str(fig))
    assert r.returncode == 0, r.stderr
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = run_cli("report", str(out), "--json", "-")
    data = json.loads(r.stdout)
    assert data["pool"]["detected"] and not data["truncated"]


def test_errors_are_one_line_with_nonzero_exit(tmp_path):
    cases = [
        (["sim", "paper", "--set", "vehicle.m=-3"], 1, "out of bounds"),
        (["sim", "paper", "--set", "vehicle.m"], 1, "expected NAME=VALUE"),
        (["sim", "paper", "--set", "vehicle.m=heavy"], 1, "expected a number"),
        (["sim", "paper", "--set", "nosuch.m=1"], 1, "no block 'nosuch'"),
        (["sim", "paper", "--scale", "vehicle.X_uu=big"], 1, "factor must be a number"),
        (["sim", "paper", "--duration", "-1"], 1, "--duration"),
        (["sim", "no-such-model"], 1, "neither a model file nor a preset"),
        (["sim", "paper", "--out", str(tmp_path / "no" / "dir" / "x.mcap")], 1,
         "cannot create log"),
        (["sim", "paper", "--wat"], 2, "No such option"),
        (["report", str(tmp_path / "missing.mcap")], 1, "cannot open"),
        (["blocks", "warp"], 1, "unknown block type"),
    ]
    for args, code, text in cases:
        r = run_cli(*args)
        assert r.returncode == code, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, (args, r.stderr)
        assert text in lines[0] and "Traceback" not in r.stderr


def test_inspection_commands():
    r = run_cli("presets", "--json", "-")
    names = {p["name"] for p in json.loads(r.stdout)}
    assert {"paper", "paper-tank", "paper-pool", "fin-control"} <= names
    r = run_cli("model", "check", "paper-pool", "--json", "-")
    assert json.loads(r.stdout)["name"] == "paper-pool"
    r = run_cli("model", "params", "paper", "--json", "-")
    rows = json.loads(r.stdout)
    assert any(row["name"] == "vehicle.X_uu" and row["min"] == 0.0 for row in rows)
    r = run_cli("blocks", "auv3dof", "--json", "-")
    data = json.loads(r.stdout)
    assert data["feedthrough"] is False and "RK4" in data["doc"]
    r = run_cli("blocks")
    assert "smc_fin" in r.stdout and "obstacle_avoidance" in r.stdout


def test_demo_writes_log_and_figure(tmp_path):
    r = run_cli("demo", "--offline", "--out", str(tmp_path / "d"), "--json",
                str(tmp_path / "d.json"))
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "d.json").read_text())
    assert data["pool"]["detected"] and not data["pool"]["touched"]
    assert (tmp_path / "d" / "paper-pool.png").stat().st_size > 10_000
    assert "report:" in r.stdout and (tmp_path / "d" / "report.html").exists()


def test_parameter_change_labels_are_not_drawn_over_each_other():
    from types import SimpleNamespace

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from auvrig.host.figures import _mark_param_changes

    params = [{"name": "a.x", "value": 1, "t_s": 0.0, "source": "initial"}]
    params += [{"name": f"b.p{i}", "value": i, "t_s": 5.0, "source": "host"} for i in range(4)]
    params += [{"name": "c.q", "value": 2, "t_s": 5.1, "source": "host"},  # touching: merged
               {"name": "d.r", "value": 3, "t_s": 8.0, "source": "mavlink"}]
    log = SimpleNamespace(params=params, t_s=np.linspace(0, 10, 101))
    fig, axes = plt.subplots(2, 1)
    _mark_param_changes(log, list(axes))
    texts = [t.get_text() for t in axes[0].texts]
    plt.close(fig)
    assert len(texts) == 2 and texts[0] == "b.p0=0 +4" and texts[1] == "d.r=3"


def test_report_says_when_it_replaces_a_figure(tmp_path):
    out = tmp_path / "run.mcap"
    assert run_cli("sim", "fin-control", "--duration", "1", "--out", str(out)).returncode == 0
    first = run_cli("report", str(out))
    again = run_cli("report", str(out), "--json", "-")
    assert "replaced" not in first.stdout + first.stderr
    assert json.loads(again.stdout)["overwrote"] is True and "replaced" in again.stderr


def test_a_command_and_its_response_share_a_titled_panel():
    from auvrig.host.figures import panels

    got = panels(["fin_rad", "fin_cmd_rad", "servo_v", "heading_deg", "heading_cmd_deg"])
    assert got == [("fin: command and response", ["fin_cmd_rad", "fin_rad"]),
                   ("servo_v", ["servo_v"]),
                   ("heading: command and response", ["heading_cmd_deg", "heading_deg"])]


def _completions(words: str, env_extra: dict | None = None) -> list[str]:
    """What the real console script offers the shell for the last of ``words`` (bash)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {k: v for k, v in os.environ.items() if not k.startswith("AUVRIG_")}
    env |= {"_AUVRIG_COMPLETE": "bash_complete", "COMP_WORDS": words,
            "COMP_CWORD": str(len(words.split()) - (0 if words.endswith(" ") else 1))}
    out = subprocess.run([str(Path(sys.executable).with_name("auvrig"))], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return [line.split(",", 1)[1] for line in out.stdout.splitlines() if line.startswith("plain,")]


def test_the_shell_completes_presets_campaigns_and_the_target_s_names(daemon):
    # Click's completion protocol, as `eval "$(_AUVRIG_COMPLETE=bash_source auvrig)"`
    # wires it into bash: presets where a model goes, shipped campaigns where a
    # campaign goes, parameter and signal names from the target (README).
    assert _completions("auvrig sim paper-p") == ["paper-pool", "paper-pool-hil"]
    assert "paper-pool-robustness" in _completions("auvrig campaign run paper-")
    assert "paper" in _completions("auvrig tune pa")
    d = daemon("--autostart", "fin-control", "--duration", "0")
    live = _completions(f"auvrig --connect {d.endpoint} param set ")
    with d.client() as t:
        mine = sorted(r["name"] for r in t.params() if r.get("tunable"))
        signals = sorted(s["name"] for s in t.signals())
    assert live == mine, (live, mine)
    assert _completions(f"auvrig --connect {d.endpoint} watch ") == signals
    # No target there: the presets' names, after a short wait, never a hang.
    t0 = time.monotonic()
    offline = _completions("auvrig --connect tcp/127.0.0.1:9 param get fin_ctrl.k")
    assert "fin_ctrl.K" in offline and time.monotonic() - t0 < 30


def test_a_run_s_figure_names_the_run_and_gives_each_axis_its_unit(tmp_path):
    # issue 26 point 10: the signals figure had no title and raw names as axis labels.
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from auvrig.host import figures
    from auvrig.shared.model import load_model
    from auvrig.shared.runlog import read_run

    log_path = tmp_path / "f.mcap"
    assert run_cli("sim", "fin-control", "--out", str(log_path)).returncode == 0
    log = read_run(log_path)
    units = figures.signal_units(log)
    spec_units = load_model("fin-control").signal_units
    assert all(units[s] == spec_units[s] for s in log.signals if spec_units.get(s)), units
    assert units["fin_rad"] == "rad" and units["fin_cmd_v"] == "V"
    fig = drawn_figure(figures, lambda: figures.signals_figure(log, tmp_path / "f.png"))
    labels = [a.get_ylabel() for a in fig.axes]
    assert "fin (rad)" in labels and "fin_cmd_v (V)" in labels, labels
    assert "fin-control" in fig._suptitle.get_text() and "offline" in fig._suptitle.get_text()
    plt.close(fig)


def test_a_waypoint_run_s_figure_has_its_track_and_waypoints_and_an_unwrapped_heading(
        tmp_path):
    # issue 26 points 9 and 10: `sim paper-waypoints --plot` drew the heading's noise about
    # north as a solid 0-360 band, and no track of a run that logs one
    import matplotlib

    matplotlib.use("Agg")
    import numpy as np
    from matplotlib import pyplot as plt

    from auvrig.host import figures
    from auvrig.shared.runlog import read_run

    log_path = tmp_path / "sq.mcap"
    assert run_cli("sim", "paper-waypoints", "--out", str(log_path)).returncode == 0
    log = read_run(log_path)
    fig = drawn_figure(figures, lambda: figures.signals_figure(log, tmp_path / "sq.png"))
    track = fig.axes[0]
    assert (track.get_xlabel(), track.get_ylabel()) == ("y east (m)", "x north (m)")
    wps = next(ln for ln in track.get_lines() if ln.get_label() == "waypoints")
    assert list(zip(wps.get_ydata(), wps.get_xdata(), strict=True)) == [
        (30.0, 0.0), (30.0, 30.0), (0.0, 30.0), (0.0, 0.0)]
    heading = next(a for a in fig.axes if a.get_ylabel() == "heading (deg)")
    for line in heading.get_lines():
        y = np.asarray(line.get_ydata())
        assert np.abs(np.diff(y)).max() < 90 and abs(y[0]) < 30, line.get_label()
    assert all(a.get_ylabel() not in ("x_m (m)", "y_m (m)") for a in fig.axes)
    plt.close(fig)


def test_watch_draws_with_rich_live_and_a_heading_through_north_as_a_climb():
    # issue 26 point 9: raw ANSI codes gave way to rich's live display, and a heading
    # turning through north flipped between the ends of its sparkline.
    import io

    from rich.console import Console

    from auvrig.host.watch import BARS, Watcher, sparkline

    heading = [350.0, 353.0, 356.0, 359.0, 2.0, 5.0, 8.0, 11.0]
    bars = sparkline(heading, "heading_deg")
    assert [BARS.index(b) for b in bars] == sorted(BARS.index(b) for b in bars), bars
    assert bars[0] == BARS[0] and bars[-1] == BARS[-1]
    assert sparkline([1.0, 3.0, 2.0], "range_m") == BARS[0] + BARS[-1] + BARS[3]
    out = io.StringIO()
    w = Watcher(["heading_deg", "range_m"], rate_hz=1000.0,
                console=Console(file=out, force_terminal=True, width=120))
    for k, h in enumerate(heading):
        w.add({"tick": k, "t_s": k * 0.1, "signals": {"heading_deg": h, "range_m": 2.0 - k}})
    w.refresh(force=True)  # as `auvrig watch` ends: the last table drawn, then closed
    w.close()
    text = out.getvalue()
    assert "\x1b[H\x1b[J" not in text  # no clearing of the whole screen by hand
    assert "heading_deg" in text and "tick 7" in text and "[350 .. 371]" in text, text[-800:]
