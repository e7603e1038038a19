"""The target's parameter store: the values in force, and the sets on their way to the loop.

Sets arrive from several threads at once (Zenoh's query callbacks, the
MAVLink endpoint). Each is validated by the model's
:class:`~auvrig.shared.model.ParamTable` and, under the same lock, queued for
the loop, against the values as they will be once every set queued before it
has applied (:attr:`ParamStore.pending`). So two sets that are each valid but
together break a block's rule (``out_min = 5`` from one, ``out_max = 3`` from
the other) cannot both pass: the second sees the first.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from auvrig.shared.errors import ParamError
from auvrig.shared.model import ModelSpec


class ParamStore:
    """Current parameter values of a loaded model; thread-safe.

    :attr:`values` are what the engine runs with (committed by the loop at a
    tick boundary); :attr:`pending` are those with every queued set applied.
    """

    def __init__(self, spec: ModelSpec):
        self.spec = spec
        self.table = spec.parameters
        # Re-entrant: a loop that has just ended answers ``done(None)`` from within
        # ``submit``'s enqueue, on the same thread.
        self._lock = threading.RLock()
        self.values: dict[str, Any] = dict(self.table.defaults)
        self.pending: dict[str, Any] = dict(self.values)

    def set_idle(self, changes: dict[str, Any]) -> dict[str, Any]:
        """With nothing running: validate and hold the values (read-only ones too) for
        the next start. Returns the values coerced; ParamError rejects the set whole."""
        with self._lock:
            checked = self._check(changes, running=False)
            self.values.update(checked)
            self.pending.update(checked)
        return checked

    def submit(self, changes: dict[str, Any],
               enqueue: Callable[[dict[str, Any], Callable[[int | None], None]], None],
               on_applied: Callable[[int | None], None]) -> dict[str, Any]:
        """While running: validate against the pending values and queue, atomically.

        ``enqueue(values, done)`` hands the set to the loop, which calls
        ``done(tick)`` once it took effect (``done(None)``: the run ended first).
        ``on_applied(tick)`` is called after the store has committed it.
        """
        with self._lock:
            checked = self._check(changes, running=True)
            self.pending.update(checked)

            def done(tick: int | None) -> None:
                with self._lock:
                    if tick is None:  # dropped with its run: what is pending goes too
                        self.pending = dict(self.values)
                    else:
                        self.values.update(checked)
                on_applied(tick)

            enqueue(checked, done)
        return checked

    def _check(self, changes: Any, running: bool) -> dict[str, Any]:
        if not isinstance(changes, dict) or not changes:
            raise ParamError("a parameter set needs at least one NAME VALUE pair")
        return self.table.check(changes, base=self.pending, running=running)

    def values_now(self) -> dict[str, Any]:
        """A copy of the values in force (a new run starts from these)."""
        with self._lock:
            return dict(self.values)

    def table_rows(self) -> list[dict[str, Any]]:
        """Every parameter with its value in force and its schema."""
        return self.table.rows(self.values_now())
