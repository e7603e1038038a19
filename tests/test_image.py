"""The fleet image, without Docker (no engine runs here, and no base image can be had):
the files the Dockerfile copies, laid out as it lays them out, installed by its own RUN
steps into a fresh venv, and the commands docker-compose.yml gives each service run
from that venv (the zenohd router aside: the host meets the target directly on
loopback). The Dockerfile and the compose file stay in step with the package by this.

The fresh venv sees the pinned dependencies of .venv (a path file to a folder of links
to them, auvrig's own left out), so the install step builds and installs the package
from the copied files alone and downloads nothing; it runs with ``PIP_NO_INDEX`` and
without build isolation (setuptools comes from .venv, pinned by the test extra).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import time
import tomllib
from pathlib import Path

import yaml

from conftest import ROOT, free_port

#: the Dockerfile instructions this test knows how to play; another one fails it
KNOWN = {"FROM", "WORKDIR", "COPY", "RUN", "ENTRYPOINT"}


def dockerfile(path: Path) -> dict:
    """The Dockerfile's steps: ``copies`` [(sources, destination)], ``runs`` [command],
    ``entrypoint`` [argv], ``workdir``."""
    steps = {"copies": [], "runs": [], "entrypoint": [], "workdir": "/"}
    text = path.read_text().replace("\\\n", " ")
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        op, _, rest = line.partition(" ")
        assert op in KNOWN, f"the Dockerfile uses {op}, which tests/test_image.py does not play"
        if op == "COPY":
            *sources, dest = shlex.split(rest)
            assert not any(s.startswith("--") for s in sources), line
            steps["copies"].append((sources, dest))
        elif op == "RUN":
            steps["runs"].append(rest)
        elif op == "ENTRYPOINT":
            steps["entrypoint"] = json.loads(rest)
        elif op == "WORKDIR":
            steps["workdir"] = rest
    return steps


def test_the_image_copies_every_file_the_package_is_built_from():
    # Fast, and says which file: every package folder, the readme and the licence files
    # pyproject.toml names are among what the Dockerfile copies.
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    copied = {Path(s).as_posix() for sources, _ in dockerfile(ROOT / "Dockerfile")["copies"]
              for s in sources}
    needed = {"pyproject.toml", project["project"]["readme"],
              *project["project"].get("license-files", []),
              *project["tool"]["setuptools"]["package-dir"].values()}
    missing = sorted(n for n in needed if not any(n == c or n.startswith(c + "/")
                                                  for c in copied))
    assert not missing, f"the Dockerfile does not copy {missing}"
    runs = " ".join(dockerfile(ROOT / "Dockerfile")["runs"])
    assert "[dask]" in runs, "the image lacks the Dask extra the README starts workers with"


def _lay_out(steps: dict, into: Path) -> Path:
    """The COPY steps into ``into`` (the image's root), as Docker does them: a folder's
    contents into the destination, files into it when it is a folder (ends in ``/`` or
    takes several sources). The work directory."""
    work = into / steps["workdir"].lstrip("/")
    work.mkdir(parents=True)
    for sources, dest in steps["copies"]:
        target = into / dest.lstrip("/") if dest.startswith("/") else work / dest
        as_folder = dest.endswith("/") or len(sources) > 1
        for s in sources:
            src = ROOT / s
            assert src.exists(), f"COPY {s}: no such file in the checkout"
            if src.is_dir():
                shutil.copytree(src, target, dirs_exist_ok=True,
                                ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            else:
                if as_folder:
                    target.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, target / src.name if as_folder else target)
    return work


def _fresh_venv(where: Path) -> Path:
    """A new venv that sees .venv's packages but not auvrig (which it must install)."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(where)], check=True,
                   timeout=120)
    deps = where / "deps"
    deps.mkdir()
    site = Path(sysconfig.get_paths()["purelib"])
    for entry in site.iterdir():
        if "auvrig" not in entry.name.lower():  # its dist-info and editable finder
            (deps / entry.name).symlink_to(entry)
    purelib = subprocess.run([str(where / "bin" / "python"), "-c",
                              "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    # addsitedir, so the dependencies' own path files (their namespace packages) hold too
    Path(purelib, "deps.pth").write_text(f"import site; site.addsitedir({str(deps)!r})\n")
    return where / "bin"


def _service_argv(service: dict, entrypoint: list[str], env: dict, paths: dict) -> list[str]:
    """A compose service's command as the image runs it, with the compose file's
    ``${VAR:-default}`` from ``env`` and its volumes' container paths in ``paths``."""
    def sub(arg: str) -> str:
        arg = re.sub(r"\$\{(\w+)(?::-([^}]*))?\}", lambda m: env.get(m[1], m[2] or ""), arg)
        return paths.get(arg, arg)
    return [sub(a) for a in [*entrypoint, *service["command"]]]


def test_the_image_installs_and_its_services_run_as_compose_starts_them(tmp_path):
    steps = dockerfile(ROOT / "Dockerfile")
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    work = _lay_out(steps, tmp_path / "image")
    bin_dir = _fresh_venv(tmp_path / "venv")
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("AUVRIG_", "VIRTUAL_ENV", "PIP_"))}
    env |= {"PATH": f"{bin_dir}:{env.get('PATH', '')}", "PIP_NO_INDEX": "1",
            "PIP_NO_BUILD_ISOLATION": "0", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    for run in steps["runs"]:
        argv = shlex.split(run)
        if argv[0] == "pip":  # the image's pip is its python's: so is the venv's
            argv = [str(bin_dir / "python"), "-m", "pip", *argv[1:]]
        done = subprocess.run(argv, cwd=work, env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, f"RUN {run}:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    # The package is the one built from the copied files, with the Dask extra's needs met.
    shutil.rmtree(work / "auvrig")  # (a package folder left beside it must not be what runs)
    probe = subprocess.run(
        [str(bin_dir / "python"), "-c",
         "import auvrig.host.cli, importlib.metadata as m, distributed; "
         "print(auvrig.host.cli.__file__); print(m.metadata('auvrig').get_all('Provides-Extra'))"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert probe.returncode == 0, probe.stderr
    where, extras = probe.stdout.splitlines()
    assert str(tmp_path / "venv") in where and "dask" in extras, probe.stdout

    entry = [str(bin_dir / steps["entrypoint"][0]), *steps["entrypoint"][1:]]
    services = compose["services"]
    built = [name for name, s in services.items() if s.get("build")]
    assert set(built) == {"target", "host"}, built
    # Loopback instead of the compose network: the target listens on a free port of
    # 127.0.0.1 (the compose file's 0.0.0.0) and connects to a router that is not there;
    # the host and the health check reach it where it listens.
    listen, absent = free_port(), free_port()
    to_target = {"AUVRIG_ROUTER": f"tcp/127.0.0.1:{listen}"}
    dirs = {}
    for name in built:
        for volume in services[name].get("volumes", []):
            inside = volume.split(":")[1]
            dirs[inside] = str(tmp_path / name / inside.strip("/"))
            Path(dirs[inside]).mkdir(parents=True)
    target_argv = [a.replace("0.0.0.0:7448", f"127.0.0.1:{listen}") for a in _service_argv(
        services["target"], entry, {"AUVRIG_ROUTER": f"tcp/127.0.0.1:{absent}"}, dirs)]
    assert f"tcp/127.0.0.1:{listen}" in target_argv, target_argv
    target = subprocess.Popen(target_argv, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        check = services["target"]["healthcheck"]
        health = [entry[0], *[re.sub(r"\$\{AUVRIG_ROUTER(:-[^}]*)?\}",
                                     to_target["AUVRIG_ROUTER"], a) for a in check["test"][2:]]]
        assert check["test"][:2] == ["CMD", "auvrig"], check["test"]
        deadline = time.monotonic() + 60
        while True:
            ok = subprocess.run(health, cwd=tmp_path, env=env, capture_output=True, text=True,
                                timeout=30)
            if ok.returncode == 0:
                break
            assert target.poll() is None, target.stdout.read()
            assert time.monotonic() < deadline, ok.stdout + ok.stderr
            time.sleep(1.0)
        # The host's command, as compose gives it, the demo's shortest run appended (it
        # reconnects at 20 s).
        host_env = env | {k: re.sub(r"\$\{AUVRIG_ROUTER(:-[^}]*)?\}",
                                    to_target["AUVRIG_ROUTER"], str(v))
                          for k, v in services["host"].get("environment", {}).items()}
        host_argv = _service_argv(services["host"], entry, to_target, dirs) + ["--seconds", "25"]
        done = subprocess.run(host_argv, cwd=tmp_path, env=host_env, capture_output=True,
                              text=True, timeout=240)
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
        out = Path(dirs["/out"])
        assert list(out.glob("*.mcap")) and list(out.glob("*.html")), sorted(out.iterdir())
        # the target wrote its run's log where compose mounts its volume
        assert list(Path(dirs["/logs"]).rglob("*.mcap")), sorted(Path(dirs["/logs"]).rglob("*"))
    finally:
        os.killpg(target.pid, 15)
        try:
            target.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(target.pid, 9)
            target.wait(timeout=10)
