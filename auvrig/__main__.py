"""``python -m auvrig``: the ``auvrig`` command line."""

from auvrig.host.cli import console

console()
