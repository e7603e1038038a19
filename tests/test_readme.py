"""The README's commands run as written on a fresh clone (issue 26 point 11): those of
the system identification section, the compass's and the replay's, which need only the
files the README makes (``sysid synth``) or the repository ships (tests/data/real-logs,
tests/data/golden), each
through the real console script, in order, in an empty folder."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

#: the README's command lines of these commands (the tuning section's, which run a
#: search of minutes, are tests/test_tune.py's)
WALKED = re.compile(r"^    \.venv/bin/auvrig (sysid|compass|replay) ")


def readme_commands() -> list[list[str]]:
    """Each walked command of README.md before its tuning section, as argv (a line
    ending in a backslash continued, comments dropped)."""
    text = (ROOT / "README.md").read_text()
    text = text[:text.index("## Tuning")]
    lines, out, i = text.splitlines(), [], 0
    while i < len(lines):
        line = lines[i]
        if WALKED.match(line):
            cmd = line.strip()
            while cmd.endswith("\\") and i + 1 < len(lines):
                i += 1
                cmd = cmd[:-1] + " " + lines[i].strip()
            out.append(shlex.split(cmd, comments=True))
        i += 1
    return out


def test_every_identification_command_of_the_readme_runs_as_written(tmp_path):
    cmds = readme_commands()
    kinds = {c[1] + " " + c[2] for c in cmds}
    assert {"sysid synth", "sysid damping", "sysid thruster", "sysid compare",
            "sysid discover", "compass calibrate", "sysid import-log"} <= kinds, kinds
    (tmp_path / "tests").symlink_to(ROOT / "tests")  # the shipped logs, where it says
    exe = str(Path(sys.executable).with_name("auvrig"))
    for argv in cmds:
        done = subprocess.run([exe, *argv[1:]], cwd=tmp_path, capture_output=True, text=True,
                              timeout=300)
        # a replay that differs exits 3, as its comment in the README says
        want = 3 if argv[1] == "replay" and ("--set" in argv or "--model" in argv) else 0
        assert done.returncode == want, (argv, done.stdout[-1500:], done.stderr[-1500:])
    for made in ("surge.png", "gap.png", "found.json", "paper-fixed.toml",
                 "compass-calibration.toml", "dive.csv"):
        assert (tmp_path / made).exists(), made
    assert "current" in (tmp_path / "found.json").read_text()  # the effect synth hid
    # the replay section: the what-ifs' logs and figures, the changed model's difference
    assert sum(c[1] == "replay" for c in cmds) == 5
    for made in ("k3.mcap", "k3.png", "k3-closed.mcap", "k3-closed.png", "fin.json"):
        assert (tmp_path / made).exists(), made
    import json

    assert json.loads((tmp_path / "fin.json").read_text())["first_difference"]["signal"] == \
        "fin_meas_rad"
