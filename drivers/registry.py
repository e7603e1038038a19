"""Driver back-ends by type name: built-ins plus the entry-point group ``auvrig.drivers``."""

from __future__ import annotations

from functools import lru_cache
from importlib.metadata import entry_points

from auvrig.shared.errors import ParamError

from .altimeter import AnalogAltimeter
from .base import Driver
from .compass import SerialCompass
from .sim_devices import SimCompass
from .sim_pc104 import SimPc104

BUILTINS: tuple[type[Driver], ...] = (SerialCompass, AnalogAltimeter, SimCompass, SimPc104)
ENTRY_POINT_GROUP = "auvrig.drivers"


@lru_cache(maxsize=1)
def drivers() -> dict[str, type[Driver]]:
    reg = {cls.type_name: cls for cls in BUILTINS}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in reg:
            continue
        try:
            cls = ep.load()
        except Exception:  # a broken plugin leaves the built-ins usable
            continue
        if isinstance(cls, type) and issubclass(cls, Driver) and cls.type_name == ep.name:
            reg[ep.name] = cls
    return reg


def driver_type(name: str) -> type[Driver]:
    try:
        return drivers()[name]
    except KeyError:
        raise ParamError(f"unknown driver type '{name}' "
                         f"(known: {', '.join(sorted(drivers()))})") from None
