"""When, between two logged samples, a stepped command really changed.

A logger that samples a faster controller sees a step command only at the first
sample after it: the step happened somewhere in the interval before. Replayed
with the inputs interpolated, every step is spread over that interval (right
on average, wrong for each step by up to half a sample), and on a turning
vehicle each such error leaves a heading offset that persists: at 20 Hz a
90 s run of fin steps can carry 0.7 deg and 0.2 m of it, several times the
sensor noise, and more than the effects ``sysid discover`` is looking for.

:func:`find_steps` finds the isolated steps of a run's commands (flat before,
flat after); :func:`stepped_inputs` gives the inputs at the model's ticks with
each step at a given point of its interval (a fraction, 0 at the sample
before, 1 at the sample showing it), the rest interpolated as before. The
switch points are then fitted like initial conditions: :data:`TIMING`
parameters, one per step. A run whose commands change smoothly (a
controller's) has no steps, and nothing changes for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .effects import EffectParam
from .measured import MeasuredRun

#: the commanded inputs timed, and the smallest change of each that counts as a step.
#: The fin only: a thrust step's switch point and a thrust delay or lag trade off
#: (moving every thrust step earlier is a shorter delay), so timing thrust steps
#: would blur exactly what the fit is after; the fin acts at once.
CHANNELS = {"fin_deg": 0.2}
#: the stepped commands not timed (see above), whose switch points stay unknown: their
#: uncertainty widens the fitted parameters' intervals instead
#: (:meth:`~.fitter.Fitter.input_unknowns`)
UNTIMED = {"thruster_v": 0.02}
#: at most this many steps are timed (the largest), to bound the work of a fit
MAX_STEPS = 48
#: a step is isolated if the command moves by at most this share of it in the
#: samples just before and just after
FLAT_SHARE = 0.02


@dataclass(frozen=True)
class Step:
    """One stepped command: ``channel``, the first sample ``i`` showing the new value."""

    channel: str
    i: int

    @property
    def target(self) -> str:
        """The member key (:class:`~.replay.Replay`) of its switch point."""
        return f"input.{self.channel}.{self.i}"

    def param(self) -> EffectParam:
        """Its switch point as a fitted parameter: 0..1 of the interval, from the middle."""
        return EffectParam(f"{self.channel}@{self.i}", self.target, 0.0, 1.0, 0.5, "",
                           step=0.02)


def find_steps(run: MeasuredRun, channels: dict[str, float] = CHANNELS) -> list[Step]:
    """The isolated steps of the run's commands in ``channels`` (name -> the smallest
    change that counts), in time order (at most :data:`MAX_STEPS`, the largest
    relative to their channel's)."""
    found: list[tuple[float, Step]] = []
    for channel, least in channels.items():
        x = np.asarray(getattr(run, channel), dtype=float)
        if x.size < 4:
            continue
        d = np.diff(x)                       # d[i - 1] = x[i] - x[i - 1]
        big = np.abs(d) > least
        span = max(float(np.ptp(x)), least)
        for j in np.flatnonzero(big):
            i = j + 1
            jump = abs(d[j])
            before = abs(d[j - 1]) if j >= 1 else 0.0
            after = abs(d[j + 1]) if j + 1 < d.size else 0.0
            if before <= FLAT_SHARE * jump and after <= FLAT_SHARE * jump:
                found.append((jump / span, Step(channel, int(i))))
    found.sort(key=lambda f: -f[0])
    return sorted((s for _, s in found[:MAX_STEPS]), key=lambda s: (s.i, s.channel))


def stepped_inputs(run: MeasuredRun, t_tick: np.ndarray, base: dict[str, np.ndarray],
                   points: dict[Step, float]) -> dict[str, np.ndarray]:
    """The inputs at the model's ticks (``t_tick``, s from the run's start) with each
    step of ``points`` at its fraction of its interval; ``base`` (channel -> tick
    series) gives the rest. A tick the step falls inside gets the share of the new
    value it saw (the cost is then smooth in the fraction, not a staircase).
    Returns new arrays for the channels changed, ``base``'s otherwise."""
    t = run.t_s - run.t_s[0]
    dt = float(t_tick[1] - t_tick[0]) if t_tick.size > 1 else 1.0
    out = dict(base)
    for step, f in points.items():
        x = getattr(run, step.channel)
        old, new = float(x[step.i - 1]), float(x[step.i])
        t0, t1 = t[step.i - 1], t[step.i]
        switch = t0 + float(np.clip(f, 0.0, 1.0)) * (t1 - t0)
        k0 = int(np.searchsorted(t_tick, t0 - 1e-9))
        k1 = int(np.searchsorted(t_tick, t1 - 1e-9))
        if k1 <= k0:
            continue
        if out[step.channel] is base[step.channel]:
            out[step.channel] = base[step.channel].copy()
        seen_new = np.clip((t_tick[k0:k1] + dt - switch) / dt, 0.0, 1.0)
        out[step.channel][k0:k1] = old + (new - old) * seen_new
    return out
