"""Parameter schema: type, default, bounds, units, tunable or read-only, doc.

Every block declares its parameters as a tuple of :class:`ParamSpec`. The same
specs validate model files, ``--set`` overrides, live tuning and (for batches)
arrays of perturbed values, so one rule decides what a parameter may be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ParamError

PARAM_TYPES = ("float", "int", "bool", "str")


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a block.

    ``min``/``max`` are inclusive unless ``min_open``/``max_open`` say the bound
    itself is excluded (a mass must be > 0). ``choices`` restricts a ``str``.
    ``tunable`` parameters may change while a model runs (applied between
    ticks); the others are fixed once the model is built. ``per_vehicle``
    parameters may take one value per vehicle of a batch (an array); the others
    shape the block itself (a delay line's length, an update schedule, a
    controller's design) and take one value for the whole batch.
    """

    name: str
    type: str = "float"
    default: Any = 0.0
    min: float | None = None
    max: float | None = None
    units: str = ""
    tunable: bool = True
    doc: str = ""
    min_open: bool = False
    max_open: bool = False
    choices: tuple[str, ...] = field(default=())
    per_vehicle: bool = True

    def __post_init__(self):
        if self.type not in PARAM_TYPES:
            raise ValueError(f"param {self.name}: unknown type {self.type!r}")

    def describe_bounds(self) -> str:
        lo = "" if self.min is None else f"{'(' if self.min_open else '['}{self.min:g}"
        hi = "" if self.max is None else f"{self.max:g}{')' if self.max_open else ']'}"
        return f"{lo or '(-inf'}, {hi or 'inf)'}"

    def validate(self, value: Any, where: str = "") -> Any:
        """Return ``value`` coerced to this parameter's type, or raise ParamError.

        ``where`` prefixes the message (for example ``"block 'pid'"``). Arrays
        (batches of perturbed values) are checked element by element.
        """
        label = f"{where}: " if where else ""
        label += f"parameter '{self.name}'"
        if isinstance(value, np.ndarray):
            if self.type != "float":
                raise ParamError(f"{label}: only float parameters can vary across a batch")
            arr = np.asarray(value, dtype=float)
            if not np.all(np.isfinite(arr)):
                raise ParamError(f"{label}: batch values must be finite numbers")
            for v in (float(arr.min()), float(arr.max())):
                self._check_bounds(v, label)
            return arr
        if self.type == "bool":
            if not isinstance(value, bool | np.bool_):
                raise ParamError(f"{label}: expected true or false, got {value!r}")
            return bool(value)
        if self.type == "str":
            if not isinstance(value, str):
                raise ParamError(f"{label}: expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ParamError(f"{label}: {value!r} is not one of {', '.join(self.choices)}")
            return value
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise ParamError(f"{label}: expected a number, got {value!r}")
        if self.type == "int":
            if isinstance(value, float | np.floating) and not math.isfinite(value):
                raise ParamError(f"{label}: expected a finite number, got {value!r}")
            if isinstance(value, float | np.floating) and not float(value).is_integer():
                raise ParamError(f"{label}: expected a whole number, got {value!r}")
            value = int(value)
            if abs(value) > 2**63:  # no parameter is that large; nor may its message be
                raise ParamError(f"{label}: {_digits(value)} is too large")
        else:
            try:
                value = float(value)
            except OverflowError:  # an integer of hundreds of digits
                raise ParamError(f"{label}: {_digits(value)} is too large") from None
            if not math.isfinite(value):
                raise ParamError(f"{label}: expected a finite number, got {value!r}")
        self._check_bounds(value, label)
        return value

    def _check_bounds(self, value: float, label: str) -> None:
        unit = f" {self.units}" if self.units else ""
        if self.min is not None and (value < self.min or (self.min_open and value == self.min)):
            rel = "above" if self.min_open else "at least"
            raise ParamError(f"{label}: {value:g}{unit} out of bounds, must be {rel} {self.min:g}")
        if self.max is not None and (value > self.max or (self.max_open and value == self.max)):
            rel = "below" if self.max_open else "at most"
            raise ParamError(f"{label}: {value:g}{unit} out of bounds, must be {rel} {self.max:g}")

    @classmethod
    def from_dict(cls, name: str, d: dict[str, Any]) -> ParamSpec:
        """The inverse of :meth:`as_dict` (a row a target sent); unknown keys are ignored."""
        try:
            return cls(name=name, type=str(d.get("type", "float")), default=d.get("default"),
                       min=d.get("min"), max=d.get("max"), units=str(d.get("units", "")),
                       tunable=bool(d.get("tunable", True)), doc=str(d.get("doc", "")),
                       min_open=bool(d.get("min_open", False)),
                       max_open=bool(d.get("max_open", False)),
                       choices=tuple(d.get("choices", ())),
                       per_vehicle=bool(d.get("per_vehicle", True)))
        except (TypeError, ValueError) as exc:
            raise ParamError(f"parameter '{name}': bad schema: {exc}") from None

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready description (for ``param list`` and the docs)."""
        return {
            "type": self.type,
            "default": self.default,
            "min": self.min,
            "max": self.max,
            "units": self.units,
            "tunable": self.tunable,
            "per_vehicle": self.per_vehicle,
            "doc": self.doc,
            **({"min_open": True} if self.min_open else {}),
            **({"max_open": True} if self.max_open else {}),
            **({"choices": list(self.choices)} if self.choices else {}),
        }


def P(name: str, default: Any, units: str = "", doc: str = "", **kw) -> ParamSpec:
    """Shorthand for a ParamSpec whose type follows its default."""
    if "type" not in kw:
        kw["type"] = (
            "bool" if isinstance(default, bool)
            else "int" if isinstance(default, int)
            else "str" if isinstance(default, str)
            else "float"
        )
    return ParamSpec(name=name, default=default, units=units, doc=doc, **kw)


def _digits(value: int) -> str:
    """A huge integer named by its size, not printed whole."""
    return f"a {len(str(abs(value)))}-digit number"


def parse_text_value(spec: ParamSpec, text: str) -> Any:
    """Turn command-line text (``--set kp=2.5``) into a value of ``spec``'s type.

    The result is not yet bounds-checked; pass it to :meth:`ParamSpec.validate`.
    """
    t = text.strip()
    if spec.type == "bool":
        low = t.lower()
        if low in ("true", "1", "yes", "on"):
            return True
        if low in ("false", "0", "no", "off"):
            return False
        raise ParamError(f"parameter '{spec.name}': expected true or false, got {text!r}")
    if spec.type == "str":
        return t
    try:
        number = float(t)
    except ValueError:
        raise ParamError(f"parameter '{spec.name}': expected a number, got {text!r}") from None
    if spec.type == "int" and number.is_integer():
        return int(number)
    return number
