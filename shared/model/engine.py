"""The engine: builds a validated model's blocks and steps them one tick at a time.

The engine owns the dataflow (which block runs when, where each signal
lives); blocks own the maths. It knows nothing of clocks, drivers or logs:
the target's loop calls :meth:`Engine.step` once per tick, and applies
accepted parameter changes with :meth:`Engine.apply_params` between ticks.
"""

from __future__ import annotations

import contextlib
import zlib
from typing import Any

import numpy as np

from ..blocks.base import BlockContext
from ..blocks.mathblocks import TimeSeries
from ..blocks.ops import SCALAR, ArrayOps
from ..errors import ModelError, ParamError
from .paramtable import ParamTable
from .spec import ModelSpec, execution_order


def _compile_step(plan, updates=None) -> Any:
    """Build the tick function for a plan of ``(block, input indices, output indices)``.

    The function is generated once per engine from integer indices only (no
    text from the model file reaches it): every block's ``output`` in order,
    storing into the signal list, then every ``update`` of ``updates`` (by
    default the plan itself). Unrolled, it costs about half of a generic loop
    over the plan, which matters at 1 kHz.
    """
    env: dict[str, Any] = {}
    lines = ["def step(t, sig):"]
    for n, (blk, ins, out) in enumerate(plan):
        env[f"o{n}"] = blk.output
        args = "(" + "".join(f"sig[{i}], " for i in ins) + ")"
        if isinstance(out, int):
            lines.append(f"    sig[{out}] = o{n}(t, {args})[0]")
        else:
            targets = "".join(f"sig[{j}], " for j in out)
            lines.append(f"    {targets}= o{n}(t, {args})")
    for n, (blk, ins, _out) in enumerate(plan if updates is None else updates):
        if blk.stateful:
            env[f"u{n}"] = blk.update
            args = "(" + "".join(f"sig[{i}], " for i in ins) + ")"
            lines.append(f"    u{n}(t, {args})")
    lines.append("    return None")
    exec(compile("\n".join(lines), "<auvrig-engine-step>", "exec"), env)  # noqa: S102
    return env["step"]


class Engine:
    """A model ready to run: blocks built, signals allocated, tick counter at 0.

    ``seed`` seeds every block's own generator (noise), so the same model,
    parameters and seed give the same signals bit for bit; ``seeds`` (one per
    vehicle of a batch) give each vehicle the noise its own run with that seed
    has. ``batch`` steps ``n`` vehicles together: every signal is then a numpy
    array of shape
    ``(n,)`` and ``batch_params`` may give per-vehicle values (arrays of shape
    ``(n,)``) for float parameters, e.g. ``{"vehicle.X_uu": 0.75 * (1 + d)}``.
    ``drive`` replaces the writer of a signal by a recorded series
    ``{signal: (t_s, values)}`` (measured inputs replayed through the model).

    ``side`` builds one side of the model only, for running it against
    drivers: ``"controller"`` (what the target runs; its sensor inputs are
    written into :attr:`signals` by the drivers before each :meth:`step`) or
    ``"vehicle"`` (the virtual vehicle behind simulated drivers). A vehicle
    tick is split in two, like the hardware's: :meth:`sense` computes what the
    sensors see at the tick (it must not depend on that tick's commands),
    then, once the commands are in :attr:`signals`, :meth:`act` computes the
    rest and advances the state. Run in lockstep, the two sides give the same
    signals as the whole model.

    ``keep`` (signal names) builds and steps only the blocks those signals
    depend on (through driven signals, nothing): a replay that reads the plant
    alone need not run the model's sensors and sources. The other signals stay
    0 and their blocks are absent from :attr:`blocks`.
    """

    def __init__(self, spec: ModelSpec, seed: int = 0, batch: int | None = None,
                 batch_params: dict[str, np.ndarray] | None = None,
                 drive: dict[str, tuple[Any, Any]] | None = None, side: str | None = None,
                 keep: list[str] | None = None, seeds: list[int] | None = None):
        if side not in (None, "controller", "vehicle"):
            raise ModelError(f"side must be 'controller' or 'vehicle', got {side!r}")
        self.side = side
        self.spec = spec
        self.dt_s = spec.dt_s
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) \
                or not 0 <= seed < 2**63:
            raise ModelError(f"seed must be a whole number from 0 to 2^63-1, got {seed!r}")
        self.seed = int(seed)
        self.batch = batch
        if seeds is not None:
            if batch is None or len(seeds) != batch:
                raise ModelError(f"seeds: one per vehicle of the batch ({batch}), "
                                 f"got {len(seeds)}")
            for s in seeds:
                if isinstance(s, bool) or not isinstance(s, int | np.integer) \
                        or not 0 <= s < 2**63:
                    raise ModelError(f"seed must be a whole number from 0 to 2^63-1, got {s!r}")
        ops = SCALAR if batch is None else ArrayOps(batch)
        self.tick = 0
        overrides = self._batch_overrides(spec, batch, batch_params)
        order = [b for b in execution_order(spec, overrides) if side is None or b.side == side]
        if keep is not None:
            order = self._needed(order, keep, drive or {})
        names = [sig for b in spec.blocks for sig in b.outputs.values()]
        self.index = {name: i for i, name in enumerate(names)}
        self.signals: list[Any] = [0.0] * len(names)
        drive = dict(drive or {})
        self.blocks: dict[str, Any] = {}
        plan = []
        for b in order:
            crc = zlib.crc32(b.name.encode())
            ctx = BlockContext(dt_s=self.dt_s, ops=ops, batch=batch,
                               rng=np.random.default_rng([self.seed, crc]),
                               seeds=None if seeds is None else [int(s) for s in seeds],
                               crc=crc)
            driven = [sig for sig in b.outputs.values() if sig in drive]
            if driven:
                if len(b.outputs) != 1:
                    raise ModelError(f"cannot drive '{driven[0]}': block '{b.name}' writes "
                                     f"{len(b.outputs)} signals; drive a one-output block")
                t, v = drive.pop(driven[0])
                blk = TimeSeries(b.name, t, v, ctx)
                in_idx: tuple[int, ...] = ()
            else:
                params = {**b.params, **overrides.get(b.name, {})}
                blk = b.cls(b.name, params, ctx)
                in_idx = tuple(self.index[b.inputs[p.name]] for p in b.cls.ports(b.params)[0])
            out_idx = tuple(self.index[b.outputs[p.name]] for p in b.cls.ports(b.params)[1])
            self.blocks[b.name] = blk
            # A one-output block stores its value directly: the common case, kept fast.
            plan.append((blk, in_idx, out_idx[0] if len(out_idx) == 1 else out_idx))
        if drive:
            raise ModelError(f"cannot drive '{next(iter(drive))}': no block writes it")
        self._plan = plan
        self._step = _compile_step(plan)
        self._open = self._open_loop()
        mine = {sig for b in order for sig in b.outputs.values()}
        read = {sig: b for b in order for sig in b.inputs.values()}
        #: signals this side reads that the other side writes (set them before a tick)
        self.boundary_in = sorted(s for s in read if s not in mine)
        #: signals this side writes that the other side reads
        self.boundary_out = sorted(sig for b in spec.blocks if b.side != side
                                   for sig in b.inputs.values() if sig in mine)
        #: the signals this engine has values of: what its blocks write and what it is
        #: given (``boundary_in``); a controller side's, not the vehicle's
        self.known = frozenset(mine) | frozenset(self.boundary_in)
        if side == "vehicle":
            self._split_vehicle(order, plan)
        if spec.mission:  # the model file's mission, flown from tick 0 (offline too)
            from ..mission import MissionError, waypoints

            # by latitude/longitude it needs a datum: a target hands it over with its own
            with contextlib.suppress(MissionError):
                self.set_guidance(waypoints(list(spec.mission), None), True)

    def _split_vehicle(self, order, plan) -> None:
        """Phase A: outputs that need no command of this tick; phase B: the rest."""
        writer = {sig: b.name for b in order for sig in b.outputs.values()}
        late = set(self.boundary_in)  # signals not known before the commands arrive
        depends: set[str] = set()
        for b in order:  # dataflow order: a block's writers come before it
            if b.cls.is_feedthrough(b.params) and late.intersection(b.inputs.values()):
                depends.add(b.name)
                late.update(b.outputs.values())
        for sig in self.boundary_out:
            if writer[sig] in depends:
                raise ModelError(f"sensor signal '{sig}' depends on a command of the same "
                                 "tick: no hardware can do that; put a state in the path")
        pairs = list(zip(order, plan, strict=True))
        self._sense = _compile_step([p for b, p in pairs if b.name not in depends], updates=[])
        self._act = _compile_step([p for b, p in pairs if b.name in depends], updates=plan)

    def sense(self) -> None:
        """Vehicle side: what the sensors see at this tick (before the commands)."""
        self._sense(self.tick / self.spec.rate_hz, self.signals)

    def act(self) -> None:
        """Vehicle side: with the commands in place, finish the tick and advance the state."""
        self._act(self.tick / self.spec.rate_hz, self.signals)
        self.tick += 1

    @staticmethod
    def _needed(order, keep, drive) -> list:
        """The blocks of ``order`` that the signals ``keep`` depend on, in order."""
        writer = {sig: b for b in order for sig in b.outputs.values()}
        need: set[str] = set()
        try:
            stack = [writer[sig] for sig in keep]
        except KeyError as exc:
            raise ModelError(f"cannot keep '{exc.args[0]}': no block writes it") from None
        while stack:
            b = stack.pop()
            if b.name in need:
                continue
            need.add(b.name)
            if not any(sig in drive for sig in b.outputs.values()):
                stack.extend(writer[sig] for sig in b.inputs.values() if sig in writer)
        return [b for b in order if b.name in need]

    @staticmethod
    def _batch_overrides(spec, batch, batch_params) -> dict[str, dict[str, Any]]:
        """Per-vehicle values by block: arrays of shape ``(batch,)``, each element checked
        against its schema and the block's rules; one value for a parameter that
        shapes the block (``per_vehicle`` False)."""
        if not batch_params:
            return {}
        if batch is None:
            raise ParamError("batch_params need a batch size")
        table = spec.parameters
        checked: dict[str, Any] = {}
        for full, values in batch_params.items():
            pspec = table.spec(full)
            arr = np.asarray(values, dtype=float)
            if arr.shape != (batch,):
                raise ParamError(f"batch values of '{full}' have shape {arr.shape}, "
                                 f"expected ({batch},)")
            if not pspec.per_vehicle:
                if np.any(arr != arr[0]):
                    raise ParamError(f"parameter '{full}' cannot differ between the vehicles "
                                     "of a batch (it shapes the block itself); run one batch "
                                     "per value")
                checked[full] = float(arr[0])
            else:
                checked[full] = arr
        return ParamTable.by_block(table.check(checked))

    @property
    def t_s(self) -> float:
        """Time of the next tick (s): ``tick / rate`` (no accumulated rounding)."""
        return self.tick / self.spec.rate_hz

    def step(self) -> None:
        """Run one tick: every block's output in dataflow order, then every state update."""
        if self.side == "vehicle":
            self.sense()
            self.act()
            return
        self._step(self.tick / self.spec.rate_hz, self.signals)
        self.tick += 1

    def run(self, n_ticks: int) -> None:
        for _ in range(n_ticks):
            self.step()

    def record(self, signals: list[str], n_ticks: int) -> np.ndarray:
        """Step ``n_ticks`` ticks; each signal's value after every tick.

        Shape ``(len(signals), n_ticks)``, or ``(len(signals), n_ticks, batch)``
        for a batch engine; row ``k`` is the tick at ``t_s = k / rate``. The one
        stepping-and-recording loop of the project (replays, campaigns, tests).
        """
        idx = self.indices(signals)
        shape = (len(idx), n_ticks) + (() if self.batch is None else (self.batch,))
        if self._open is not None and n_ticks > 0:
            return self._record_open_loop(idx, n_ticks, shape)
        rec = np.empty(shape)
        step, sig = self.step, self.signals
        for k in range(n_ticks):
            step()
            for j, i in enumerate(idx):
                rec[j, k] = sig[i]
        return rec

    def _open_loop(self):
        """``(block, input indices, output indices)`` if this engine is open loop: one
        block that can run a whole series at once (``trajectory``), every other a
        driven series (or absent: its signal holds). Else None."""
        rest = [p for p in self._plan if not isinstance(p[0], TimeSeries)]
        if self.side is None and len(rest) == 1 and hasattr(rest[0][0], "trajectory"):
            blk, ins, out = rest[0]
            return blk, ins, (out,) if isinstance(out, int) else out
        return None

    def _record_open_loop(self, idx, n_ticks, shape) -> np.ndarray:
        """:meth:`record` for an open-loop engine: the driven series at every tick at
        once, then the one block's whole run in one call; signals and tick as after
        ``n_ticks`` steps."""
        blk, ins, outs = self._open
        t = (self.tick + np.arange(n_ticks)) / self.spec.rate_hz
        drivers = [p for p in self._plan if isinstance(p[0], TimeSeries)]
        series = {out: ts.at(t) for ts, _, out in drivers}
        inputs = [series[i] if i in series else np.broadcast_to(self.signals[i], shape[1:])
                  for i in ins]
        track = blk.trajectory(inputs)
        for ts, _, out in drivers:  # what the last tick's outputs left
            self.signals[out] = ts.output(t[-1], ())[0]
        for j, i in enumerate(outs):
            self.signals[i] = track[j, -1]
        self.tick += n_ticks
        rec = np.empty(shape)
        where = {i: j for j, i in enumerate(outs)}
        for j, i in enumerate(idx):
            if i in where:
                rec[j] = track[where[i]]
            elif i in series:  # one series for every vehicle: a column
                rec[j] = series[i].reshape(n_ticks, *(1,) * (rec[j].ndim - 1))
            else:
                rec[j] = self.signals[i]
        return rec

    def value(self, signal: str):
        """Current value of a signal (after the last tick's outputs)."""
        try:
            return self.signals[self.index[signal]]
        except KeyError:
            raise ModelError(f"model '{self.spec.name}' has no signal '{signal}'") from None

    def indices(self, signals) -> list[int]:
        return [self.index[s] for s in signals]

    def set_guidance(self, waypoints, active, restart: bool = False) -> None:
        """Hand every guidance block (one with ``set_guidance``) a mission, whether it
        flies and whether it starts again (see :class:`~auvrig.shared.blocks.guidance.
        LosGuidance`); between ticks only."""
        for blk in self.blocks.values():
            if hasattr(blk, "set_guidance"):
                blk.set_guidance(waypoints, active, restart)

    def apply_params(self, values: dict[str, Any]) -> None:
        """Apply already-validated changes ``{block.param: value}``; between ticks only."""
        for block, changes in ParamTable.by_block(values).items():
            self.blocks[block].set_params(changes)
