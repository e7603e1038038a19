"""The parameter table of a model: the one place a parameter change is decided.

Every path that names or changes a parameter goes through :class:`ParamTable`:
model files and ``--set``/``--scale`` (:meth:`ModelSpec.with_params`), the
target's store (Zenoh and MAVLink sets, :mod:`auvrig.target.paramstore`), the
engine's live changes and batch values, the command line's typed values,
campaign files and MAVLink's choice indices. It resolves ``block.param``
names, coerces and bounds-checks values (:meth:`ParamSpec.validate`), decides
tunable against read-only for a running model, and checks each touched
block's own cross-parameter rules (``out_min <= out_max``) against the values
the change will meet.

A table is built from a model (:meth:`ParamTable.of_model`) or from the rows
a target sends (:meth:`ParamTable.from_rows`, no block rules: the target
checks those itself).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from difflib import get_close_matches
from typing import Any

import numpy as np

from ..errors import ParamError
from ..params import ParamSpec, parse_text_value

#: at most this many values in one change set (a request is bounded work)
MAX_VALUES_PER_SET = 1000


def split_param_name(full: str) -> tuple[str, str]:
    """``"fin_ctrl.K"`` -> ``("fin_ctrl", "K")``; ParamError for anything else."""
    if not isinstance(full, str):
        raise ParamError(f"parameter name {full!r} must be a string")
    block, sep, pname = full.rpartition(".")
    if not sep or not block or not pname:
        raise ParamError(f"parameter name '{full}' must look like 'block.param'")
    return block, pname


@dataclass(frozen=True)
class _Block:
    """What the table knows of one block: its schemas and (from a model) its rules."""

    name: str
    specs: dict[str, ParamSpec]
    check: Callable[[dict[str, Any]], None] | None = None
    choices: Callable[[str, dict[str, Any]], tuple[str, ...]] | None = None


class ParamTable:
    """Names, schemas and defaults of one model's parameters; validates change sets.

    ``defaults`` are the model file's values (after its ``[scale]``); the
    table itself holds no running state, so one table serves every thread.
    """

    def __init__(self, model_name: str, blocks: Iterable[_Block], defaults: dict[str, Any],
                 mavlink_ids: dict[str, str] | None = None):
        self.model_name = model_name
        self._blocks = {b.name: b for b in blocks}
        self.defaults = dict(defaults)
        #: ``block.param`` -> the MAVLink id its model file gives it
        self.mavlink_ids = dict(mavlink_ids or {})
        self._names = [f"{b.name}.{s}" for b in self._blocks.values() for s in b.specs]

    # --- construction ---------------------------------------------------------------
    @classmethod
    def of_model(cls, spec) -> ParamTable:
        """The table of a validated :class:`~auvrig.shared.model.ModelSpec`."""
        blocks, defaults = [], {}
        for b in spec.blocks:
            kind = b.cls
            blocks.append(_Block(b.name, {s.name: s for s in kind.params}, kind.check_params,
                                 kind.choices))
            defaults.update({f"{b.name}.{s.name}": b.params[s.name] for s in kind.params})
        return cls(spec.name, blocks, defaults, spec.mavlink_ids)

    @classmethod
    def from_rows(cls, rows: Iterable[Mapping[str, Any]], model_name: str = "target"
                  ) -> ParamTable:
        """A table from ``param list`` rows (``name``, ``value``, ``type``, ``min`` ...),
        as a target sends them; ``value`` becomes the default."""
        blocks: dict[str, dict[str, ParamSpec]] = {}
        defaults = {}
        for r in rows:
            block, pname = split_param_name(r["name"])
            blocks.setdefault(block, {})[pname] = ParamSpec.from_dict(pname, r)
            defaults[r["name"]] = r.get("value", r.get("default"))
        return cls(model_name, [_Block(b, s) for b, s in blocks.items()], defaults,
                   {r["name"]: r["mavlink_id"] for r in rows if r.get("mavlink_id")})

    # --- names ---------------------------------------------------------------------
    def names(self) -> list[str]:
        """Every ``block.param``, in model order."""
        return list(self._names)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self.defaults

    def spec(self, name: str) -> ParamSpec:
        """The schema of ``block.param``; ParamError names the closest ones if unknown."""
        block, pname = split_param_name(name)
        b = self._blocks.get(block)
        if b is None:
            raise ParamError(f"model '{self.model_name}' has no block '{block}'"
                             + self._did_you_mean(name))
        s = b.specs.get(pname)
        if s is None:
            known = ", ".join(b.specs) or "none"
            raise ParamError(f"block '{block}' has no parameter '{pname}' (known: {known})")
        return s

    def resolve(self, name: str) -> str:
        """``name`` as the table spells it: exact, else the one that matches regardless
        of case; ParamError naming the closest ones otherwise."""
        if name in self.defaults:
            return name
        same = [n for n in self._names if n.lower() == name.lower()]
        if len(same) == 1:
            return same[0]
        raise ParamError(f"no parameter '{name}'" + self._did_you_mean(name))

    def _did_you_mean(self, name: str) -> str:
        lowered = {n.lower(): n for n in self._names}
        close = get_close_matches(name.lower(), list(lowered), n=3, cutoff=0.6)
        return f" (did you mean {', '.join(lowered[c] for c in close)}?)" if close else ""

    def choices(self, name: str, values: Mapping[str, Any] | None = None) -> tuple[str, ...]:
        """What a ``str`` parameter may be given the others' ``values`` (empty: free text)."""
        spec = self.spec(name)
        block, pname = split_param_name(name)
        b = self._blocks[block]
        if b.choices is None:
            return tuple(spec.choices)
        return b.choices(pname, self.block_values(block, values or {}))

    def block_values(self, block: str, values: Mapping[str, Any]) -> dict[str, Any]:
        """``block``'s parameters by short name: ``values`` over the defaults."""
        return {p: values.get(f"{block}.{p}", self.defaults[f"{block}.{p}"])
                for p in self._blocks[block].specs}

    # --- values --------------------------------------------------------------------
    def parse_text(self, name: str, text: str) -> Any:
        """Command-line text (``--set fin_ctrl.K=1.5``) as a checked value of ``name``."""
        spec = self.spec(name)
        return spec.validate(parse_text_value(spec, text), f"block '{name.rpartition('.')[0]}'")

    def check(self, changes: Mapping[str, Any], base: Mapping[str, Any] | None = None,
              running: bool = False) -> dict[str, Any]:
        """Validate a change set whole; return it coerced to the parameters' types.

        Each value is checked against its schema, and each touched block's own
        rules against ``base`` (the values the change will meet; default: the
        table's defaults) with the changes merged in. With ``running`` True,
        read-only parameters are refused. ParamError names the first fault;
        nothing is half-accepted.
        """
        if not isinstance(changes, Mapping):
            raise ParamError("a parameter set must map 'block.param' names to values")
        if len(changes) > MAX_VALUES_PER_SET:
            raise ParamError(f"a parameter set may hold at most {MAX_VALUES_PER_SET} values")
        out: dict[str, Any] = {}
        for full, value in changes.items():
            spec = self.spec(full)
            if running and not spec.tunable:
                raise ParamError(f"parameter '{full}' is read-only while the model runs")
            out[full] = spec.validate(value, f"block '{full.rpartition('.')[0]}'")
        base = self.defaults if base is None else base
        for block in {split_param_name(n)[0] for n in out}:
            self.check_block(block, {**base, **out})
        return out

    def check_block(self, block: str, values: Mapping[str, Any]) -> None:
        """Raise ParamError (prefixed with the block) if its rules reject ``values``."""
        rule = self._blocks[block].check
        if rule is None:
            return
        merged = self.block_values(block, values)
        sizes = {len(v) for v in merged.values() if isinstance(v, np.ndarray)}
        # A batch's values are checked vehicle by vehicle: the rules are scalar.
        cases = ([merged] if not sizes else
                 [{k: float(v[i]) if isinstance(v, np.ndarray) else v
                   for k, v in merged.items()} for i in range(max(sizes))])
        for i, case in enumerate(cases):
            try:
                rule(case)
            except ParamError as exc:
                who = f"block '{block}'" + (f", vehicle {i} of the batch" if sizes else "")
                raise ParamError(f"{who}: {exc}") from None

    @staticmethod
    def by_block(values: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
        """``{"pid.kp": 1}`` -> ``{"pid": {"kp": 1}}`` (names already checked)."""
        out: dict[str, dict[str, Any]] = {}
        for full, value in values.items():
            block, pname = split_param_name(full)
            out.setdefault(block, {})[pname] = value
        return out

    def rows(self, values: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
        """Every parameter with its value and schema (``name``, ``value``, ``min`` ...)."""
        values = values or {}
        rows = []
        for name in self._names:
            block, pname = split_param_name(name)
            spec = self._blocks[block].specs[pname]
            row = {"name": name, "value": values.get(name, self.defaults[name]),
                   **spec.as_dict(), "model_value": self.defaults[name]}
            if spec.type == "str":  # what it may be now (a selector's options)
                choices = self.choices(name, values)
                if choices:
                    row["choices"] = list(choices)
            if name in self.mavlink_ids:
                row["mavlink_id"] = self.mavlink_ids[name]
            rows.append(row)
        return rows
