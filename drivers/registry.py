"""Driver back-ends by type name: built-ins plus the entry-point group ``auvrig.drivers``."""

from __future__ import annotations

from functools import lru_cache
from importlib.metadata import entry_points

from auvrig.shared.errors import ParamError
from auvrig.shared.plugins import load_registry

from .altimeter import AnalogAltimeter
from .base import ROLES, Driver
from .compass import SerialCompass
from .sim_compass import SimCompass
from .sim_pc104 import SimPc104

BUILTINS: tuple[type[Driver], ...] = (SerialCompass, AnalogAltimeter, SimCompass, SimPc104)
ENTRY_POINT_GROUP = "auvrig.drivers"


_BROKEN: dict[str, str] = {}


@lru_cache(maxsize=1)
def drivers() -> dict[str, type[Driver]]:
    """Every driver back-end by type name: built-ins, then entry-point plugins."""
    reg = load_registry(entry_points(group=ENTRY_POINT_GROUP), Driver, BUILTINS, _BROKEN)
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
