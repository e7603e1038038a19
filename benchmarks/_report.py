"""What every benchmark shares: its options (``--json FILE`` among them), how it prints
its figures (an aligned table) and writes them as JSON."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def emit(fig: dict, json_dest: str | None) -> None:
    """Print ``name value`` lines; with ``json_dest`` also JSON (``-``: stdout)."""
    for k, v in fig.items():
        print(f"{k:36s} {v:12.4g}" if isinstance(v, int | float) else f"{k:36s} {v}")
    write_json(fig, json_dest)


def write_json(data, json_dest: str | None) -> None:
    """``data`` as JSON to ``json_dest`` (a path, ``-`` for stdout, None for nowhere)."""
    if not json_dest:
        return
    text = json.dumps(data, indent=2)
    if json_dest == "-":
        print(text)
    else:
        Path(json_dest).write_text(text + "\n")


def parser(doc: str, **defaults) -> argparse.ArgumentParser:
    """The benchmark's options: ``--NAME`` for each default (of its type), then
    ``--json FILE`` (``args.json_out``). The description is ``doc``'s first line."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    for name, default in defaults.items():
        ap.add_argument("--" + name.replace("_", "-"), type=type(default), default=default)
    ap.add_argument("--json", dest="json_out", metavar="FILE",
                    help="also write the figures as JSON ('-': standard output)")
    return ap
