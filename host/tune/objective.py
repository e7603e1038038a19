"""A campaign's metrics as one cost: what ``auvrig tune`` minimises.

Each metric with a ``goal`` (:class:`~auvrig.host.campaign.metrics.MetricSpec`)
adds a term per run, in units of its typical size at the start (the median over
the start's runs of the value, or of its distance from a target value), times
its ``weight``:

- ``goal = "min"``: ``+value / ref``; ``"max"``: ``-value / ref``;
- ``goal = NUMBER``: ``|value - NUMBER| / ref``.

So with "min" and target goals alone the start's cost is the sum of the
weights: 1.0 for one goal means "as good as the start". A value a run does not
have (a response that never settles) counts as :data:`MISSING_TERMS` times the
typical size. The runs' costs are combined by the robust aggregate (the mean,
the worst run, or a quantile over every run: Monte-Carlo draws, scenarios, grid
cases alike).

Every criterion (``max``, ``min``, ``expect``) is a constraint: a run that fails
one adds its distance past the bound (in the metric's typical size, at least
1 for a yes/no or a missing value) to the violation, the mean over runs, and the
cost is ``objective + PENALTY * violation``, so that gains meeting every
criterion beat any that do not.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError

#: a missing value (never settled, never saw the wall) costs this many typical sizes
MISSING_TERMS = 10.0
#: weight of the constraint violation: one run in ten failing a criterion by its typical
#: size outweighs a hundredfold improvement of the objective
PENALTY = 1000.0


class TuneError(AuvrigError):
    """A tuning that cannot run; the message is one line."""


@dataclass(frozen=True)
class Aggregate:
    """How the runs' costs are combined: ``mean``, ``worst`` or ``quantile`` ``q``."""

    kind: str
    q: float = 1.0

    @classmethod
    def parse(cls, text: str) -> Aggregate:
        """``mean``, ``worst``, or a quantile as ``q90`` / ``q0.9`` / ``quantile:0.9``."""
        t = text.strip().lower()
        if t in ("mean", "worst"):
            return cls(t, 1.0)
        m = re.fullmatch(r"(?:q|quantile:)(\d+(?:\.\d*)?)", t)
        if m:
            q = float(m.group(1))
            q = q / 100.0 if q > 1.0 else q
            if 0.0 < q <= 1.0:
                return cls("quantile", q)
        raise TuneError(f"--robust {text!r}: mean, worst, or a quantile such as q90 "
                        "(0 < q <= 100)")

    def __call__(self, x: np.ndarray) -> float:
        if self.kind == "mean":
            return float(np.mean(x))
        if self.kind == "worst":
            return float(np.max(x))
        return float(np.quantile(x, self.q))

    @property
    def name(self) -> str:
        return self.kind if self.kind != "quantile" else f"q{100 * self.q:g}"


class Objective:
    """The cost of a candidate's runs (see the module doc). ``metrics``: the campaign's
    :class:`MetricSpec` list; :meth:`calibrate` on the start's results sets each
    metric's typical size before any cost is asked for."""

    def __init__(self, metrics, aggregate: Aggregate):
        self.metrics = list(metrics)
        self.goals = [m for m in self.metrics if m.goal is not None]
        self.criteria = [m for m in self.metrics if m.has_criterion]
        self.aggregate = aggregate
        self.ref: dict[str, float] = {}
        if not self.goals:
            raise TuneError("the objective's campaign gives no metric a goal (goal = \"min\", "
                            "\"max\" or a target value in a [[metric]]): nothing to tune for")

    @staticmethod
    def _distance(m, v: float) -> float:
        return abs(v - m.goal) if not isinstance(m.goal, str) else abs(v)

    def calibrate(self, results: list[dict[str, Any]]) -> None:
        """Each metric's typical size from the start's runs (1.0 in its units where the
        start gives none: every value missing or zero)."""
        for m in self.metrics:
            if m.is_flag:
                continue
            vals = [self._distance(m, v) if m.goal is not None else abs(v)
                    for v in self._values(results, m.name)]
            ref = float(np.median(vals)) if vals else 0.0
            self.ref[m.name] = ref if ref > 0 and math.isfinite(ref) else 1.0

    @staticmethod
    def _values(results, name: str) -> list[float]:
        out = []
        for r in results:
            v = r.get("metrics", {}).get(name)
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
                out.append(float(v))
        return out

    def run_terms(self, res: dict[str, Any]) -> tuple[float, float]:
        """One run's (objective, violation)."""
        if res.get("status") == "error":
            return MISSING_TERMS * sum(m.weight for m in self.goals), 1.0
        vals = res.get("metrics", {})
        obj = 0.0
        for m in self.goals:
            v = vals.get(m.name)
            if v is None or isinstance(v, bool):
                obj += m.weight * MISSING_TERMS
                continue
            r = self.ref.get(m.name, 1.0)
            obj += m.weight * ((v / r if m.goal == "min" else -v / r) if isinstance(m.goal, str)
                               else abs(v - m.goal) / r)
        viol = 0.0
        for m in self.criteria:
            v = vals.get(m.name)
            if m.passes(v):
                continue
            if m.is_flag or v is None:
                viol += 1.0
                continue
            r = self.ref.get(m.name, 1.0)
            past = max((v - m.max) if m.max is not None else 0.0,
                       (m.min - v) if m.min is not None else 0.0)
            viol += max(1.0, past / r) if past > 0 else 1.0
        return obj, viol

    def cost(self, results: list[dict[str, Any]]) -> tuple[float, float, float]:
        """(cost, objective, violation) over a candidate's runs."""
        terms = np.array([self.run_terms(r) for r in results], float).reshape(-1, 2)
        obj = self.aggregate(terms[:, 0])
        viol = float(np.mean(terms[:, 1]))
        return obj + PENALTY * viol, obj, viol

    def summary(self, results: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
        """Per metric over the runs: mean, the worst run's value (by its goal or bound),
        best, how many runs lack it, and how many fail its criterion."""
        out: dict[str, dict[str, Any]] = {}
        for m in self.metrics:
            raw = [r.get("metrics", {}).get(m.name) for r in results]
            fails = sum(not m.passes(v) for v in raw) if m.has_criterion else 0
            if m.is_flag:
                out[m.name] = {"true": sum(v is True for v in raw),
                               "false": sum(v is False for v in raw), "failing": fails}
                continue
            x = np.array(self._values(results, m.name))
            entry: dict[str, Any] = {"missing": len(raw) - int(x.size), "failing": fails}
            if x.size:
                bad = self._badness(m, x)
                entry |= {"mean": float(x.mean()), "worst": float(x[np.argmax(bad)]),
                          "best": float(x[np.argmin(bad)])}
            out[m.name] = entry
        return out

    @staticmethod
    def _badness(m, x: np.ndarray) -> np.ndarray:
        if m.goal == "max" or (m.goal is None and m.min is not None and m.max is None):
            return -x
        if m.goal is not None and not isinstance(m.goal, str):
            return np.abs(x - m.goal)
        if m.goal is None and m.min is not None and m.max is not None:
            return np.abs(x - 0.5 * (m.min + m.max))
        return x

    def failing(self, results: list[dict[str, Any]]) -> list[str]:
        """The criteria some run fails."""
        return [m.name for m in self.criteria
                if any(not m.passes(r.get("metrics", {}).get(m.name)) for r in results)]
