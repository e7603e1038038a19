"""The ``auvrig`` command line, one module per command group.

:mod:`.root` holds the root group and ``main``; :mod:`.output` the one
output layer (text, tables, ``--json``); each other module adds its group's
commands to the root group when imported here.
"""

from __future__ import annotations

from . import (  # noqa: F401
    campaign,
    compass,
    demo,
    foxglove,
    logs,
    mission,
    models,
    params,
    replay,
    run,
    scope,
    sysid,
    target,
    tune,
)
from .root import cli, console, main

__all__ = ["cli", "console", "main"]
