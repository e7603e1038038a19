"""The virtual vehicle behind the simulated back-ends: the vehicle side of the model.

Simulated drivers (``sim-pc104``, the simulated compass device) read the
vehicle's signals and write its command inputs; the target's driver layer
calls :meth:`sense` before the drivers are read and :meth:`act` after they
are written, so the vehicle steps with the loop (see
:class:`auvrig.shared.model.Engine`, ``side="vehicle"``).
"""

from __future__ import annotations

import threading

from auvrig.shared.errors import ModelError
from auvrig.shared.model import Engine, ModelSpec


class VirtualVehicle:
    """One vehicle, thread-safe for readers (a device thread may sample a signal)."""

    def __init__(self, spec: ModelSpec, seed: int = 0):
        self.engine = Engine(spec, seed=seed, side="vehicle")
        self.lock = threading.Lock()

    def sense(self) -> None:
        with self.lock:
            self.engine.sense()

    def act(self) -> None:
        with self.lock:
            self.engine.act()

    def get(self, signal: str) -> float:
        try:
            return self.engine.signals[self.engine.index[signal]]
        except KeyError:
            raise ModelError(f"the virtual vehicle has no signal '{signal}'") from None

    def set(self, signal: str, value: float) -> None:
        if signal not in self.engine.boundary_in:
            raise ModelError(f"'{signal}' is not a command input of the virtual vehicle "
                             f"(inputs: {', '.join(self.engine.boundary_in)})")
        self.engine.signals[self.engine.index[signal]] = value
