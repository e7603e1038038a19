"""Driver back-ends by type name: every one from the entry-point group ``auvrig.drivers``,
ours (pyproject.toml) exactly as a third party's; a third party's may not take the name
of one of ours."""

from __future__ import annotations

from functools import lru_cache
from importlib.metadata import entry_points

from auvrig.shared.errors import ParamError
from auvrig.shared.plugins import load_registry

from .base import ROLES, Driver

ENTRY_POINT_GROUP = "auvrig.drivers"
#: the drivers auvrig ships (pyproject.toml registers them): without them the package's
#: metadata is missing, which is said rather than leaving a target with no drivers
OWN = ("serial-compass", "sim-compass", "sim-pc104", "analog-altimeter")


_BROKEN: dict[str, str] = {}


@lru_cache(maxsize=1)
def drivers() -> dict[str, type[Driver]]:
    """Every driver back-end by type name, from the entry points."""
    reg = load_registry(entry_points(group=ENTRY_POINT_GROUP), Driver, (), _BROKEN)
    missing = [n for n in OWN if n not in reg]
    if missing:
        raise ParamError(f"auvrig's own drivers {', '.join(missing)} are not registered: its "
                         "package metadata (entry points) is missing; install it "
                         "(pip install -e .) rather than running from the source tree")
    for name, cls in list(reg.items()):
        if cls.role not in ROLES:  # a back-end says what kind of device it is
            _BROKEN[name] = f"role {cls.role!r} is not one of {', '.join(ROLES)}"
            del reg[name]
    return reg


def driver_type(name: str) -> type[Driver]:
    try:
        return drivers()[name]
    except KeyError:
        why = f"; plugin {_BROKEN[name]}" if name in _BROKEN else ""
        raise ParamError(f"unknown driver type '{name}' "
                         f"(known: {', '.join(sorted(drivers()))}{why})") from None
