"""Fleet set-up: docker-compose.yml consistent with the CLI, and a target behind a router."""

from __future__ import annotations

import re
import shlex
import warnings
from pathlib import Path

import click
import yaml

from auvrig.host.cli import cli
from auvrig.shared.zconfig import open_session, session_config
from conftest import ROOT, DaemonProcess, free_port, run_cli

ENV = re.compile(r"\$\{(\w+):-([^}]*)\}")


def _expand(text: str) -> str:
    return ENV.sub(lambda m: m.group(2), text)


def _parses(args: list[str]) -> click.Context:
    """Resolve a command line against the real CLI (raises on an unknown option)."""
    ctx = cli.make_context("auvrig", list(args), resilient_parsing=False)
    cmd_ctx = ctx
    while isinstance(cmd_ctx.command, click.Group):
        with warnings.catch_warnings():  # click 8.2 folds protected_args into args
            warnings.simplefilter("ignore", DeprecationWarning)
            remaining = [*cmd_ctx.protected_args, *cmd_ctx.args]
        name, cmd, rest = cmd_ctx.command.resolve_command(cmd_ctx, remaining)
        cmd_ctx = cmd.make_context(name, rest, parent=cmd_ctx)
    return cmd_ctx


def test_compose_file_matches_the_cli():
    doc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    svc = doc["services"]
    assert set(svc) == {"zenohd", "target", "host"}
    assert svc["zenohd"]["image"].startswith("eclipse/zenoh")
    router_listen = svc["zenohd"]["command"][svc["zenohd"]["command"].index("--listen") + 1]
    port = router_listen.rsplit(":", 1)[1]
    target_args = [_expand(a) for a in svc["target"]["command"]]
    host_args = [_expand(a) for a in svc["host"]["command"]]
    t = _parses(target_args)
    assert t.command.name == "serve" and t.params["name"] == "auv1"
    assert all(ep.endswith(f"zenohd:{port}") for ep in t.params["connect"])
    h = _parses(host_args)
    assert h.command.name == "demo" and h.params["remote"]
    root = h.find_root()
    assert root.params["endpoint"].endswith(f"zenohd:{port}")
    assert root.params["target_name"] == t.params["name"]
    # The endpoint comes from an environment variable, with a default.
    raw = (ROOT / "docker-compose.yml").read_text()
    assert "${AUVRIG_ROUTER:-tcp/zenohd:7447}" in raw
    assert svc["host"]["image"] == svc["target"]["image"]
    assert (ROOT / "Dockerfile").exists()
    assert "ENTRYPOINT" in (ROOT / "Dockerfile").read_text()
    assert shlex.split("auvrig " + " ".join(target_args))[0] == "auvrig"


def test_target_and_host_meet_through_a_router(tmp_path):
    router_port = free_port()
    router_ep = f"tcp/127.0.0.1:{router_port}"
    router = open_session(session_config("router", [router_ep], None))
    try:
        d = DaemonProcess(tmp_path, "--connect", router_ep, "--autostart", "fin-control",
                          "--duration", "0")
        try:
            # The host knows only the router, never the target's own port.
            r = run_cli("--connect", router_ep, "--timeout", "15", "status", "--json", "-")
            assert r.returncode == 0, r.stderr
            assert '"state": "running"' in r.stdout
        finally:
            d.stop()
    finally:
        router.close()


def test_real_time_demo(tmp_path):
    out = tmp_path / "demo"
    r = run_cli("demo", "--seconds", "25", "--out", str(out), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "report:" in r.stdout and "host disconnected" in r.stdout
    page = (out / "report.html").read_text()
    assert "fin_ctrl.K = 1.5" in page
    # One clock: the time the demo prints for its change is the one the report marks.
    import re

    said = re.search(r"run t = +([\d.]+) s: set fin_ctrl.K = 1.5 \(took effect on tick (\d+)\)",
                     r.stdout)
    marked = re.search(r"tick (\d+) \(t = ([\d.]+) s\): fin_ctrl.K", page)
    assert said and marked, (r.stdout, page[:2000])
    assert said[2] == marked[1] and abs(float(said[1]) - float(marked[2])) < 0.006, \
        (said[0], marked[0])
    assert (out / "paper-pool.png").stat().st_size > 10_000
    assert any(Path(out).glob("*.mcap"))


def test_compose_waits_for_health_and_matches_the_zenoh_in_use():
    import re
    from importlib.metadata import version

    doc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    svc = doc["services"]
    router = svc["zenohd"]["image"].split(":")[1]
    assert router.split(".")[:2] == version("eclipse-zenoh").split(".")[:2]
    assert svc["host"]["depends_on"]["target"]["condition"] == "service_healthy"
    assert "status" in svc["target"]["healthcheck"]["test"]
    assert svc["host"].get("build") == svc["target"].get("build") == "."
    pin = re.search(r'"eclipse-zenoh>=([\d.]+),<([\d.]+)"', (ROOT / "pyproject.toml").read_text())
    assert pin and router.startswith(pin.group(1))
