"""What a measured run can decide: the excitation each library effect needs.

A run decides an effect only if it moves what the effect acts through: a
thrust delay needs the thrust to change, a dead band two thrust levels, a fin
offset forward speed to turn with, a heading bias a track over ground to
compare the compass with. A disarmed vehicle whose "inputs" are a few
microseconds of PWM jitter decides nothing, and says so (verdict
``insufficient``) instead of fitting an effect to the jitter. Each fact is
measured on the run's own inputs and positions; the thresholds are a
vehicle's, not a sensor's (a fin servo's command is degrees, a thruster's a
fraction of a volt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .effects import EFFECTS
from .measured import MeasuredRun

#: a fin that moves over less than this (deg, 2nd to 98th percentile) never moves:
#: servo jitter and a logger's rounding are tenths of a degree
FIN_MOVES_DEG = 1.0
#: a thrust command under this (V) is off: below a thruster's own dead band
THRUST_ON_V = 0.2
#: the thrust must be on this long (s) for its response to be seen
THRUST_ON_S = 2.0
#: two thrust levels differ by at least this (V), each held this long (s)
LEVEL_STEP_V, LEVEL_HOLD_S = 0.1, 1.0

#: what each effect needs of a run (facts of :class:`Excitation`): each effect's own
#: (:attr:`.effects.Effect.needs`)
NEEDS: dict[str, tuple[str, ...]] = {name: e.needs for name, e in EFFECTS.items()}
#: each fact missing, in words
MISSING = {
    "positions": "no positions were measured",
    "thrust_on": f"the thrust is never on (over {THRUST_ON_V:g} V for {THRUST_ON_S:g} s)",
    "thrust_levels": "the thrust never takes two levels",
    "speeds": "the vehicle never changes speed (one thrust level, the fin still)",
    "fin_moves": f"the fin never moves (over {FIN_MOVES_DEG:g} deg)",
}


@dataclass(frozen=True)
class Excitation:
    """The facts of a run that decide which effects it can tell (see :data:`NEEDS`)."""

    positions: bool
    thrust_on: bool
    thrust_levels: bool
    fin_moves: bool

    @property
    def speeds(self) -> bool:
        return self.thrust_levels or self.fin_moves

    def undecidable(self, effects) -> dict[str, str]:
        """Effect -> why this run cannot decide it (what it lacks, in words)."""
        out = {}
        for e in effects:
            lacking = [f for f in NEEDS.get(e, ()) if not getattr(self, f)]
            if lacking:
                out[e] = "; ".join(MISSING[f] for f in lacking)
        return out

    def missing(self) -> list[str]:
        """Every fact the run lacks, in words."""
        gone = [f for f in MISSING if not getattr(self, f)]
        if not self.thrust_on:  # (no thrust at all says more than no second level)
            gone = [f for f in gone if f not in ("thrust_levels", "speeds")]
        return [MISSING[f] for f in gone]


def _levels(volts: np.ndarray, t_s: np.ndarray) -> int:
    """Distinct thrust levels (on, at least :data:`LEVEL_STEP_V` apart) each held
    :data:`LEVEL_HOLD_S` in all."""
    on = np.abs(volts) > THRUST_ON_V
    if not on.any():
        return 0
    dt = np.diff(t_s, append=t_s[-1])
    bins = np.round(volts[on] / LEVEL_STEP_V).astype(int)
    held = {}
    for b, d in zip(bins, dt[on], strict=True):
        held[b] = held.get(b, 0.0) + d
    kept = sorted(b for b, s in held.items() if s >= LEVEL_HOLD_S)
    # Two neighbouring bins are one level blurred by noise, but no more: levels a step
    # apart each (0.23, 0.27, 0.44, 0.50 ... V) chain bins across the whole range, and
    # are many levels, not one.
    levels, first = 0, None
    for b in kept:
        if first is None or b - first > 1:
            levels, first = levels + 1, b
    return levels


def excitation(run: MeasuredRun) -> Excitation:
    """The facts of ``run`` (see the module doc)."""
    t, v = run.t_s, np.asarray(run.thruster_v, float)
    dt = np.diff(t, append=t[-1])
    thrust_on = float(dt[np.abs(v) > THRUST_ON_V].sum()) >= THRUST_ON_S
    lo, hi = np.percentile(run.fin_deg, [2, 98])
    return Excitation(positions=run.has_position and bool(run.position_valid.sum() >= 10),
                      thrust_on=thrust_on, thrust_levels=_levels(v, t) >= 2,
                      fin_moves=bool(hi - lo > FIN_MOVES_DEG))
