"""The layout the architecture promises: imports run one way (shared <- drivers <-
target <- host), the project documents itself, and names nothing outside it."""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

from auvrig.shared import topics
from conftest import ROOT

LAYERS = {"shared": 0, "drivers": 1, "target": 2, "host": 3}
# host imports target only to start a daemon or an offline run (CLI, demo, campaigns), or
# to replay a log on the target's loop (auvrig replay).
HOST_MAY_IMPORT = {"auvrig.target.offline", "auvrig.target.daemon", "auvrig.target.mavlink",
                   "auvrig.target.replay"}
# ... and drivers only for a driver's own maths the CLI offers (docs/architecture.md).
HOST_MAY_IMPORT_DRIVERS = {"auvrig.drivers.calibration"}


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every auvrig package a module imports, absolute or relative, with its line."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = path.relative_to(ROOT).with_suffix("").parts[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the module's folder
                base = pkg[:len(pkg) - node.level + 1]
                name = ".".join(("auvrig", *base, *([node.module] if node.module else [])))
            else:
                name = node.module or ""
            out.append((node.lineno, name))
    return [(line, n) for line, n in out if n == "auvrig" or n.startswith("auvrig.")]


def test_imports_run_one_way():
    bad = []
    for layer, rank in LAYERS.items():
        for path in sorted((ROOT / layer).rglob("*.py")):
            for line, name in _imports(path):
                parts = name.split(".")
                if len(parts) < 2 or parts[1] not in LAYERS:
                    continue
                other = LAYERS[parts[1]]
                allowed = other <= rank and not (layer == "drivers" and parts[1] == "target")
                if layer == "host" and parts[1] == "target":
                    allowed = name in HOST_MAY_IMPORT
                if layer == "host" and parts[1] == "drivers":
                    allowed = name in HOST_MAY_IMPORT_DRIVERS
                if not allowed:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert not bad, "\n".join(bad)


def test_the_check_itself_sees_a_wrong_import(tmp_path):
    # The reader resolves relative imports too: a drivers module reaching into target.
    bad = ROOT / "drivers" / "_layout_probe.py"
    bad.write_text("from ..target import loop\n")
    try:
        assert (1, "auvrig.target") in _imports(bad)
    finally:
        bad.unlink()


def _tracked() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:  # not a checkout (an sdist): every file below the root
        return [p for p in ROOT.rglob("*") if p.is_file() and ".venv" not in p.parts]
    return [ROOT / f for f in out.stdout.splitlines()]


def test_nothing_outside_docs_names_the_teams_shared_folder():
    hits = []
    for path in _tracked():
        rel = path.relative_to(ROOT)
        if rel.parts[0] == "docs" or rel == Path("tests/test_layout.py") or not path.exists():
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if "../shared" in line or "MODEL.md" in line:
                hits.append(f"{rel}:{n}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_the_docs_and_licence_a_user_needs_are_there():
    for name in ("model.md", "architecture.md", "formats.md"):
        assert (ROOT / "docs" / name).stat().st_size > 1000, name
    assert "Apache License" in (ROOT / "LICENSE").read_text()
    model = (ROOT / "docs" / "model.md").read_text()
    for column in ("t_s", "thruster_v", "fin_deg", "heading_deg", "x_m", "y_m"):
        assert f"`{column}`" in model, column
    arch = (ROOT / "docs" / "architecture.md").read_text()
    for name in topics.TOPICS:  # every key of the one table is documented
        assert f"`{name}`" in arch, name


def _module_of(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join(("auvrig", *parts))


def test_no_module_imports_itself_round_a_cycle():
    # Every import counts, also those inside functions: a cycle is a tangle to read.
    graph: dict[str, set[str]] = {}
    for layer in LAYERS:
        for path in (ROOT / layer).rglob("*.py"):
            mod = _module_of(path)
            graph[mod] = {n for _, n in _imports(path)} - {mod}
    known = set(graph)
    # A module's own package is not an edge (importing a.b runs a's __init__ first).
    graph = {m: {n for n in deps if n in known and not m.startswith(n + ".")}
             for m, deps in graph.items()}
    state: dict[str, int] = {}
    cycles = []

    def visit(m, stack):
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append(" -> ".join(stack[stack.index(n):] + [n]))
            elif n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(cycles)


def test_python_dash_m_auvrig_is_the_command_line(tmp_path):
    import sys

    # From another folder, so the checkout's own folders on sys.path prove nothing.
    r = subprocess.run([sys.executable, "-m", "auvrig", "--version"], capture_output=True,
                       text=True, cwd=tmp_path, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("auvrig, version"), r.stderr
    r = subprocess.run([sys.executable, "-m", "auvrig", "nope"], capture_output=True,
                       text=True, cwd=tmp_path, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
