"""Figures of merit of one run, computed from its log.

A metric is declared in a campaign file (``[[metric]]``) with a ``kind`` from
:data:`KINDS`, the signals it reads, options, an optional ``scale`` (a factor
for display units, e.g. rad -> deg) and pass/fail bounds (``max``, ``min``, or
``expect`` for a yes/no metric). What an objective makes of it (``auvrig tune``):
``goal = "min" | "max" | NUMBER`` (smaller, larger, or nearer that value is better)
and a ``weight`` (default 1); a metric without a goal does not drive a tuning (an
effort metric left without one cannot push a gain to zero), and its bounds, as every
metric's, are constraints. Step-response kinds take the step from the
``reference`` signal: its first and last values and the first tick it moves.

Values are floats (``None`` where the figure does not exist: a response that
never settles has no settling time) or booleans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError


@dataclass
class Trace:
    """What a metric sees of one run: time (s), signals (arrays like ``t_s``), parameters."""

    t_s: np.ndarray
    signals: dict[str, np.ndarray]
    params: dict[str, Any]
    #: what several metrics of one run share, computed once (the pool test's figures)
    cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def initial_params(self) -> dict[str, Any]:
        """As :meth:`RunLog.initial_params`, so log-based figures take a trace too."""
        return self.params

    def signal(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise AuvrigError(f"the run has no signal '{name}'") from None

    @classmethod
    def from_log(cls, log, duration_s: float | None = None) -> Trace:
        """The first ``duration_s`` of a run log (a live run logs a little past the end)."""
        t = log.t_s
        keep = slice(None) if duration_s is None else t <= duration_s + 1e-9
        return cls(t_s=t[keep], signals={k: v[keep] for k, v in log.signals.items()},
                   params=log.initial_params())


def _step(tr: Trace, ref_name: str) -> tuple[float, float, float]:
    """(initial, final, t_step) of the reference; t_step is the first tick it moves."""
    r = tr.signal(ref_name)
    r0, r1 = float(r[0]), float(r[-1])
    moved = np.nonzero(np.abs(r - r0) > 1e-12)[0]
    t_step = float(tr.t_s[moved[0]]) if moved.size else float(tr.t_s[0])
    return r0, r1, t_step


def _window(tr: Trace, window_s: float | None, from_s: float | None) -> np.ndarray:
    t = tr.t_s
    mask = np.ones(t.shape, bool)
    if window_s is not None:
        mask &= t >= t[-1] - window_s
    if from_s is not None:
        mask &= t >= from_s
    if not mask.any():
        raise AuvrigError("the metric's window holds no samples")
    return mask


def overshoot_pct(tr: Trace, m: MetricSpec) -> float | None:
    """Largest excursion past the final reference, in percent of the step."""
    r0, r1, t0 = _step(tr, m.reference)
    step = r1 - r0
    if step == 0:
        return None
    y = tr.signal(m.signal)[tr.t_s >= t0]
    peak = (y - r1).max() if step > 0 else (r1 - y).max()
    return float(max(0.0, peak) / abs(step) * 100.0)


def rise_time_s(tr: Trace, m: MetricSpec) -> float | None:
    """Time from 10 % to 90 % of the step (``low``/``high`` options change the levels)."""
    r0, r1, t0 = _step(tr, m.reference)
    step = r1 - r0
    if step == 0:
        return None
    after = tr.t_s >= t0
    frac = (tr.signal(m.signal)[after] - r0) / step
    t = tr.t_s[after]
    lo, hi = m.option("low", 0.1), m.option("high", 0.9)
    i_lo, i_hi = np.nonzero(frac >= lo)[0], np.nonzero(frac >= hi)[0]
    if not i_hi.size:
        return None
    return float(t[i_hi[0]] - t[i_lo[0]])


def settling_time_s(tr: Trace, m: MetricSpec) -> float | None:
    """Time after the step until the signal stays within ``band`` (fraction of the step,
    default 0.02) of the final reference; None if it is outside at the end."""
    r0, r1, t0 = _step(tr, m.reference)
    step = abs(r1 - r0)
    band = m.option("band", 0.02) * step if step else m.option("band", 0.02)
    after = tr.t_s >= t0
    outside = np.nonzero(np.abs(tr.signal(m.signal)[after] - r1) > band)[0]
    t = tr.t_s[after]
    if not outside.size:
        return 0.0
    if outside[-1] == len(t) - 1:
        return None
    return float(t[outside[-1] + 1] - t0)


def steady_state_error(tr: Trace, m: MetricSpec) -> float:
    """Mean absolute error over the last ``window_s`` (default 1 s)."""
    w = _window(tr, m.option("window_s", 1.0), None)
    e = tr.signal(m.signal)[w] - tr.signal(m.reference)[w]
    return float(np.abs(e).mean())


def oscillation(tr: Trace, m: MetricSpec) -> float:
    """Peak-to-peak of the signal over the last ``window_s`` (default 1 s)."""
    y = tr.signal(m.signal)[_window(tr, m.option("window_s", 1.0), None)]
    return float(y.max() - y.min())


def rms_error(tr: Trace, m: MetricSpec) -> float:
    """RMS of signal - reference from ``from_s`` (default: the start)."""
    w = _window(tr, None, m.option("from_s", None))
    e = tr.signal(m.signal)[w] - tr.signal(m.reference)[w]
    return float(np.sqrt(np.mean(e * e)))


def control_effort(tr: Trace, m: MetricSpec) -> float:
    """RMS of a command signal (its units), from ``from_s``."""
    u = tr.signal(m.signal)[_window(tr, None, m.option("from_s", None))]
    return float(np.sqrt(np.mean(u * u)))


def max_abs(tr: Trace, m: MetricSpec) -> float:
    return float(np.abs(tr.signal(m.signal)[_window(tr, None, m.option("from_s", None))]).max())


def final_value(tr: Trace, m: MetricSpec) -> float:
    return float(tr.signal(m.signal)[-1])


def _wall_distance(tr: Trace) -> np.ndarray:
    from auvrig.host.pool import hull_clearance_m, pool_geometry_from_params

    if "wall_distance" not in tr.cache:
        tr.cache["wall_distance"] = hull_clearance_m(tr.signal("x_m"), tr.signal("y_m"),
                                                     pool_geometry_from_params(tr.params))
    return tr.cache["wall_distance"]


def min_wall_distance(tr: Trace, m: MetricSpec) -> float:
    """Smallest hull-to-wall distance (m): centre distance minus half the length."""
    return float(_wall_distance(tr).min())


def hit_wall(tr: Trace, m: MetricSpec) -> bool:
    """Whether the hull (a circle of half the vehicle's length) ever reached a wall."""
    return bool(_wall_distance(tr).min() <= 0.0)


def heading_change_deg(tr: Trace, m: MetricSpec) -> float:
    """Heading change (deg, unwrapped) from ``from_s`` (default: the start) to the end."""
    psi = np.degrees(np.unwrap(tr.signal(m.signal)))
    w = _window(tr, None, m.option("from_s", None))
    return float(psi[w][-1] - psi[w][0])


def _pool(tr: Trace, field_name: str):
    from auvrig.host.pool import pool_metrics

    if "pool" not in tr.cache:
        tr.cache["pool"] = pool_metrics(tr)
    return tr.cache["pool"].get(field_name)


def pool_turn_deg(tr: Trace, m: MetricSpec) -> float | None:
    """The pool test's first turn (deg): heading change from the wall detection to the
    settled heading (None if the wall was never seen)."""
    return _pool(tr, "turn_deg")


def pool_hold_error_deg(tr: Trace, m: MetricSpec) -> float | None:
    """The pool test's heading error (deg): the RMS of the true heading's error from the
    heading the mission holds, over the window its turn is judged on (the first hold's
    settling): its bias and its hunting both (None if the wall was never seen)."""
    v = _pool(tr, "hold_error_deg")
    return None if v is None or not math.isfinite(v) else v


def detect_time_s(tr: Trace, m: MetricSpec) -> float | None:
    """When the mission first saw the wall (s), None if never."""
    return _pool(tr, "detect_t_s")


# kind -> (function, needs a reference, options, yes/no result)
KINDS: dict[str, tuple[Any, bool, tuple[str, ...], bool]] = {
    "overshoot": (overshoot_pct, True, (), False),
    "rise_time": (rise_time_s, True, ("low", "high"), False),
    "settling_time": (settling_time_s, True, ("band",), False),
    "steady_state_error": (steady_state_error, True, ("window_s",), False),
    "oscillation": (oscillation, False, ("window_s",), False),
    "rms_error": (rms_error, True, ("from_s",), False),
    "control_effort": (control_effort, False, ("from_s",), False),
    "max_abs": (max_abs, False, ("from_s",), False),
    "final": (final_value, False, (), False),
    "min_wall_distance": (min_wall_distance, False, (), False),
    "hit_wall": (hit_wall, False, (), True),
    "heading_change": (heading_change_deg, False, ("from_s",), False),
    "pool_turn": (pool_turn_deg, False, (), False),
    "pool_hold_error": (pool_hold_error_deg, False, (), False),
    "detect_time": (detect_time_s, False, (), False),
}
_POOL_KINDS = {"min_wall_distance", "hit_wall", "pool_turn", "pool_hold_error",
               "detect_time"}
_POOL_SIGNALS = {"min_wall_distance": ["x_m", "y_m"], "hit_wall": ["x_m", "y_m"],
                 "pool_turn": ["x_m", "y_m", "psi_rad", "mission_phase", "range_m"],
                 "pool_hold_error": ["x_m", "y_m", "psi_rad", "mission_phase", "range_m",
                                     "target_heading_deg"],
                 "detect_time": ["x_m", "y_m", "psi_rad", "mission_phase", "range_m"]}
_COMMON = {"name", "kind", "signal", "reference", "scale", "units", "max", "min", "expect",
           "doc", "goal", "weight"}
#: a weight's largest value: weights say how metrics compare, not magnitudes
MAX_WEIGHT = 1e6


@dataclass(frozen=True)
class MetricSpec:
    name: str
    kind: str
    signal: str | None = None
    reference: str | None = None
    scale: float = 1.0
    units: str = ""
    max: float | None = None
    min: float | None = None
    expect: bool | None = None
    options: dict[str, float] = field(default_factory=dict)
    doc: str = ""
    #: what a tuning wants of it: "min", "max", a target value (None: no goal)
    goal: str | float | None = None
    weight: float = 1.0

    @property
    def has_criterion(self) -> bool:
        return self.max is not None or self.min is not None or self.expect is not None

    @property
    def is_flag(self) -> bool:
        return KINDS[self.kind][3]

    def option(self, key: str, default):
        return self.options.get(key, default)

    def signals_needed(self) -> list[str]:
        if self.kind in _POOL_KINDS:
            return list(_POOL_SIGNALS[self.kind])
        return [s for s in (self.signal, self.reference) if s]

    def as_dict(self) -> dict[str, Any]:
        d = {"name": self.name, "kind": self.kind, "signal": self.signal,
             "reference": self.reference, "scale": self.scale, "units": self.units,
             "max": self.max, "min": self.min, "expect": self.expect,
             "options": dict(sorted(self.options.items()))}
        # only when given: a campaign's results keyed before goals existed stay its own
        if self.goal is not None:
            d |= {"goal": self.goal, "weight": self.weight}
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MetricSpec:
        """Build from a ``[[metric]]`` table; AuvrigError (one line) on any fault."""
        kind = d.get("kind")
        if kind not in KINDS:
            raise AuvrigError(f"kind must be one of {', '.join(KINDS)}; got {kind!r}")
        _, needs_ref, opts, flag = KINDS[kind]
        unknown = sorted(set(d) - _COMMON - set(opts))
        if unknown:
            allowed = ", ".join(sorted(_COMMON | set(opts)))
            raise AuvrigError(f"unknown key '{unknown[0]}' for kind '{kind}' (allowed: {allowed})")
        sig, ref = d.get("signal"), d.get("reference")
        if kind not in _POOL_KINDS and not isinstance(sig, str):
            raise AuvrigError(f"kind '{kind}' needs signal = \"NAME\"")
        if needs_ref and not isinstance(ref, str):
            raise AuvrigError(f"kind '{kind}' needs reference = \"NAME\"")
        if not needs_ref and ref is not None:
            raise AuvrigError(f"kind '{kind}' takes no reference")
        nums = {}
        for key in ("scale", "max", "min", *opts):
            if key in d:
                v = d[key]
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise AuvrigError(f"{key} must be a finite number, got {v!r}")
                nums[key] = float(v)
        if nums.get("scale", 1.0) == 0:
            raise AuvrigError("scale must not be 0")
        if flag and ("max" in nums or "min" in nums):
            raise AuvrigError(f"kind '{kind}' is yes/no: use expect = true|false")
        expect = d.get("expect")
        if expect is not None and (not flag or not isinstance(expect, bool)):
            raise AuvrigError("expect = true|false applies to yes/no kinds only "
                              f"({', '.join(k for k, v in KINDS.items() if v[3])})")
        if "max" in nums and "min" in nums and nums["min"] > nums["max"]:
            raise AuvrigError(f"min ({nums['min']}) is above max ({nums['max']})")
        for key in ("low", "high", "band"):
            if key in nums and not 0 < nums[key] <= 1:
                raise AuvrigError(f"{key} must be a fraction in (0, 1]")
        for key in ("window_s",):
            if key in nums and nums[key] <= 0:
                raise AuvrigError(f"{key} must be positive")
        goal, weight = cls._goal(d, flag)
        return cls(name=d["name"], kind=kind, signal=sig, reference=ref,
                   scale=nums.get("scale", 1.0), units=str(d.get("units", "")),
                   max=nums.get("max"), min=nums.get("min"), expect=expect,
                   options={k: nums[k] for k in opts if k in nums}, doc=str(d.get("doc", "")),
                   goal=goal, weight=weight)

    @staticmethod
    def _goal(d: dict[str, Any], flag: bool) -> tuple[str | float | None, float]:
        goal, weight = d.get("goal"), d.get("weight")
        if goal is None:
            if weight is not None:
                raise AuvrigError("weight applies to a metric with a goal (goal = \"min\", "
                                  "\"max\" or a target value)")
            return None, 1.0
        if flag:
            raise AuvrigError("a yes/no metric is a constraint (expect = true|false), "
                              "not a goal")
        if isinstance(goal, str):
            if goal not in ("min", "max"):
                raise AuvrigError(f"goal must be \"min\", \"max\" or a target value, got "
                                  f"{goal!r}")
        elif isinstance(goal, bool) or not isinstance(goal, int | float) \
                or not math.isfinite(goal):
            raise AuvrigError(f"goal must be \"min\", \"max\" or a finite target value, "
                              f"got {goal!r}")
        else:
            goal = float(goal)
        if weight is None:
            weight = 1.0
        if isinstance(weight, bool) or not isinstance(weight, int | float) \
                or not math.isfinite(weight) or not 0 < weight <= MAX_WEIGHT:
            raise AuvrigError(f"weight must be a number in (0, {MAX_WEIGHT:g}], got {weight!r}")
        return goal, float(weight)

    def evaluate(self, tr: Trace) -> float | bool | None:
        value = KINDS[self.kind][0](tr, self)
        if value is None or isinstance(value, bool):
            return value
        v = value * self.scale
        return v if math.isfinite(v) else None

    def passes(self, value) -> bool:
        """A missing value (never settled) fails a bound; no criterion always passes."""
        if self.expect is not None:
            return value is self.expect
        if self.max is None and self.min is None:
            return True
        if value is None:
            return False
        return (self.max is None or value <= self.max) and (self.min is None or value >= self.min)


def score(tr: Trace, metrics: list[MetricSpec]) -> tuple[dict[str, Any], list[str]]:
    """Every metric's value, and the names of those that fail their criterion."""
    values, failed = {}, []
    for m in metrics:
        v = m.evaluate(tr)
        values[m.name] = v
        if not m.passes(v):
            failed.append(m.name)
    return values, failed
