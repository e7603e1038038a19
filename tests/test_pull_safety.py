"""``logs pull`` against a hostile target and a hostile output folder (issue 23, points 7
and 13): it never writes through a symbolic link or into a FIFO or folder, refuses a
size over the limit or the free disk and bytes beyond what the target stated, skips a
bad run name under ``--all``; the MAVLink endpoint bounds queued LOG_REQUEST_DATA; an
error line never echoes a huge Zenoh setting whole."""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from auvrig.host.client import Target
from auvrig.shared.errors import AuvrigError
from conftest import DaemonProcess, run_cli

VICTIM_TEXT = "precious\n"


@pytest.fixture(scope="module")
def target(tmp_path_factory):
    """One daemon for the module with one short closed run: (daemon, run id, its size)."""
    d = DaemonProcess(tmp_path_factory.mktemp("pullsafety"))
    try:
        d.wait_ready()
        with d.client() as t:
            t.load("fin-control")
            run = t.start()["run"]
            time.sleep(0.3)
            t.stop()
            size = next(r for r in t.logs() if r["run"] == run)["size"]
        yield d, run, size
    finally:
        d.stop()


def _pull_cli(d, *args: str):
    return run_cli("--connect", d.endpoint, "logs", "pull", *args, timeout=60)


def _one_line_refusal(r, *words: str) -> str:
    """The CLI's standard error when it refused in one line naming ``words``."""
    err = r.stderr.strip()
    assert r.returncode == 1, (r.returncode, r.stdout, err[:2000])
    assert "\n" not in err and "internal error" not in err, err[:2000]
    for w in words:
        assert w in err, err
    return err


def _nothing_pulled(out: Path, run: str) -> None:
    assert not (out / f"{run}.mcap").exists() and not (out / f"{run}.mcap.part").exists()


# --- point 7: links, FIFOs, folders ---------------------------------------------------
@pytest.mark.parametrize("name", ["json", "mcap.part", "mcap"])
def test_a_link_to_an_existing_file_is_refused_and_the_file_is_left_alone(target, tmp_path,
                                                                          name):
    d, run, _ = target
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text(VICTIM_TEXT)
    (out / f"{run}.{name}").symlink_to(victim)
    _one_line_refusal(_pull_cli(d, run, "--out", str(out)), "symbolic link", name)
    assert victim.read_text() == VICTIM_TEXT
    assert (out / f"{run}.{name}").is_symlink()


@pytest.mark.parametrize("name", ["json", "mcap.part", "mcap"])
def test_a_dangling_link_is_refused_and_its_target_not_created(target, tmp_path, name):
    d, run, _ = target
    out = tmp_path / "out"
    out.mkdir()
    nowhere = tmp_path / "nowhere"
    (out / f"{run}.{name}").symlink_to(nowhere)
    _one_line_refusal(_pull_cli(d, run, "--out", str(out)), "symbolic link")
    assert not nowhere.exists()


def test_a_log_already_here_with_a_dangling_manifest_link_creates_nothing(target, tmp_path):
    d, run, _ = target
    out = tmp_path / "out"
    with d.client() as t:
        t.pull(run, out)
        (out / f"{run}.json").unlink()
        nowhere = tmp_path / "nowhere.json"
        (out / f"{run}.json").symlink_to(nowhere)
        with pytest.raises(AuvrigError, match="symbolic link"):
            t.pull(run, out)  # the log is verified as already here; the manifest is not
    assert not nowhere.exists()


@pytest.mark.parametrize("name", ["mcap.part", "json", "mcap"])
def test_a_fifo_in_the_way_is_refused_at_once(target, tmp_path, name):
    d, run, _ = target
    out = tmp_path / "out"
    out.mkdir()
    fifo = out / f"{run}.{name}"
    os.mkfifo(fifo)
    outcome: list = []

    def pull():
        with d.client() as t:
            try:
                outcome.append(t.pull(run, out))
            except AuvrigError as exc:
                outcome.append(exc)

    t0 = time.monotonic()
    worker = threading.Thread(target=pull, daemon=True)
    worker.start()
    worker.join(2.0)
    hung = worker.is_alive()
    if hung:  # release an open(2) waiting for a reader, so the thread can end
        with contextlib.suppress(OSError):
            os.close(os.open(fifo, os.O_RDONLY | os.O_NONBLOCK))
        worker.join(5.0)
    assert not hung, f"the pull hung on a FIFO at {fifo.name}"
    assert time.monotonic() - t0 < 2.0
    assert len(outcome) == 1 and isinstance(outcome[0], AuvrigError), outcome
    assert "FIFO" in str(outcome[0]) and "\n" not in str(outcome[0])
    assert fifo.is_fifo()  # left as it was


def test_a_final_path_that_is_a_folder_is_refused_in_one_line(target, tmp_path):
    d, run, _ = target
    out = tmp_path / "out"
    (out / f"{run}.mcap").mkdir(parents=True)
    _one_line_refusal(_pull_cli(d, run, "--out", str(out)), "folder")
    assert (out / f"{run}.mcap").is_dir()


def test_an_out_that_is_a_file_is_refused_in_one_line(target, tmp_path):
    d, run, _ = target
    out = tmp_path / "a-file"
    out.write_text(VICTIM_TEXT)
    _one_line_refusal(_pull_cli(d, run, "--out", str(out)), str(out), "not a folder")
    assert out.read_text() == VICTIM_TEXT


# --- point 13 (a): sizes -------------------------------------------------------------
def test_max_size_refuses_a_larger_log_before_anything_is_written(target, tmp_path):
    d, run, size = target
    assert size > 1024
    out = tmp_path / "out"
    _one_line_refusal(_pull_cli(d, run, "--out", str(out), "--max-size", "1K"),
                      "pull limit", f"{size:,d}")
    _nothing_pulled(out, run)
    r = _pull_cli(d, run, "--out", str(out), "--max-size", f"{size}")  # exactly: taken
    assert r.returncode == 0, r.stderr
    r = _pull_cli(d, run, "--out", str(out), "--max-size", "lots")
    assert r.returncode == 2 and "not a size" in r.stderr


def test_a_manifest_claiming_more_than_the_default_limit_is_refused(target, tmp_path):
    """The daemon lists the manifests in its log folder as they are on disk: edit one, as
    a hostile target would state it."""
    d, run, _ = target
    path = d.log_dir / f"{run}.json"
    original = path.read_text()
    try:
        path.write_text(json.dumps({**json.loads(original), "size": 5 << 30}))  # 5 GiB
        out = tmp_path / "out"
        _one_line_refusal(_pull_cli(d, run, "--out", str(out)), "5,368,709,120 bytes",
                          "pull limit")
        _nothing_pulled(out, run)
    finally:
        path.write_text(original)


def test_a_log_larger_than_the_free_disk_is_refused(target, tmp_path, monkeypatch):
    import shutil

    d, run, size = target
    real = shutil.disk_usage

    def small_disk(path):
        return real(path)._replace(free=size // 2)

    monkeypatch.setattr(shutil, "disk_usage", small_disk)
    out = tmp_path / "out"
    with d.client() as t, pytest.raises(AuvrigError, match="free") as err:
        t.pull(run, out)
    assert f"{size:,d} bytes to pull" in str(err.value)
    _nothing_pulled(out, run)


def test_a_target_sending_more_than_it_stated_is_refused(target, tmp_path):
    d, run, size = target
    out = tmp_path / "out"
    with d.client() as t:
        honest = t.read_chunk

        def generous(run_, offset, length):
            meta, data = honest(run_, offset, length)
            return meta, data + b"\0" * 100_000  # more than was asked for

        t.read_chunk = generous
        with pytest.raises(AuvrigError, match="beyond the") as err:
            t.pull(run, out)
    assert f"{size:,d} it stated" in str(err.value)
    part = out / f"{run}.mcap.part"
    assert not (out / f"{run}.mcap").exists()
    assert not part.exists() or part.stat().st_size <= size  # never a byte past it


# --- point 13 (b): --all goes on past a bad run name ----------------------------------
BAD_NAMES = ["../../evil", "a/b", "line\nbreak", "x" * 5000, 42, None]


def test_pull_all_skips_bad_run_names_says_so_and_exits_1(target, tmp_path, monkeypatch,
                                                          capsys):
    from auvrig.host.cli import main

    d, run, _ = target
    honest = Target.logs

    def hostile_logs(self):
        runs = honest(self)
        good = next(r for r in runs if r["run"] == run)
        return [{**good, "run": name} for name in BAD_NAMES] + runs

    monkeypatch.setattr(Target, "logs", hostile_logs)
    out = tmp_path / "out"
    rc = main(["--connect", d.endpoint, "logs", "pull", "--all", "--out", str(out),
               "--json", str(tmp_path / "pulled.json")])
    err = capsys.readouterr().err
    assert rc == 1
    assert (out / f"{run}.mcap").is_file()  # the good run after the bad ones was pulled
    lines = [ln for ln in err.splitlines() if ln.strip()]
    skipped = [ln for ln in lines if "skipped run" in ln]
    assert len(skipped) == len(BAD_NAMES), err
    assert all(len(ln) < 1000 and "plain file name" in ln for ln in skipped), err
    assert f"{len(BAD_NAMES)} of {len(BAD_NAMES) + 1} runs skipped" in lines[-1]
    assert len(lines) == len(BAD_NAMES) + 1, err  # one line each, and the summary
    rows = json.loads((tmp_path / "pulled.json").read_text())
    assert sum("error" in r for r in rows) == len(BAD_NAMES)
    assert any(r.get("run") == run and r.get("path") for r in rows)
    outside = (out / "../../evil.mcap").resolve()
    assert not outside.exists() and not outside.with_suffix(".json").exists()


# --- point 13 (c): LOG_REQUEST_DATA is bounded ----------------------------------------
def test_log_request_data_queues_a_bounded_number_of_ranges_newest_kept(tmp_path):
    from auvrig.target.mavlink_services import Logs

    log = tmp_path / "r.mcap"
    log.write_bytes(os.urandom(200_000))
    sent = []
    # the log service alone, no socket: an endpoint with only what the service uses
    ep = SimpleNamespace(target=SimpleNamespace(closed_runs=lambda: [{"run": "r"}],
                                                log_path=lambda run_id: tmp_path
                                                / f"{run_id}.mcap"),
                         mav=SimpleNamespace(log_data_send=lambda *a: sent.append(a)))
    logs = Logs(ep)
    n_requests = 50_000
    try:
        for i in range(n_requests):  # an unsigned peer asking faster than it is served
            logs.data(SimpleNamespace(id=1, ofs=i * 3, count=90))
        ranges = logs.download["ranges"]
        assert len(ranges) <= 1000  # bounded: not one entry per request
        assert ranges[-1][0] == (n_requests - 1) * 3  # the newest request is queued
        assert ranges[0][0] == (n_requests - len(ranges)) * 3  # the oldest were dropped
    finally:
        logs.close()
    assert sent == []  # queued only; nothing answered for a valid log id


# --- point 13 (d): a huge Zenoh setting is cut in the error line ----------------------
def test_a_huge_zenoh_setting_is_cut_in_the_error_line(tmp_path):
    """2 MB, not the issue's 50 MB: Zenoh's own parser takes about 80 bytes of memory per
    byte of a value (4 GB for 50 MB), too much beside other tests; the cut is the same."""
    huge = "x" * 2_000_000
    cfg = tmp_path / "zenoh.toml"
    cfg.write_text(f'[zenoh]\nmode = "{huge}"\n')
    r = run_cli("--zenoh-config", str(cfg), "logs", "list", timeout=60)
    err = r.stderr.strip()
    assert r.returncode == 1 and "\n" not in err, err[:2000]
    assert "'mode'" in err and "2,000,002 characters" in err
    assert len(err) < 1000, len(err)
    key = "k" * 2_000_000
    cfg.write_text(f'[zenoh]\n"{key}" = 1\n')
    r = run_cli("--zenoh-config", str(cfg), "logs", "list", timeout=60)
    err = r.stderr.strip()
    assert r.returncode == 1 and "\n" not in err and len(err) < 1000, err[:2000]
