"""How auvrig's names and units map onto MAVLink's: parameter ids and PWM.

Parameter ids. MAVLink names a parameter with at most 16 characters; ground
stations upper-case what the user types. ``block.param`` becomes
``BLOCK_PARAM`` upper-cased (``fin_ctrl.K`` -> ``FIN_CTRL_K``). A longer name is
abbreviated, its words shortened step by step until it fits (:data:`STEPS`):
first the block's words lose their inner vowels, then the parameter's, then the
block's words are cut to three letters, then to initials, then the parameter's
to three letters (``altimeter.max_range_m`` -> ``ALTMTR_MX_RNG_M``,
``mission.turn_speed_rps`` -> ``MSSN_TRN_SPD_RPS``); the first form that fits
and no earlier name took is its id. Two names that still meet get a counter
(``_2``), and only a name that nothing shortens enough gets 4 hex digits of
its CRC-32 (``VEHICLE_CUR_xxxx``): ids are stable from run to run for the same
model, unique within it, and readable. ``auvrig param list --mavlink`` lists
them. Values travel as REAL32: whole numbers for ints and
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


def _vowelless(word: str) -> str:
    """A word without its inner vowels (a word of three letters or fewer as it is)."""
    return word if len(word) <= 3 else word[0] + re.sub(r"[AEIOU]", "", word[1:])


#: how a name's words are shortened, in turn: (block words, parameter words) -> the id's
STEPS = (
    lambda b, p: (b, p),
    lambda b, p: ([_vowelless(w) for w in b], p),
    lambda b, p: ([_vowelless(w) for w in b], [_vowelless(w) for w in p]),
    lambda b, p: ([w[:3] for w in b], [_vowelless(w) for w in p]),
    lambda b, p: ([w[0] for w in b], [_vowelless(w) for w in p]),
    lambda b, p: ([w[0] for w in b], [_vowelless(w)[:3] for w in p]),
)


def readable_ids(name: str) -> list[str]:
    """The ids ``name`` may take, most readable first (see the module doc)."""
    block, _, param = name.partition(".")
    words = [[w for w in _BAD.sub("_", part.upper()).split("_") if w] for part in (block, param)]
    out = []
    for step in STEPS:
        b, p = step(*words)
        pid = "_".join(b + p)
        if pid and pid not in out:
            out.append(pid)
    return out


def param_ids(names: list[str], given: dict[str, str] | None = None) -> dict[str, str]:
    """``block.param`` -> MAVLink id, for every name (deterministic, unique, readable:
    see the module doc); ``given``: ids a model file sets (``mavlink_id``), kept as
    they are, the others made around them."""
    wanted = set(names)
    given = {n: pid for n, pid in (given or {}).items() if n in wanted}
    out: dict[str, str] = dict(given)
    used: set[str] = set(given.values())
    for name in names:
        if name in given:
            continue
        forms = readable_ids(name)
        pid = next((f for f in forms if len(f) <= MAX_ID and f not in used), None)
        if pid is None:  # every form taken or too long: the shortest, counted
            short = min(forms, key=len) if forms else "P"
            for n in range(2, 100):
                tail = f"_{n}"
                cand = short[:MAX_ID - len(tail)].rstrip("_") + tail
                if cand not in used:
                    pid = cand
                    break
        if pid is None or len(pid) > MAX_ID:  # the last resort: a hash
            base = _BAD.sub("_", name.replace(".", "_").upper())
            crc = zlib.crc32(name.encode())
            while True:
                pid = f"{base[:11]}_{crc & 0xFFFF:04X}"
                if pid not in used:
                    break
                crc = (crc * 1103515245 + 12345) & 0xFFFFFFFF
        used.add(pid)
        out[name] = pid
    return {n: out[n] for n in names}


def row_ids(rows: list[dict]) -> dict[str, str]:
    """:func:`param_ids` of parameter table rows (those with a MAVLink form, in order),
    each row's own ``mavlink_id`` (the model file's) kept."""
    return param_ids([r["name"] for r in rows],
                     {r["name"]: r["mavlink_id"] for r in rows if r.get("mavlink_id")})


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
