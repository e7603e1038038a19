"""How auvrig's names and units map onto MAVLink's: parameter ids and PWM.

Parameter ids. MAVLink names a parameter with at most 16 characters; ground
stations upper-case what the user types. ``block.param`` becomes
``BLOCK_PARAM`` upper-cased (``fin_ctrl.K`` -> ``FIN_CTRL_K``). A longer name
keeps its first 11 characters, then ``_`` and 4 hex digits of the CRC-32 of
the full name (``vehicle.current_dir_deg`` -> ``VEHICLE_CUR_xxxx``), so ids
are stable from run to run and unique within a model (a clash, vanishingly
rare, bumps the digits). Values travel as REAL32: whole numbers for ints and
bools (0/1), and the index into the choices for a choice (str) parameter
(``select.select`` = 1 means the second option).

PWM. Servo outputs are 1100-1900 us around 1500: the thruster channel maps
``pwm = 1500 + 400 V / thruster_full_v`` and the fin channel ``pwm = 1500 +
400 angle_deg / fin_full_deg``. The target's endpoint and ``auvrig sysid
import-log`` use the same :class:`PwmMap`, so a log made through either reads
back in the same units.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass
from typing import Any

MAX_ID = 16
_BAD = re.compile(r"[^A-Z0-9_]")


def param_ids(names: list[str]) -> dict[str, str]:
    """``block.param`` -> MAVLink id, for every name (deterministic, unique)."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for name in names:
        base = _BAD.sub("_", name.replace(".", "_").upper())
        if len(base) <= MAX_ID and base not in used:
            pid = base
        else:
            crc = zlib.crc32(name.encode())
            while True:
                pid = f"{base[:11]}_{crc & 0xFFFF:04X}"
                if pid not in used:
                    break
                crc = (crc * 1103515245 + 12345) & 0xFFFFFFFF
        used.add(pid)
        out[name] = pid
    return out


def to_wire(spec, value: Any, choices: tuple[str, ...] = ()) -> float:
    """A parameter value as the REAL32 MAVLink carries (see the module doc);
    ``choices``: what a str parameter may be (``ParamTable.choices``)."""
    if spec.type == "str":
        return float(list(choices).index(value)) if value in choices else -1.0
    return float(value)


def real32_decimal(value: float) -> float:
    """A REAL32 off the wire as the decimal its sender typed: the shortest decimal that
    rounds to the same float32 (``param set FIN_CTRL_K 1.8`` arrives as
    1.7999999523162842 and is 1.8). Not finite: as it is."""
    import numpy as np

    if value != value or value in (float("inf"), float("-inf")):
        return value
    return float(str(np.float32(value)))


def from_wire(spec, value: float, choices: tuple[str, ...] = ()) -> Any:
    """A REAL32 from MAVLink as the parameter's type; ValueError names what is wrong."""
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"{value} is not a finite number")
    if spec.type == "float":
        return float(value)
    if not float(value).is_integer():
        raise ValueError(f"{spec.name} takes whole numbers, got {value:g}")
    i = int(value)
    if spec.type == "int":
        return i
    if spec.type == "bool":
        if i not in (0, 1):
            raise ValueError(f"{spec.name} is 0 or 1, got {i}")
        return bool(i)
    if spec.type == "str":
        if not choices:
            raise ValueError(f"{spec.name} is free text; it cannot be set over MAVLink")
        if not 0 <= i < len(choices):
            raise ValueError(f"{spec.name} takes 0..{len(choices) - 1} "
                             f"({', '.join(choices)}), got {i}")
        return choices[i]
    raise ValueError(f"{spec.name}: type {spec.type} has no MAVLink form")


def wire_able(spec, choices: tuple[str, ...] = ()) -> bool:
    """Whether a parameter has a MAVLink form (free-text strings do not)."""
    return spec.type != "str" or bool(choices)


@dataclass(frozen=True)
class PwmMap:
    """PWM (us) <-> thruster voltage (V) and fin angle (deg); see the module doc."""

    center_us: float = 1500.0
    half_range_us: float = 400.0
    thruster_full_v: float = 10.0
    fin_full_deg: float = 35.0

    def __post_init__(self):
        for k in ("half_range_us", "thruster_full_v", "fin_full_deg"):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k} must be positive")

    def volts_to_pwm(self, v: float) -> int:
        return self._pwm(v / self.thruster_full_v)

    def deg_to_pwm(self, deg: float) -> int:
        return self._pwm(deg / self.fin_full_deg)

    def pwm_to_volts(self, pwm):
        return (pwm - self.center_us) / self.half_range_us * self.thruster_full_v

    def pwm_to_deg(self, pwm):
        return (pwm - self.center_us) / self.half_range_us * self.fin_full_deg

    def _pwm(self, frac: float) -> int:
        frac = max(-1.0, min(1.0, frac))
        return int(round(self.center_us + self.half_range_us * frac))
