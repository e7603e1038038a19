"""Every command block of the README runs as written on a fresh clone (issue 26 points 11
and the check "a test walks them").

README.md's indented blocks are read whole. A block of commands (its lines start with
``.venv/bin/auvrig``, ``make``, ``mavproxy.py``, ``eval`` or MAVProxy's ``MANUAL>``
prompt) has each command line either in :data:`RUN` (a section of this file runs it as
written) or in :data:`EXCLUDED` (with why it cannot run here, and its subcommand and
options checked against ``--help``); any other block (a config file, a Python script,
a transcript, the layout) is in :data:`TEXT_BLOCKS` with what is checked of it. A line
or block the README adds that is in none of them fails the walk.

The commands run in an empty folder laid out as a clone (each top-level entry of the
repository linked in, ``.venv/bin/auvrig`` the real console script), through ``bash``
as they are printed. What the walk arranges around them: each ``target serve`` is a
real daemon in its own process group, on a free loopback port in place of the
README's fixed ones (7447, 8765, 8766, 14550; ``0.0.0.0`` is 127.0.0.1 here), the
host's commands reach it through ``AUVRIG_CONNECT``, ``RUN`` is the run the README
means, and commands that run until Ctrl-C get a SIGINT once they have shown they work.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_mavlink import _free_udp_port

from auvrig.host.client import Target
from auvrig.shared.codec import RemoteError
from conftest import ROOT, free_port, run_main

AUVRIG = Path(sys.executable).with_name("auvrig")

#: a line of a block of commands starts with one of these
COMMAND_START = (".venv/bin/auvrig", "make ", "mavproxy.py ", "eval ", "MANUAL> ")

#: every README command line a section of this file runs as written (``.venv/bin/``
#: dropped, continuations joined, comments dropped), by section
RUN: dict[str, tuple[str, ...]] = {
    "target and host": (
        "auvrig target serve --name auv1 --listen tcp/127.0.0.1:7447 --log-dir logs",
        "auvrig status",
        "auvrig load paper-pool",
        "auvrig start",
        "auvrig start --duration 0",
        "auvrig param set fin_ctrl.K 1.5 prop_pid.kp 0.35",
        "auvrig param list",
        "auvrig param get fin_ctrl.K",
        "auvrig param dump p.toml",
        "auvrig param diff p.toml",
        "auvrig param load p.toml",
        "auvrig mission load docs/examples/square.waypoints",
        "auvrig mission show",
        "auvrig watch heading_deg range_m",
        "auvrig stop",
        "auvrig logs list",
        "auvrig logs pull RUN --out logs/",
        "auvrig logs erase --yes",
        "eval '$(_AUVRIG_COMPLETE=bash_source .venv/bin/auvrig)'",
    ),
    "standalone and scopes": (
        "auvrig target serve --autostart paper-pool",
        "auvrig scope add wall --signals heading_deg,fin_rad --trigger 'range_m falling 2.0' "
        "--pre 200 --post 800",
        "auvrig scope add fs --signals thruster_v,heading_deg --trigger 'event failsafe_on' "
        "--pre 100 --post 100",
        "auvrig scope add look --signals u_mps --trigger manual --pre 50 --post 50",
        "auvrig scope list",
        "auvrig scope trigger look",
        "auvrig scope get wall --plot wall.png --out wall.mcap --json wall.json",
        "auvrig scope arm wall",
        "auvrig scope get wall --log logs/RUN.mcap",
    ),
    "drivers and MAVLink": (
        "auvrig target serve --config sim-pool --autostart paper-pool-hil",
        "auvrig target serve --autostart paper-pool --mavlink udpout:127.0.0.1:14550",
        "auvrig target serve --mavlink udpout:127.0.0.1:14550 &",
        "auvrig load paper-waypoints",
    ),
    "foxglove": (
        "auvrig foxglove",
        "auvrig foxglove --port 8766 --host 0.0.0.0 --target auv2",
        "auvrig foxglove --layout pool-layout.json",
        "auvrig foxglove --read-only",
        "auvrig foxglove --allow-origin https://foxglove.example.org",
    ),
    "offline": (
        "auvrig presets",
        "auvrig sim paper-tank --json -",
        "auvrig sim fin-control --set select.select=lqr --out fin.mcap --plot fin.png",
        "auvrig sim paper --set thruster_v.value=0.5 --scale 'vehicle.*dot=1.1'",
        "auvrig sim paper-waypoints --out sq.mcap --plot sq.png",
        "auvrig model check shared/presets/paper-pool.toml",
        "auvrig model params paper-pool",
        "auvrig blocks",
        "auvrig blocks los_guidance",
        "auvrig report fin.mcap",
        "auvrig campaign list",
        "auvrig campaign run paper-fig13 --workers 2",
        "auvrig campaign run paper-pool-robustness --batch",
    ),
    "identification and replay": (
        "auvrig sysid synth spin --out spin.csv",
        "auvrig compass calibrate spin.csv --raw heading_deg --reference reference_deg",
        "auvrig sysid import-log tests/data/real-logs/small.BIN --out dive.csv",
        "auvrig sysid compare --model paper --measured dive.csv",
        "auvrig replay tests/data/golden/sim-pool-drivers.mcap",
        "auvrig replay tests/data/golden/sim-pool-drivers.mcap --set fin_ctrl.K=3 "
        "--out k3.mcap --plot k3.png",
        "auvrig replay tests/data/golden/sim-pool-drivers.mcap --set fin_ctrl.K=3 "
        "--closed-loop --out k3-closed.mcap --plot k3-closed.png",
        "auvrig replay tests/data/golden/offline-noise-switch.mcap --model fin-control "
        "--json fin.json",
        "auvrig replay --check tests/data/golden",
        "auvrig sysid synth damping --axis surge --out surge.csv",
        "auvrig sysid synth thruster --out thrust.csv",
        "auvrig sysid synth propeller --out step.csv",
        "auvrig sysid synth run --effect current --out run.csv",
        "auvrig sysid damping --table surge.csv --axis surge --plot surge.png",
        "auvrig sysid added-mass --length 0.6 --diameter 0.25",
        "auvrig sysid thruster --table thrust.csv --speed step.csv",
        "auvrig sysid compare --model paper --measured run.csv --plot gap.png",
        "auvrig sysid discover --model paper --measured run.csv --json found.json "
        "--write-model paper-fixed.toml --report discover/",
    ),
}

#: README command lines that cannot run here, each with why (and where it is tested)
EXCLUDED: dict[str, str] = {
    "make demo": "45 s of real time: tests/test_fleet.py::test_real_time_demo runs "
                 "`auvrig demo` (what the target runs) and test_cli.py its --offline",
    "make test": "the suite itself",
    "mavproxy.py --master=udpin:127.0.0.1:14550 '--cmd=set param_ftp 0'":
        "an interactive ground station: tests/test_mavlink*.py and "
        "test_mission_protocol.py drive MAVProxy with these options",
    "MANUAL> set wp_use_mission_int 0": "typed at MAVProxy's prompt: "
        "test_mission_protocol.py::test_mavproxy_loads_lists_and_flies_a_waypoint_file",
    "MANUAL> wp load docs/examples/square.waypoints": "typed at MAVProxy's prompt: "
        "test_mission_protocol.py::test_mavproxy_loads_lists_and_flies_a_waypoint_file",
    "auvrig campaign run my.toml --dask tcp://scheduler:8786":
        "needs a Dask scheduler and the user's campaign file: test_campaign.py runs "
        "--dask local",
    "auvrig --connect tcp/router:7447 campaign run my.toml --target auv1 --target auv2":
        "needs a router, two targets and the user's campaign file: "
        "test_campaign.py::test_live_targets_give_the_same_metrics",
    "auvrig tune paper-pool --tune mission.hold_kp,mission.hold_kd --objective "
    "paper-pool-robustness --draws 200 --out gains.parm --plot tuned.png":
        "a search of minutes: tests/test_tune.py tunes these options on smaller draws",
    "auvrig sysid discover --model paper-pool --measured run.csv --write-model fixed.toml":
        "the tuning workflow's first step: "
        "test_tune.py::test_gains_tuned_on_the_model_discover_corrected_beat_the_shipped_and_"
        "the_uncorrected",
    "auvrig tune fixed.toml --tune mission.cruise_fin_deg,mission.hold_kp --range "
    "mission.cruise_fin_deg=-5:5 --objective paper-pool-robustness --out gains.parm":
        "a search of minutes on the corrected model: test_tune.py (the same workflow)",
    "auvrig --target auv1 param load gains.parm":
        "the tuning's gains.parm: test_tune.py::test_tuned_values_go_to_a_live_target_only_"
        "if_it_runs_the_tuned_model",
}

#: the blocks that are not commands, by their first line: what is checked of each
TEXT_BLOCKS = {
    "[target]": "a target config: read by the target's own checker",
    "[zenoh]": "a host's Zenoh config: read as --zenoh-config reads it",
    "from auvrig.host.client import Target": "a script: run against a daemon",
    "$ auvrig sysid import-log tests/data/real-logs/small.BIN --out bin.csv":
        "a transcript: each command run, each line shown printed",
    "replay of sim-pool-drivers.mcap (model paper-pool, run 20261224T214406Z-paper-pool-744f2f)"
    ": controller side, fed the recorded driver values, 354 ticks":
        "what the first replay prints, line for line",
    "auvrig/   auvrig          __main__.py only: `python -m auvrig` is the command line":
        "the layout: every folder and benchmark named exists",
}


# --- reading the README ----------------------------------------------------------------
def blocks(text: str | None = None) -> list[list[str]]:
    """README.md's indented blocks, each its lines (the indent dropped)."""
    text = (ROOT / "README.md").read_text() if text is None else text
    out, cur, prev_blank = [], None, True
    for line in text.splitlines() + [""]:
        if line.startswith("    ") and (cur is not None or prev_blank):
            if cur is None:
                cur = []
                out.append(cur)
            cur.append(line[4:])
        elif line.strip() and cur is not None:
            cur = None
        prev_blank = not line.strip()
    return [[ln for ln in b if ln.strip()] for b in out]


def command_lines(block: list[str]) -> list[str]:
    """A block's commands as printed (a line ending in a backslash continued)."""
    out, i = [], 0
    while i < len(block):
        cmd = block[i].rstrip()
        while cmd.endswith("\\") and i + 1 < len(block):
            i += 1
            cmd = cmd[:-1].rstrip() + " " + block[i].strip()
        out.append(cmd)
        i += 1
    return out


def key(cmd: str) -> str:
    """A command line as the tables name it: ``.venv/bin/`` dropped, the comment too, the
    words as the shell reads them (quoted again where they must be)."""
    words = shlex.split(cmd, comments=True)
    if words[0] == "MANUAL>":  # MAVProxy's prompt, not a word
        return "MANUAL> " + shlex.join(words[1:])
    tail = " &" if words[-1] == "&" else ""
    return shlex.join(words[:len(words) - bool(tail)]).removeprefix(".venv/bin/") + tail


def readme_commands(text: str | None = None) -> dict[str, str]:
    """Every command line of the README's blocks of commands: its key, to the line as
    printed; and every other block must be a known one (else AssertionError)."""
    out = {}
    for b in blocks(text):
        if b[0].startswith(COMMAND_START):
            for cmd in command_lines(b):
                assert cmd.startswith(COMMAND_START), f"in a block of commands: {cmd!r}"
                out[key(cmd)] = cmd
        else:
            assert b[0] in TEXT_BLOCKS, f"a README block this test does not know: {b[0]!r}"
    return out


def text_block(first: str) -> list[str]:
    return next(b for b in blocks() if b[0] == first)


def test_every_readme_block_is_run_or_excluded_with_a_reason():
    cmds = readme_commands()
    run = [k for lines in RUN.values() for k in lines]
    assert len(run) == len(set(run)) and not set(run) & set(EXCLUDED)
    assert not set(cmds) - set(run) - set(EXCLUDED), \
        f"README lines neither run nor excluded: {sorted(set(cmds) - set(run) - set(EXCLUDED))}"
    assert not (set(run) | set(EXCLUDED)) - set(cmds), \
        f"lines the README no longer has: {sorted((set(run) | set(EXCLUDED)) - set(cmds))}"
    assert all(len(r) > 10 for r in EXCLUDED.values())
    found = {b[0] for b in blocks() if not b[0].startswith(COMMAND_START)}
    assert found == set(TEXT_BLOCKS), found ^ set(TEXT_BLOCKS)


def test_a_line_the_readme_adds_later_fails_the_walk():
    text = (ROOT / "README.md").read_text()
    added = text.replace("    .venv/bin/auvrig stop\n",
                         "    .venv/bin/auvrig stop\n    .venv/bin/auvrig stop --now\n")
    assert "auvrig stop --now" in readme_commands(added)
    assert "auvrig stop --now" not in set(EXCLUDED) | {k for v in RUN.values() for k in v}
    with pytest.raises(AssertionError, match="does not know"):
        readme_commands(text + "\nText.\n\n    docker compose up\n")


def _options(argv: list[str]) -> tuple[list[str], list[str], list[str]]:
    """(global options, the subcommand's words, its options) of an auvrig argv."""
    import click

    from auvrig.host.cli.root import cli

    glob, i = [], 1
    while i < len(argv) and argv[i].startswith("--"):
        glob.append(argv[i].split("=")[0])
        i += 2
    sub, cmd = [], cli
    while i < len(argv) and isinstance(cmd, click.Group) and argv[i] in cmd.commands:
        cmd = cmd.commands[argv[i]]
        sub.append(argv[i])
        i += 1
    return glob, sub, [a.split("=")[0] for a in argv[i:] if a.startswith("--")]


@pytest.mark.parametrize("line", sorted(EXCLUDED))
def test_an_excluded_command_s_subcommand_and_options_exist(line):
    argv = shlex.split(line)
    if argv[0] == "auvrig":
        glob, sub, opts = _options(argv)
        top = run_main("--help").stdout
        assert all(f"  {o} " in top for o in glob), (glob, top)
        r = run_main(*sub, "--help")
        assert r.returncode == 0 and f"Usage: auvrig {' '.join(sub)}" in r.stdout, r.stdout
        assert all(f"  {o} " in r.stdout or f", {o} " in r.stdout for o in opts), \
            (opts, r.stdout)
    elif argv[0] == "make":
        assert re.search(rf"^{argv[1]}:", (ROOT / "Makefile").read_text(), re.M)
    elif argv[0] == "mavproxy.py":
        exe = Path(sys.executable).with_name("mavproxy.py")
        if not exe.exists():
            pytest.skip("MAVProxy not installed (make test installs it)")
        said = subprocess.run([str(exe), "--help"], capture_output=True, text=True,
                              timeout=60).stdout
        assert all(f"  {o.split('=')[0]}=" in said for o in argv[1:]), said
    else:  # at MAVProxy's prompt: a setting it has, a waypoint file the target reads
        from auvrig.shared.missionfiles import read_file

        if argv[1:3] == ["wp", "load"]:
            assert len(read_file((ROOT / argv[3]).read_text())[0]) == 5
        else:
            assert argv[1:] == ["set", "wp_use_mission_int", "0"]


# --- the clone and its processes -----------------------------------------------------
@pytest.fixture
def clone(tmp_path):
    """An empty folder laid out as a fresh clone: each top-level entry of the repository
    linked in, ``.venv/bin/auvrig`` the console script under test."""
    for entry in ROOT.iterdir():
        if entry.name not in {".venv", ".git", "demo-out"} and not entry.name.startswith(
                (".pytest", ".ruff")):
            (tmp_path / entry.name).symlink_to(entry)
    (tmp_path / ".venv" / "bin").mkdir(parents=True)
    (tmp_path / ".venv" / "bin" / "auvrig").symlink_to(AUVRIG)
    return tmp_path


class Walk:
    """Runs a section's README lines in ``folder``, as printed, through bash: ``subst``
    replaces text of a line (a fixed port, the ``RUN`` placeholder) before it runs."""

    def __init__(self, folder: Path, section: str, printed: dict[str, str]):
        self.folder, self.section, self.printed = folder, section, printed
        self.done: list[str] = []
        self.procs: list[subprocess.Popen] = []
        self.endpoint = ""
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("AUVRIG_")}

    def line(self, k: str, subst: dict[str, str] | None = None) -> str:
        assert k in RUN[self.section], k
        self.done.append(k)
        text = self.printed[k]
        for old, new in (subst or {}).items():
            assert old in text, (old, text)
            text = text.replace(old, new)
        return text

    def run(self, k: str, code: int = 0, subst: dict[str, str] | None = None,
            endpoint: str | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
        text = self.line(k, subst)
        env = dict(self.env, AUVRIG_CONNECT=endpoint or self.endpoint)
        done = subprocess.run(["bash", "-c", text], cwd=self.folder, capture_output=True,
                              text=True, timeout=timeout, env=env)
        assert done.returncode == code, (text, done.stdout[-2000:], done.stderr[-2000:])
        return done

    def start(self, k: str, subst: dict[str, str] | None = None,
              endpoint: str | None = None) -> subprocess.Popen:
        """A line that runs until Ctrl-C (or a daemon's), started in its own group."""
        text = self.line(k, subst).removesuffix("&").strip()
        out = open(self.folder / f"out-{self.section[:5]}-{len(self.procs)}.txt",  # noqa: SIM115
                   "w+")
        # Ctrl-C as a terminal delivers it, also when this test runs where SIGINT is
        # ignored (a shell's background job): the child gets the default back
        p = subprocess.Popen(["bash", "-c", "exec " + text], cwd=self.folder, stdout=out,
                             stderr=subprocess.STDOUT, text=True, start_new_session=True,
                             env=dict(self.env, AUVRIG_CONNECT=endpoint or self.endpoint),
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        p.out = out
        self.procs.append(p)
        return p

    def serve(self, k: str, subst: dict[str, str] | None = None) -> tuple[subprocess.Popen, str]:
        """A ``target serve`` line: the daemon on a free loopback port (in place of the
        README's 7447, written or the default); the process and its endpoint."""
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        subst = dict(subst or {})
        if "--listen" in self.printed[k]:
            subst["tcp/127.0.0.1:7447"] = endpoint
        else:
            subst["target serve"] = f"target serve --listen {endpoint}"
        return self.start(k, subst), endpoint

    def output(self, p: subprocess.Popen) -> str:
        p.out.flush()
        p.out.seek(0)
        return p.out.read()

    def said(self, p: subprocess.Popen, needle: str, timeout: float = 30) -> str:
        """Wait until the process has printed ``needle``; what it printed."""
        deadline = time.monotonic() + timeout
        while needle not in (text := self.output(p)):
            assert p.poll() is None and time.monotonic() < deadline, (p.args, text[-2000:])
            time.sleep(0.1)
        return text

    def interrupt(self, p: subprocess.Popen, timeout: float = 20, sent: bool = False) -> str:
        """Ctrl-C (SIGINT to its group, unless ``sent``): it must end cleanly; what it
        printed."""
        if not sent:
            os.killpg(p.pid, signal.SIGINT)
        code = p.wait(timeout=timeout)
        text = self.output(p)
        assert code == 0, (p.args, code, text[-2000:])
        return text

    def close(self) -> None:
        for p in self.procs:
            with contextlib.suppress(ProcessLookupError):
                if p.poll() is None:
                    os.killpg(p.pid, signal.SIGTERM)
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        p.wait(timeout=15)
                os.killpg(p.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=5)
            p.out.close()

    def check_all_done(self) -> None:
        """Every line of the section was run (each once)."""
        assert sorted(self.done) == sorted(RUN[self.section]), \
            set(RUN[self.section]) ^ set(self.done)


def closed_runs(t: Target, n: int = 1, timeout_s: float = 20.0) -> list[str]:
    """The target's runs once ``n`` are closed (a stop closes its log a moment later)."""
    deadline = time.monotonic() + timeout_s
    while len(runs := [r["run"] for r in t.logs() if r.get("stop")]) < n:
        assert time.monotonic() < deadline, t.logs()
        time.sleep(0.1)
    return runs


def alive(endpoint: str, timeout_s: float = 30.0) -> Target:
    """A client of the target at ``endpoint`` once it is up (close it)."""
    t = Target("auv1", endpoint, 5.0)
    t.wait_alive(timeout_s)
    return t


# --- the sections that need a target --------------------------------------------------
@pytest.fixture
def walks(clone):
    """A Walk for each section of targets, closed (every process ended) afterwards."""
    printed = readme_commands()
    made = {s: Walk(clone, s, printed) for s in
            ("target and host", "standalone and scopes", "drivers and MAVLink", "foxglove")}
    yield made
    for w in made.values():
        w.close()


def test_the_target_host_scope_driver_mavlink_and_foxglove_commands_run_as_written(
        walks, clone):
    from pymavlink import mavutil

    host, scopes, mav, fox = (walks[s] for s in walks)
    # The standalone target first: its wall scope triggers 18 s into the pool test.
    _, scopes.endpoint = scopes.serve("auvrig target serve --autostart paper-pool")
    with alive(scopes.endpoint) as t:
        assert t.status()["state"] == "running"
    for k in RUN["standalone and scopes"][1:4]:
        scopes.run(k)
    listed = scopes.run("auvrig scope list").stdout
    assert all(n in listed for n in ("wall", "fs", "look")), listed
    scopes.run("auvrig scope trigger look")
    # Drivers and MAVLink: three daemons booting while the host's commands run.
    _, hil = mav.serve("auvrig target serve --config sim-pool --autostart paper-pool-hil")
    ports = [_free_udp_port(), _free_udp_port()]
    gcs = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{p}") for p in ports]
    mav.serve("auvrig target serve --autostart paper-pool --mavlink udpout:127.0.0.1:14550",
              {"14550": str(ports[0])})
    _, mav.endpoint = mav.serve("auvrig target serve --mavlink udpout:127.0.0.1:14550 &",
                                {"14550": str(ports[1])})

    # The target and the host.
    _, host.endpoint = host.serve(
        "auvrig target serve --name auv1 --listen tcp/127.0.0.1:7447 --log-dir logs")
    alive(host.endpoint).close()
    assert "idle" in host.run("auvrig status").stdout
    assert "paper-pool" in host.run("auvrig load paper-pool").stdout
    host.run("auvrig start")
    with alive(host.endpoint) as t:
        assert t.status()["state"] == "running"
        t.stop()  # (the next line starts another run)
    host.run("auvrig start --duration 0")
    host.run("auvrig param set fin_ctrl.K 1.5 prop_pid.kp 0.35")
    assert re.search(r"fin_ctrl\.K\s+1\.5\b", host.run("auvrig param list").stdout)
    assert "1.5" in host.run("auvrig param get fin_ctrl.K").stdout
    host.run("auvrig param dump p.toml")
    assert '"fin_ctrl.K" = 1.5' in (clone / "p.toml").read_text()
    assert "no differences" in host.run("auvrig param diff p.toml").stdout
    host.run("auvrig param load p.toml")
    assert "5 mission items" in host.run(
        "auvrig mission load docs/examples/square.waypoints").stdout
    assert "30" in host.run("auvrig mission show").stdout
    watching = host.start("auvrig watch heading_deg range_m")
    host.said(watching, "range_m")
    time.sleep(1)
    host.interrupt(watching)
    host.run("auvrig stop")
    listed = host.run("auvrig logs list").stdout
    with alive(host.endpoint) as t:
        runs = closed_runs(t, 2)
    assert len(runs) == 2 and all(r in listed for r in runs), listed
    host.run("auvrig logs pull RUN --out logs/", subst={"RUN": runs[-1]})
    assert (clone / "logs" / f"{runs[-1]}.mcap").stat().st_size > 1000
    assert "2" in host.run("auvrig logs erase --yes").stdout
    with alive(host.endpoint) as t:
        assert t.logs() == []
    done = host.run("eval '$(_AUVRIG_COMPLETE=bash_source .venv/bin/auvrig)'")
    assert done.stdout == done.stderr == ""
    said = subprocess.run(["bash", "-c", host.printed[
        "eval '$(_AUVRIG_COMPLETE=bash_source .venv/bin/auvrig)'"] + "; complete -p auvrig"],
        cwd=clone, capture_output=True, text=True, timeout=30).stdout
    assert "_auvrig_completion" in said, said
    host.check_all_done()

    # The script of the same section, on the same target.
    script = "\n".join(text_block("from auvrig.host.client import Target"))
    ran = subprocess.run([sys.executable, "-c", script.replace("tcp/127.0.0.1:7447",
                                                               host.endpoint)],
                         cwd=clone, capture_output=True, text=True, timeout=60)
    assert ran.returncode == 0 and ran.stdout.count("heading_deg") >= 5, ran

    # Foxglove, against the target the script left running.
    fox.endpoint = host.endpoint
    fox.run("auvrig foxglove --layout pool-layout.json")
    assert json.loads((clone / "pool-layout.json").read_text())
    bridges = {
        "auvrig foxglove": {"foxglove": f"foxglove --port {free_port()}"},
        "auvrig foxglove --port 8766 --host 0.0.0.0 --target auv2":
            {"8766": str(free_port()), "0.0.0.0": "127.0.0.1"},
        "auvrig foxglove --read-only": {"--read-only": f"--read-only --port {free_port()}"},
        "auvrig foxglove --allow-origin https://foxglove.example.org":
            {"--allow-origin": f"--port {free_port()} --allow-origin"},
    }
    started = {k: fox.start(k, subst) for k, subst in bridges.items()}
    for k, p in started.items():
        fox.said(p, "waiting" if "auv2" in k else "ws://127.0.0.1:")
    for p in started.values():  # Ctrl-C to all at once, then each must end cleanly
        os.killpg(p.pid, signal.SIGINT)
    for p in started.values():
        fox.interrupt(p, sent=True)
    fox.check_all_done()

    # The driver and MAVLink daemons: booted and serving.
    with alive(hil) as t:
        st = t.status()
        assert st["state"] == "running" and st["model"] == "paper-pool-hil", st
    mav.run("auvrig load paper-waypoints")
    for g in gcs:
        assert g.recv_match(type="HEARTBEAT", blocking=True, timeout=20) is not None
        g.close()
    mav.check_all_done()

    # Back to the scopes: the wall capture, then the same from the pulled log.
    with alive(scopes.endpoint) as t:
        t.wait_capture("wall", timeout_s=40)
    got = scopes.run("auvrig scope get wall --plot wall.png --out wall.mcap --json wall.json")
    capture = json.loads((clone / "wall.json").read_text())
    assert len(capture["t_s"]) == 1000 and (clone / "wall.png").stat().st_size > 10_000, got
    assert (clone / "wall.mcap").exists()
    scopes.run("auvrig scope arm wall")
    with alive(scopes.endpoint) as t:
        with contextlib.suppress(RemoteError):  # on a loaded machine its 70 s may be over
            t.stop()
        run = closed_runs(t)[-1]
        t.pull(run, clone / "logs")
    from_log = scopes.run("auvrig scope get wall --log logs/RUN.mcap", subst={"RUN": run})
    assert str(capture["trigger_tick"]) in from_log.stdout, from_log.stdout
    scopes.check_all_done()


# --- the sections that need no target ---------------------------------------------------
def test_the_offline_and_campaign_commands_run_as_written(clone):
    w = Walk(clone, "offline", readme_commands())
    assert "paper-waypoints" in w.run("auvrig presets").stdout
    tank = json.loads(w.run("auvrig sim paper-tank --json -").stdout)
    assert tank, tank
    w.run("auvrig sim fin-control --set select.select=lqr --out fin.mcap --plot fin.png")
    w.run("auvrig sim paper --set thruster_v.value=0.5 --scale 'vehicle.*dot=1.1'")
    w.run("auvrig sim paper-waypoints --out sq.mcap --plot sq.png")
    assert all((clone / f).stat().st_size > 10_000 for f in ("fin.png", "sq.png"))
    assert "ok" in w.run("auvrig model check shared/presets/paper-pool.toml").stdout.lower()
    assert "fin_ctrl.K" in w.run("auvrig model params paper-pool").stdout
    assert "los_guidance" in w.run("auvrig blocks").stdout
    assert "lookahead_m" in w.run("auvrig blocks los_guidance").stdout
    w.run("auvrig report fin.mcap")
    assert "paper-fig13" in w.run("auvrig campaign list").stdout
    # the shipped paper-fig13 exits 3 by design (the README says why: the LQR's 9 runs)
    fig13 = w.run("auvrig campaign run paper-fig13 --workers 2", code=3).stdout
    assert "select.select=lqr, disturbance.enabled=True: 0/9 passed" in fig13, fig13
    w.run("auvrig campaign run paper-pool-robustness --batch")
    for name in ("paper-fig13", "paper-pool-robustness"):
        assert (clone / f"campaign-{name}" / "report.html").exists()
    w.check_all_done()


def test_the_identification_compass_and_replay_commands_run_as_written(clone):
    """Those of the system identification section, the compass's, the import's and the
    replay's, which need only the files the README makes (``sysid synth``) or the
    repository ships (tests/data/real-logs, tests/data/golden), in README order."""
    printed = readme_commands()
    w = Walk(clone, "identification and replay", printed)
    said = {}
    for k in [k for k in printed if k in RUN[w.section]]:
        # a replay that differs exits 3, as its comment in the README says
        code = 3 if k.startswith("auvrig replay") and ("--set" in k or "--model" in k) else 0
        said[k] = w.run(k, code=code, timeout=300).stdout
    w.check_all_done()
    for made in ("surge.png", "gap.png", "found.json", "paper-fixed.toml",
                 "compass-calibration.toml", "dive.csv", "k3.mcap", "k3.png",
                 "k3-closed.mcap", "k3-closed.png", "fin.json"):
        assert (clone / made).exists(), made
    assert "current" in (clone / "found.json").read_text()  # the effect synth hid
    # the README's figure: "Y_vdot -29.45 kg for the paper's hull"
    assert re.search(r"Y_vdot\s+=\s+-29\.45\d? kg",
                     said["auvrig sysid added-mass --length 0.6 --diameter 0.25"])
    assert json.loads((clone / "fin.json").read_text())["first_difference"]["signal"] == \
        "fin_meas_rad"
    # what the README shows the first replay print, it prints
    shown = text_block(next(b for b in TEXT_BLOCKS if b.startswith("replay of")))
    printed = said["auvrig replay tests/data/golden/sim-pool-drivers.mcap"].splitlines()
    assert [ln for ln in printed if ln in shown] == shown, printed


def test_the_readme_s_transcripts_configs_and_layout_are_what_the_project_does(clone,
                                                                                tmp_path):
    from types import SimpleNamespace

    from auvrig.host.cli.root import zenoh_settings
    from auvrig.shared.zconfig import session_config
    from auvrig.target.config import DaemonConfig

    # Transcripts: each $ command run, each line it shows printed ("..." a cut line).
    block = text_block(next(b for b in TEXT_BLOCKS if b.startswith("$ ")))
    cmds = [i for i, ln in enumerate(block) if ln.startswith("$ ")]
    assert len(cmds) == 2
    for i, j in zip(cmds, [*cmds[1:], len(block)], strict=True):
        argv = shlex.split(block[i][2:])
        assert argv[0] == "auvrig"
        done = subprocess.run([str(AUVRIG), *argv[1:]], cwd=clone, capture_output=True,
                              text=True, timeout=120)
        out = (done.stdout + done.stderr).splitlines()
        assert done.returncode == 0, done
        for shown in block[i + 1:j]:
            assert any(ln == shown or (shown.endswith(", ...") and ln.startswith(shown[:-3]))
                       for ln in out), (shown, out)
    # The target's config block, read by the target's checker; the host's, as
    # --zenoh-config reads it; both assembled into a Zenoh configuration.
    target = tmp_path / "target.toml"
    target.write_text("\n".join(text_block("[target]")) + "\n")
    cfg = DaemonConfig.from_file(target)
    assert cfg.overrun_action == "halt" and cfg.zenoh and cfg.zenoh_config()
    host = tmp_path / "host.toml"
    host.write_text("\n".join(text_block("[zenoh]")) + "\n")
    ctx = SimpleNamespace(find_root=lambda: SimpleNamespace(obj={"zenoh_file": str(host)}))
    settings = zenoh_settings(ctx)
    assert settings["transport/auth/usrpwd/user"] == "operator"
    assert session_config("peer", None, ["tcp/127.0.0.1:7447"], settings)
    # The layout: each folder and its package, and every benchmark named, exist.
    layout = text_block(next(b for b in TEXT_BLOCKS if b.startswith("auvrig/")))
    for ln in layout:
        if re.match(r"\S+/ ", ln):
            assert (ROOT / ln.split("/")[0]).is_dir(), ln
    named = re.search(r"\(--json\): (.*)", " ".join(layout)).group(1)
    names = {n.strip() for n in re.split(r"[,\s]+", named) if n.strip()}
    have = {p.stem for p in (ROOT / "benchmarks").glob("[a-z]*.py")}
    assert names == have, names ^ have
