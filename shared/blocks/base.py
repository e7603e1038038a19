"""The block interface: what a block declares, and when the runtime calls it.

A block owns its maths and nothing else: it never reads a clock, a port or a
file. The runtime (the engine inside the target's loop, or an offline run)
calls, in this order:

1. ``__init__`` once, with validated parameters and a :class:`BlockContext`;
   it calls :meth:`Block.configure` then :meth:`Block.reset`.
2. Every tick ``k`` at time ``t_s = k * dt_s``: :meth:`Block.output` once, in
   dataflow order, with the current values of its inputs; it returns the values
   of its outputs at ``t_s``.
3. Every tick, after every block's ``output``: :meth:`Block.update` once, with
   the same inputs; it advances the block's state from ``t_s`` to ``t_s + dt_s``
   with the inputs held (zero-order hold).
4. Between ticks only: :meth:`Block.set_params` with accepted live changes, which
   calls :meth:`Block.configure` again.

A block whose ``output`` does not read its inputs (its outputs depend on its
state only) is not *feedthrough*; only such a block may close a loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..errors import ParamError
from ..params import ParamSpec
from .ops import SCALAR

KINDS = ("plant", "actuator", "sensor", "controller", "logic", "source", "math")
VEHICLE_KINDS = ("plant", "actuator", "sensor")


@dataclass(frozen=True)
class Port:
    """A named input or output signal of a block, with its units."""

    name: str
    units: str = ""
    doc: str = ""


@dataclass
class BlockContext:
    """What the runtime gives a block when it is built.

    ``dt_s`` is the tick period in seconds; ``ops`` the math back-end
    (:mod:`auvrig.shared.blocks.ops`); ``rng`` a numpy Generator seeded for
    this block alone; ``batch`` the number of vehicles stepped together
    (``None`` for a single scalar run); ``seeds``, in a batch, one per vehicle:
    :attr:`rngs` are then seeded (with ``crc``, the block's) as that vehicle's own
    run seeds ``rng``, so its noise is the noise of that run, draw for draw.
    """

    dt_s: float
    ops: Any = SCALAR
    rng: np.random.Generator | None = None
    batch: int | None = None
    seeds: list[int] | None = None
    crc: int = 0

    @property
    def rngs(self) -> list[np.random.Generator] | None:
        """One generator per vehicle (``seeds``), made on first use: most blocks draw
        no noise, and a thousand generators a block would cost more than the run."""
        if self.seeds is None:
            return None
        if self._rngs is None:
            self._rngs = [np.random.default_rng([s, self.crc]) for s in self.seeds]
        return self._rngs

    _rngs: list[np.random.Generator] | None = field(default=None, repr=False)


class Block:
    """Base class of every block. Subclasses set the class attributes below."""

    type_name: ClassVar[str] = ""
    kind: ClassVar[str] = "math"
    summary: ClassVar[str] = ""
    params: ClassVar[tuple[ParamSpec, ...]] = ()
    inputs: ClassVar[tuple[Port, ...]] = ()
    outputs: ClassVar[tuple[Port, ...]] = ()
    states: ClassVar[tuple[Port, ...]] = ()
    feedthrough: ClassVar[bool] = True

    # --- declarations that may depend on parameter values -------------------
    @classmethod
    def ports(cls, p: dict[str, Any]) -> tuple[tuple[Port, ...], tuple[Port, ...]]:
        """Input and output ports for parameter values ``p`` (default: fixed)."""
        return cls.inputs, cls.outputs

    @classmethod
    def is_feedthrough(cls, p: dict[str, Any]) -> bool:
        """Whether ``output`` reads the inputs, for parameter values ``p``."""
        return cls.feedthrough

    @classmethod
    def check_params(cls, p: dict[str, Any]) -> None:
        """Raise ParamError when parameters are individually valid but inconsistent."""

    @classmethod
    def choices(cls, name: str, p: dict[str, Any]) -> tuple[str, ...]:
        """The values a ``str`` parameter may take given the others (``p``); empty
        for free text. Default: the schema's ``choices``."""
        return tuple(cls.param_spec(name).choices)

    @classmethod
    def param_spec(cls, name: str) -> ParamSpec:
        for spec in cls.params:
            if spec.name == name:
                return spec
        known = ", ".join(s.name for s in cls.params) or "none"
        raise ParamError(f"block type '{cls.type_name}' has no parameter '{name}' (known: {known})")

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        return {s.name: s.default for s in cls.params}

    # --- lifecycle ----------------------------------------------------------
    def __init__(self, name: str, p: dict[str, Any], ctx: BlockContext):
        self.name = name
        self.p = dict(p)
        self.ctx = ctx
        self.dt = ctx.dt_s
        self.ops = ctx.ops
        self._noise_buf: np.ndarray | None = None  # per-vehicle noise drawn ahead
        self._noise_at = 0
        self.configure()
        self.reset()

    def configure(self) -> None:
        """Derive constants from ``self.p``; called at build and after each live change."""

    def reset(self) -> None:
        """Set the initial state."""

    def output(self, t_s: float, u: tuple) -> tuple:
        """Return the output values at ``t_s`` (one tuple entry per output port)."""
        raise NotImplementedError

    def update(self, t_s: float, u: tuple) -> None:
        """Advance the state from ``t_s`` to ``t_s + dt``; inputs held over the step."""

    def set_params(self, changes: dict[str, Any]) -> None:
        """Apply accepted live changes; called between ticks only."""
        self.p.update(changes)
        self.configure()

    @property
    def stateful(self) -> bool:
        return type(self).update is not Block.update

    def full(self, value):
        """``value`` as a signal of this run's shape (scalar, or one per vehicle)."""
        return self.ops.full(value)

    def noise(self, std):
        """Gaussian noise of standard deviation ``std``, one draw per vehicle."""
        if self.ctx.batch is None:
            return float(self.ctx.rng.normal(0.0, 1.0)) * std
        if self.ctx.rngs is None:
            return self.ctx.rng.normal(0.0, 1.0, self.ctx.batch) * std
        # Each vehicle's own stream, drawn NOISE_BLOCK at a time (a vectorised draw
        # gives what as many single draws would): one call per vehicle per block of
        # ticks, not per tick.
        buf = self._noise_buf
        if buf is None or self._noise_at == buf.shape[1]:
            buf = self._noise_buf = np.stack([g.normal(0.0, 1.0, NOISE_BLOCK)
                                              for g in self.ctx.rngs])
            self._noise_at = 0
        self._noise_at += 1
        return buf[:, self._noise_at - 1] * std


#: per-vehicle noise is drawn this many values at a time
NOISE_BLOCK = 256


