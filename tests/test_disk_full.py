"""A full log disk (issue 23 point 9): said as "log disk full" in one line, a run without a
log only when the configuration says so, and a run stopped on a full disk closed.

The daemon's file-size limit (RLIMIT_FSIZE, ``fsize_limit=``) stands in for a full disk:
a write past it fails with EFBIG as one on a full disk fails with ENOSPC.
"""

from __future__ import annotations

import json
import resource
import time
from pathlib import Path

from conftest import run_cli

# Zenoh's shared-memory segment is a file too: off, so a limit of a few hundred bytes
# leaves only the run's log unable to start.
NO_SHM = "[zenoh.transport.shared_memory]\nenabled = false\n"
#: smaller than a run log's first records (about 1.4 kB), larger than a manifest (~520 B)
TINY_FSIZE_BYTES = 1000
#: the log fills up a few seconds into a paper-pool run
MID_RUN_FSIZE_BYTES = 48_000


def wait_until(fn, timeout_s: float = 20.0, every_s: float = 0.1):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if value := fn():
            return value
        time.sleep(every_s)
    raise AssertionError(f"not within {timeout_s:g} s")


def output_of(d) -> str:
    return Path(d.out.name).read_text()


def test_serve_autostart_on_a_full_log_disk_says_so_in_one_line(daemon):
    d = daemon("--autostart", "paper-pool", config=NO_SHM, fsize_limit=TINY_FSIZE_BYTES)
    line = wait_until(lambda: next((ln for ln in output_of(d).splitlines()
                                    if "autostart of paper-pool refused" in ln), None))
    assert "log disk full" in line, line
    out = output_of(d)
    assert "Traceback" not in out and "internal error" not in out, out
    assert d.proc.poll() is None  # booted anyway: reachable, so its disk can be freed
    with d.client() as t:
        st = t.status()
    assert st["state"] == "loaded" and "log disk full" in st["log_error"], st
    assert "\n" not in st["log_error"]


def test_start_on_a_full_log_disk_answers_one_line(daemon):
    d = daemon(config=NO_SHM, fsize_limit=TINY_FSIZE_BYTES)
    base = ["--connect", d.endpoint, "--timeout", "30"]
    assert run_cli(*base, "load", "paper-pool", timeout=60).returncode == 0
    r = run_cli(*base, "start", "--duration", "0", timeout=60)
    assert r.returncode == 1, r.stdout + r.stderr
    assert r.stderr.strip().count("\n") == 0, r.stderr
    assert "log disk full" in r.stderr and "internal error" not in r.stderr, r.stderr
    with d.client() as t:  # the daemon serves on
        assert t.status()["state"] == "loaded"
    assert "Traceback" not in output_of(d)


def test_run_without_log_when_the_configuration_says_so(daemon):
    config = '[target]\nlog_full = "run_without_log"\n' + NO_SHM
    d = daemon("--autostart", "paper-pool", "--duration", "0", config=config,
               fsize_limit=TINY_FSIZE_BYTES)
    with d.client() as t:
        st = wait_until(lambda: (s := t.status())["ticks"] > 50 and s)
        assert st["state"] == "running" and st["logging"] is False, st
        assert st["log_error"].startswith("running without a log: "), st["log_error"]
        assert "log disk full" in st["log_error"] and "\n" not in st["log_error"]
        t.stop()
        assert t.status()["state"] == "loaded"
    assert "Traceback" not in output_of(d)


def test_a_run_stopped_on_a_full_disk_is_closed_and_its_manifest_written_when_room(daemon):
    d = daemon("--autostart", "paper-pool", "--duration", "0",
               fsize_limit=MID_RUN_FSIZE_BYTES)
    pid = d.proc.pid
    with d.client(timeout_s=15.0) as t:
        st = wait_until(lambda: (s := t.status()) and not s.get("logging", True) and s,
                        timeout_s=30.0)
        assert "log disk full" in st["log_error"], st["log_error"]
        run = st["run"]
        # Now not even a manifest fits: the closing one is refused.
        resource.prlimit(pid, resource.RLIMIT_FSIZE, (200, MID_RUN_FSIZE_BYTES))
        t0 = time.monotonic()
        assert t.stop()["run"] == run
        assert time.monotonic() - t0 < 5.0
        st = t.status()
        assert st["state"] == "loaded" and st["loop_threads"] == 0, st
        manifest = d.log_dir / f"{run}.json"
        assert json.loads(manifest.read_text())["stop"] is None  # refused: held
        entry = {r["run"]: r for r in t.logs()}[run]
        assert entry["stop"] is not None  # listed closed meanwhile
        # Room again: the held manifest is written with no host asking.
        resource.prlimit(pid, resource.RLIMIT_FSIZE, (MID_RUN_FSIZE_BYTES,) * 2)
        doc = wait_until(lambda: (m := json.loads(manifest.read_text()))["stop"] and m,
                         timeout_s=15.0)
    assert "log disk full" in doc["stop_reason"] and doc["ticks"] > 0, doc
    assert not manifest.with_suffix(".json.tmp").exists()
    assert "Traceback" not in output_of(d)
