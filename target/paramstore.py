"""The target's parameter store: the running values, checked against each block's schema.

A set of one or many values is validated whole (name, type, bounds, tunable,
the block's own consistency rules) against the values in force, then handed
to the loop, which applies it atomically at the next tick boundary.
"""

from __future__ import annotations

import threading
from typing import Any

from auvrig.shared.errors import ParamError
from auvrig.shared.model import ModelSpec
from auvrig.shared.model.spec import split_param_name

MAX_VALUES_PER_SET = 1000


class ParamStore:
    """Current parameter values of a loaded model; thread-safe."""

    def __init__(self, spec: ModelSpec):
        self.spec = spec
        self._lock = threading.Lock()
        self.values: dict[str, Any] = {r["name"]: r["value"] for r in spec.param_table()}

    def validate(self, changes: dict[str, Any], running: bool = True) -> dict[str, Any]:
        """Return the changes coerced to their types, or raise ParamError for the first fault.

        ``running`` says whether a run is in progress: read-only parameters may
        be set only while none is (they take effect at the next start).
        """
        if not isinstance(changes, dict) or not changes:
            raise ParamError("a parameter set needs at least one NAME VALUE pair")
        if len(changes) > MAX_VALUES_PER_SET:
            raise ParamError(f"a parameter set may hold at most {MAX_VALUES_PER_SET} values")
        out: dict[str, Any] = {}
        by_block: dict[str, dict[str, Any]] = {}
        for full, value in changes.items():
            if not isinstance(full, str):
                raise ParamError(f"parameter name {full!r} must be a string")
            block, pname = split_param_name(full)
            spec = self.spec.block(block).cls.param_spec(pname)
            if running and not spec.tunable:
                raise ParamError(f"parameter '{full}' is read-only while the model runs")
            out[full] = spec.validate(value, f"block '{block}'")
            by_block.setdefault(block, {})[pname] = out[full]
        with self._lock:
            current = dict(self.values)
        for block, vals in by_block.items():
            b = self.spec.block(block)
            merged = {s.name: current[f"{block}.{s.name}"] for s in b.cls.params}
            merged.update(vals)
            try:
                b.cls.check_params(merged)
            except ParamError as exc:
                raise ParamError(f"block '{block}': {exc}") from None
        return out

    def commit(self, changes: dict[str, Any]) -> None:
        """Record changes the loop has applied."""
        with self._lock:
            self.values.update(changes)

    def values_now(self) -> dict[str, Any]:
        """A copy of the values in force (a new run starts from these)."""
        with self._lock:
            return dict(self.values)

    def table(self) -> list[dict[str, Any]]:
        with self._lock:
            current = dict(self.values)
        rows = self.spec.param_table()
        for r in rows:
            r["value"] = current[r["name"]]
        return rows
