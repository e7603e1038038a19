"""What software made a run: the package version and a fingerprint of the maths.

A run log records both (metadata ``auvrig.run``), so a replay can say when the log was
made by other software: another version, or the same version number with other block or
engine code (a development tree).
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

from . import __version__

#: the folders whose code computes a run's signals: the engine and auvrig's own blocks
_MATHS = ("model", "blocks")


@lru_cache(maxsize=1)
def maths_sha256() -> str:
    """SHA-256 over the source of the engine and auvrig's own blocks (their ``.py`` files,
    by name, in order); plugin blocks are not covered. Read once a process (~1 ms)."""
    h = hashlib.sha256()
    root = Path(__file__).parent
    for folder in _MATHS:
        for f in sorted((root / folder).glob("*.py")):
            h.update(f"{folder}/{f.name}\0".encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def made_with() -> dict[str, str]:
    """The ``auvrig.run`` fields naming the software: version and maths fingerprint."""
    return {"auvrig_version": __version__, "maths_sha256": maths_sha256()}
