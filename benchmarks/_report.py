"""How benchmarks print their figures: an aligned table, and JSON on request."""

from __future__ import annotations

import json
from pathlib import Path


def emit(fig: dict, json_dest: str | None) -> None:
    """Print ``name value`` lines; with ``json_dest`` also JSON (``-``: stdout)."""
    for k, v in fig.items():
        print(f"{k:36s} {v:12.4g}" if isinstance(v, int | float) else f"{k:36s} {v}")
    if json_dest:
        text = json.dumps(fig, indent=2)
        if json_dest == "-":
            print(text)
        else:
            Path(json_dest).write_text(text + "\n")
