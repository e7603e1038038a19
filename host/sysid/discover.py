"""Find the physical effect a model is missing: fit candidates, pick one, or say none.

The workflow lives here; its parts in modules of their own: the effect library
(:mod:`.effects`), the batched replay of a measured run (:mod:`.replay`), the
fitter (:mod:`.fitter`) and what is reported of a fit (:mod:`.findings`).

The paper's loop ("repeat the entire process till the error between the
simulated and experiment are small") as a procedure:

1. A baseline: the model as it is, with the unknown initial conditions
   (heading, position) fitted as nuisance parameters.
2. Every candidate of :data:`EFFECTS` fitted to the first ``fit_share`` of the
   run (Levenberg-Marquardt, forward-difference Jacobians), its parameters and
   the nuisance initial conditions together. All candidates and all their
   perturbed parameter sets are stepped together as one numpy batch of the
   model's plant (the engine's batch path), so an iteration costs one
   simulation of the run, not one per parameter.
3. The best candidate by BIC, accepted only if it beats the baseline by a
   parsimony margin *and* explains at least ``min_holdout_share`` of the
   above-noise error on the held-out rest of the run. Otherwise ``none`` (an
   "unexplained residual" if the gap is above the noise).
4. Candidates that pass the same gates by themselves and are not worse than the
   chosen one by more than the BIC margin on both the fitted and the held-out
   part (samples counted as the residual's colour allows) are its ``aliases``:
   this run cannot tell them apart. A parameter whose interval would span most of its
   bounds, or which the Jacobian does not determine, is flagged unidentifiable
   (no interval), in the chosen effects and in every candidate's ``params``.
5. If a large gap remains, a second effect is sought the same way on top of
   the first (both fitted together), and more while what the model leaves is above
   its floor; each must shrink most of the gap, or most of what is above the floor.
   With three or more, each must still earn its place with the others in.

Residuals are heading (deg) and position (m), each divided by its noise
level (estimated from the measured run), sampled at the run's times; a run
without positions is fitted on its heading alone, with only the initial
heading as a nuisance parameter. The
simulated vehicle sees thrust from the model's own thruster block (its dead
band, delay, lag and saturation applied per candidate) and the fin angle
``measured + offset``; the compass reads ``true heading + bias``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import ModelSpec

from .compare import compare
from .denoise import denoise_inputs
from .effects import EFFECTS, NUISANCE, RIGID_NUISANCE, model_values
from .excitation import excitation
from .findings import Discovery, describe_params, determined, effect_findings, merge_round
from .fitter import Candidate, Fitter, bic, candidate
from .measured import MeasuredRun
from .outliers import set_aside_outliers
from .replay import INPUTS, Replay, noise_levels
from .vehicle import differences as vehicle_differences

__all__ = ["EFFECTS", "Discovery", "Settings", "discover"]


@dataclass
class Settings:
    """The constants that decide a search, each with its reason. How much each matters
    is measured by ``benchmarks/identify_blind.py --setting NAME=VALUE`` (the share named
    right, wrong and missed, side by side with the defaults)."""

    # The first 70 % fits, the rest is held out: 27 s of a 90 s run is enough to see a
    # wrong effect fail (a few steps of each input), and 70 % still fits every effect.
    fit_share: float = 0.7
    # A new effect must lower BIC by at least this: 10 is "very strong" evidence on
    # Kass and Raftery's scale (a likelihood ratio of about 150), and the residuals are
    # coloured, so weaker margins admit effects that fit the colour.
    bic_margin: float = 10.0
    # ... and explain this share of the held-out excess error: an effect that is there
    # explains a like share of both parts; 0.3 leaves room for a held-out part that
    # excites it less.
    min_holdout_share: float = 0.3
    # ... in a later round, or explain this share of the held-out excess instead of
    # passing the coloured margin (see Search.acceptable)
    later_holdout_share: float = 0.6
    # Look for a second effect if this much of the gap score remains, or the residual is
    # above the noise: a tenth of the gap is more than the floor of a typical run.
    second_effect_share: float = 0.1
    # ... and, simulated at the model's own rate by `compare`, shrink the whole
    # run's gap score by at least this share (the final word on every acceptance):
    # an effect must change the whole run's replay, not only trim the fitted part.
    min_gap_shrink: float = 0.2
    # A second effect must explain most of what the first left (a lag on top of a
    # delay can always trim a little more off the replay's own error), or, shrinking
    # the gap by ``min_gap_shrink`` at least, most of what it leaves above the floor
    # (near the floor the gap is mostly noise: a 2.5 deg compass bias behind a current
    # and a dead band shrank it by 35 %, and removed all of its part above the floor;
    # benchmarks/identify_blind.py --cases 44 --seed 11: named right 88.6 -> 90.9 %).
    second_min_gap_shrink: float = 0.6
    # When the second effect lowers the fit's cost this many times over, the first
    # is chosen again with the second in place (it may only have stood in for it):
    # a tenfold drop is a different model, not a refinement of the same one.
    rechoose_ratio: float = 10.0
    # Levenberg-Marquardt steps per fit: the effects' costs are smooth near their
    # minimum, which 12 steps reach from the coarse search's best point.
    iterations: int = 12
    # The replay's tick rate while fitting (None: the model's). Lower is faster,
    # but a vehicle whose heading is very sensitive to the fin near zero (pure
    # quadratic yaw damping, as docs/model.md's) then fits effects that `compare`,
    # at the model's rate, does not confirm.
    sim_rate_hz: float | None = None
    effects: tuple[str, ...] = tuple(EFFECTS)
    # Each round's fits start on these shares of the fit part, each from the last
    # (:meth:`.fitter.Fitter.fit`): over 60 s a vehicle made yaw-unstable by a Munk
    # moment diverges so far with a wrong parameter that the cost's basins are narrow,
    # and a triple with one fitted from the model as it is stopped at 90000 times the
    # noise's cost (heading 550x the noise); with these five, 2.7x (the floor 30x).
    horizons: tuple[float, ...] = (0.1, 0.2, 0.35, 0.5, 0.75)
    # The residual is "at the noise" within this many times its floor: the floor is
    # estimated (one shift of the inputs' timing, their errors one draw or level at a
    # time), and a factor of 3 on an RMS is what separates the missing effects of the
    # tests from a right model.
    noise_floor: float = 3.0
    # Another round is tried while what the model so far leaves is above this many times
    # the floor (the verdict still judges against ``noise_floor``): a right model leaves
    # at most ~1x (perfect-model runs of tests/own_sim.py: median 0.74, 95th percentile
    # 1.02), and a new effect must still pass every gate to be accepted. At 3 (the
    # verdict's factor) a 0.41 s thrust delay behind a Munk moment went unnamed with 1.5x
    # left; benchmarks/identify_blind.py --cases 44: seed 83 named right 81.8 -> 84.1 %,
    # coverage 94.4 -> 97.3 %; seeds 59 and 31 case for case the same.
    search_floor: float = 1.25
    # With a residual above the noise left, effects are named only if they explain at
    # least this share of the gap ("partial"); otherwise the verdict is "unexplained":
    # a stand-in effect can explain a fair share of a disturbance's drift, so only most
    # of the gap is taken as evidence that the named effects are there.
    partial_share: float = 0.8


#: candidates within this factor of the best cost are timed each with its own switch points
TIMING_CONTENDERS = 3.0
#: a floor above this many times the noise is said in the summary: a perfect model at
#: 10-50 Hz open loop leaves 1-3 times the noise (README), so beyond 10 "within the
#: noise" would hide how little the run can show
WIDE_FLOOR = 10.0
#: the share of the held-out error above the noise that a model found wholly on trial
#: (:meth:`Search.deeper_trial`) must explain against the model as it was: an effect that
#: is there explains a like share of both parts, and a right model all of it
TRIAL_HOLDOUT_SHARE = 0.9
#: the best candidates of a round that start their own refit when the inputs are timed
PREVIOUS_STARTS = 4
#: effects named at most: beyond four, the library's effects stand in for each other
#: (a current, a bias and an offset all turn a track) more than the data can tell apart
MAX_EFFECTS = 4

VERDICTS = {
    "none": "nothing to explain: the model matches the run within the noise",
    "effects": "the named effects bring the gap down to the noise",
    "partial": "the named effects explain part of the gap; the rest is above the noise, "
               "and the model lacks something the effect library does not hold",
    "unexplained": "no effect of the library explains the gap, which is above the noise",
    "insufficient": "the run does not excite what any effect of the library needs, so it "
                    "decides none of them",
}


def summary_words(verdict: str, shrink: float, residual: dict[str, Any],
                  tentative: list[dict[str, Any]] = (),
                  effects: list[dict[str, Any]] = ()) -> str:
    """The verdict in words first, with the share of the gap explained, the parts of
    the named effects that are zero, and where the rest is."""
    noise = residual["times_noise"][residual["channel"]] or 0.0
    text = f"{verdict}: {VERDICTS[verdict]}"
    if verdict in ("effects", "partial"):
        text += f"; {100 * max(0.0, shrink):.0f} % of the gap explained"
        for e in effects:
            if e.get("zero_parts"):
                text += f"; {e['name']} with {' and '.join(e['zero_parts'])} zero"
    if tentative:
        names = ", ".join(e["name"] for e in tentative)
        text += (f"; {names} would explain {100 * max(0.0, shrink):.0f} % of it, too little "
                 "to tell it from a stand-in for what is missing, so it is not named")
    # "Within the noise" means within the floor: where the floor is far above the noise
    # (the inputs' timing at a low rate, a closed loop), say how far, since an effect
    # smaller than that cannot show.
    wide = {ch: f for ch, f in (residual.get("floor_times_noise") or {}).items()
            if f is not None and f > WIDE_FLOOR}
    if verdict in ("none", "effects") and wide:
        ch = max(wide, key=wide.get)
        left = residual["times_noise"].get(ch) or 0.0
        text += (f"; but the floor is {wide[ch]:.0f}x the noise in {ch} (what the inputs' "
                 f"timing alone can leave; this model leaves {left:.0f}x): an effect "
                 "smaller than that cannot show in this run")
    if residual["unexplained"]:
        where = ", ".join(f"{k} {100 * v:.0f} %" for k, v in residual["regimes"].items())
        spans = ", ".join(f"{w['t0_s']:.0f}-{w['t1_s']:.0f} s" for w in residual["windows"])
        text += (f"; what is left is {noise:.0f}x the noise in {residual['channel']}, "
                 f"mostly {where} ({spans})")
    return text


class Search:
    """One identification, the procedure of the module doc: the run as cleaned (glitches
    set aside, noisy inputs as their levels), its replay and fitters, and the steps
    as methods: a round (:meth:`fit_round`, :meth:`score`), its gates (:meth:`gates`,
    :meth:`choose`, :meth:`stands`), the step timing (:meth:`timed_round`,
    :meth:`place_steps`), the floor (:meth:`against_floor`), the rounds
    (:meth:`search`) and the verdict (:meth:`verdict`). :func:`discover` makes one and
    asks it for its :meth:`discovery`."""

    def __init__(self, spec: ModelSpec, run: MeasuredRun, settings: Settings | None = None,
                 progress=None):
        self.t0 = time.perf_counter()
        self.spec, self.progress = spec, progress
        st = settings or Settings()
        unknown = [e for e in st.effects if e not in EFFECTS]
        if unknown:
            raise AuvrigError(f"unknown effect '{unknown[0]}' (known: {', '.join(EFFECTS)})")
        self.rate = spec.rate_hz if st.sim_rate_hz is None else float(st.sim_rate_hz)
        if not 1.0 <= self.rate <= spec.rate_hz:
            raise AuvrigError(f"sim_rate_hz must be 1..{spec.rate_hz:g} (the model's rate)")
        self.sigma = sigma = noise_levels(run)  # robust: the glitches do not move it
        run, self.set_aside = set_aside_outliers(run, sigma[0])
        self.run, self.inputs_seen, input_errors = denoise_inputs(run)
        # Only what the run can decide is searched for; the rest is said, with why.
        self.excited = excitation(self.run)
        self.undecided = self.excited.undecidable(st.effects)
        self.st = replace(st, effects=tuple(e for e in st.effects if e not in self.undecided))
        self.replay = Replay(replace(spec, rate_hz=self.rate) if self.rate != spec.rate_hz
                             else spec, self.run)
        self.t = self.replay.t
        self.fit_mask = self.t <= self.st.fit_share * self.t[-1]
        self.hold = ~self.fit_mask
        if self.hold.sum() < 10 or self.fit_mask.sum() < 20:
            raise AuvrigError(f"{self.run.source}: too few samples to fit and hold out part "
                              "of the run")
        self.fitter = Fitter(self.replay, self.run, sigma, self.fit_mask, input_errors)
        #: the run's sample interval (s, the median): what its log's timing resolves
        self.sample_s = float(np.median(np.diff(self.run.t_s)))
        # Initial conditions the run does not give exactly: the heading always, the
        # position where positions were measured (else nothing determines it).
        # The start's velocity over ground too, where it matters: a run that starts moving,
        # and every candidate with a current (held still over ground is moving through the
        # water); else it is at rest (fitting it freely lets a yaw-unstable vehicle's fit
        # wander off on centimetres a second).
        moving = self.replay.ground_u0 != 0.0 or self.replay.ground_v0 != 0.0
        self.nuisance = ((NUISANCE if moving else RIGID_NUISANCE) if self.run.has_position
                         else NUISANCE[:1])
        self.n_res = (int(self.fit_mask.sum())
                      + 2 * int((self.fit_mask & self.run.position_valid).sum()))
        self.whole = Fitter(self.replay, self.run, sigma, np.ones_like(self.fit_mask), input_errors)
        # fit-part cost and held-out mean square of each model timed with its own steps
        self.own_timing: dict[tuple[str, ...], tuple[float, float]] = {}
        self.n_whole = int(self.t.size) + 2 * int(self.run.position_valid.sum())
        self.timing: dict[str, Any] | None = None
        self.base = candidate((), self.nuisance)
        self.before = compare(self.spec, self.run, inputs=INPUTS)
        self.candidates_out: list[dict[str, Any]] = []

    def discovery(self) -> Discovery:
        """The rounds, then the verdict: the :class:`Discovery`."""
        return self.verdict(*self.search())

    def search(self) -> tuple[list[tuple[Candidate, dict[str, list[str]]]], Candidate | None]:
        """The rounds: a first effect, a second with it (or with a close runner-up, or,
        with none accepted alone, every pair on trial), more while the model leaves
        more than the floor; then, with three or more, the weakest pruned. The effects
        accepted, in order (each candidate with its aliases), and the pruned model (or
        None)."""
        # The effects accepted, in order: (fitted candidate, its aliases).
        steps: list[tuple[Candidate, dict[str, list[str]]]] = []
        if not self.st.effects:  # nothing to search: the model as it is, its start fitted
            self.fitter.fit([self.base], self.st.iterations)
            ranked1, first = [], None
        else:
            ranked1, first = self.timed_round([self.base], self.base, 0, None)
        self.record(ranked1, 0)
        # No effect alone passes, but the gap is above the noise: two effects may each
        # explain too little alone. The best one is taken on trial; a pair found with it
        # chooses its partner again, and whatever results must stand against the model
        # as it was, every effect's parameters determined.
        on_trial = first is None and bool(ranked1) and ranked1[0].cost < self.base.cost \
            and self.above_floor(self.base)
        if on_trial:
            first = ranked1[0]
            first.result["gap_score"] = self.gap_of(first)
        if first is not None:
            steps = [(first, self.aliases_of(first, ranked1))]
            # A second effect only if a large part of the gap remains, or what remains is
            # above the noise (a gap shrunk by 90 % can still be 40x the noise).
            if on_trial or first.result["gap_score"] > (self.st.second_effect_share
                                                        * self.base_gap()) \
                    or self.above_floor(first, self.st.search_floor):
                # Pairs with the first effect, and with a close runner-up: an effect that
                # only stood in for the right one would otherwise hide its pairs.
                # With none accepted alone, every pair.
                # The runner-up always: with a second effect hidden, the first may fit
                # well only by standing in for both (a fin offset's sway force turns the
                # track as a compass bias does, so it fits a thrust yaw moment and a bias
                # ten times better than the yaw moment alone).
                runner_up = next((c for c in ranked1 if c is not first), None)
                bases = [first] + [c for c in ranked1 if c is not first and (
                    on_trial or c is runner_up
                    or (c in ranked1[:3] and c.cost <= TIMING_CONTENDERS * first.cost))]
                ranked2, second = self.timed_round(bases, first, 1, first.result["gap_score"])
                self.record(ranked2, 1)
                ahead = [] if second is not None or on_trial else self.look_ahead(first, ranked2)
                if second is not None:
                    steps.append((second, self.aliases_of(second, ranked2)))
                    if on_trial or not set(first.effects) <= set(second.effects) \
                            or second.cost * self.st.rechoose_ratio < first.cost:
                        steps = self.rechoose(second, ranked2, steps)
                elif ahead:
                    steps += ahead
                elif on_trial:
                    steps = self.deeper_trial(ranked2) or steps
                elif not on_trial and ranked2:  # (none: the library had no more)
                    lower = min(ranked2, key=lambda c: c.cost)
                    # A pair fits better by the margin but is not determined, and the first
                    # leaves more than the noise: it may be a stand-in (a dead band for a
                    # yaw-unstable triple), and the pairs lack a third effect.
                    deeper = (self.deeper_trial(ranked2)
                              if lower.result["delta_bic"] < -self.st.bic_margin
                              and self.above_floor(first) else [])
                    if deeper:
                        steps = deeper
                    elif lower.cost * self.st.rechoose_ratio < first.cost:
                        steps = [(self.refit_from(first, lower), steps[0][1])]
            if on_trial and not self.stands(steps[-1][0]):
                steps = []
            # More effects, a round each, while what the model so far leaves is above the
            # noise floor and a new effect passes the same gates (a current, a dead band
            # and a compass bias at once).
            while (len(steps) >= 2 and len(steps[-1][0].effects) < MAX_EFFECTS
                   and self.above_floor(steps[-1][0], self.st.search_floor)):
                last = steps[-1][0]
                ranked_k, nxt = self.timed_round([last], last, len(last.effects),
                                                 last.result["gap_score"])
                self.record(ranked_k, len(last.effects))
                if nxt is None:
                    break
                steps.append((nxt, self.aliases_of(nxt, ranked_k)))
        # Each effect of three or more must still earn its place with the others in (a
        # current can absorb a heading bias found before it): the weakest is left out while
        # the model without it is not worse by the BIC margin.
        pruned = self.prune(steps[-1][0]) if steps and len(steps[-1][0].effects) >= 3 else None
        return steps, pruned

    def verdict(self, steps: list[tuple[Candidate, dict[str, list[str]]]], pruned: Candidate | None
                ) -> Discovery:
        """What the data support, in words first: the model with the accepted effects,
        the gaps before and after, what is left against the floor, the verdict and
        the report."""
        chosen_effects: list[dict[str, Any]] = []
        for c, aliases in steps:
            chosen_effects = merge_round(chosen_effects, c.result["_effects"], aliases)
        current = steps[-1][0] if steps else self.base
        if pruned is not None and pruned is not current:
            aliases_by_name = {e["name"]: e["aliases"] for e in chosen_effects}
            chosen_effects = [dict(e, aliases=aliases_by_name.get(e["name"], []))
                              for e in pruned.result["_effects"]]
            current = pruned
        verdict = "effects" if steps else "none"
        new_values = (model_values(self.spec, chosen_effects, self.replay.roles)
                      if chosen_effects else {})
        new_spec = self.spec.with_params(new_values) if new_values else self.spec
        after = compare(new_spec, self.run, inputs=INPUTS) if new_values else self.before
        # The gaps before and after as each model replays the run at its best: the run's
        # steps as the search timed them (the data's, not a model's) and each model's own
        # fitted start, so that what the named effects explain is not lost in the spread
        # of steps over their intervals or in a start read from one noisy sample.
        plain = (self.before, after)  # as `sysid compare --inputs linear` gives them
        timed_in = self.timed_inputs()
        as_was = candidate((), self.nuisance)
        self.fitter.fit([as_was], self.st.iterations)
        before = self.replayed(self.spec, as_was)
        after = self.replayed(new_spec, current) if new_values else before

        def shrink_of(after) -> float:
            return 1.0 - after["score"] / before["score"] if before["score"] else 0.0

        above, residual = self.remaining(current, after)
        shrink = shrink_of(after)
        tentative: list[dict[str, Any]] = []
        if verdict == "effects" and above:
            if shrink >= self.st.partial_share:
                # named, but the model still lacks what the library has not
                verdict = "partial"
            else:
                # So much is left that the effect may only stand in for what is missing (a
                # disturbance's drift looks like a fin offset): no name, only what it would
                # be, and the model stays as it was.
                verdict, tentative = "unexplained", chosen_effects
                new_values, new_spec, after = {}, self.spec, before
                above, residual = self.remaining(self.base, before)
        elif verdict == "none" and above:
            verdict = "unexplained"
        # the run decides no effect of the library: nothing is claimed
        if not self.st.effects:
            verdict, tentative = "insufficient", []
        report = {"model": self.spec.name, "measured": self.run.source,
                  "samples": int(self.t.size),
                  "duration_s": float(self.t[-1]), "inputs": INPUTS, "verdict": verdict,
                  "summary": summary_words(verdict, shrink, residual, tentative,
                                           chosen_effects),
                  "tentative": tentative,
                  "set_aside": self.set_aside,
                  "input_noise": self.inputs_seen,
                  "undecided": [{"name": e, "needs": why}
                                for e, why in self.undecided.items()],
                  "residual": residual,
                  "effects": chosen_effects if verdict in ("effects", "partial") else [],
                  "gap_before": self.gap(before), "gap_after": self.gap(after),
                  # both replayed with the run's steps as the search timed them (if it
                  # did) and each model's fitted start
                  "gap_steps_timed": bool(self.replay.switch and timed_in is not None),
                  # and as `sysid compare --inputs linear` scores the models
                  "gap_plain": {"before": self.gap(plain[0]), "after": self.gap(plain[1])},
                  "gap_shrink": shrink_of(after),
                  "candidates": self.candidates_out,
                  "noise": {"heading_deg": self.sigma[0], "position_m": self.sigma[1]},
                  "model_values": new_values, "simulations": self.fitter.sims,
                  "input_steps": self.timing,
                  "wall_s": time.perf_counter() - self.t0}
        # Not the model's vehicle: said first, and the answer still given.
        report["vehicle"] = {"differences": vehicle_differences(self.run.metadata),
                             "known": bool(self.run.metadata)}
        if verdict == "insufficient":
            report["summary"] = (f"insufficient: {VERDICTS['insufficient']}: "
                                 + "; ".join(self.excited.missing()))
        elif self.undecided:
            report["summary"] += "; this run cannot decide: " + ", ".join(
                f"{e} ({why})" for e, why in self.undecided.items())
        if self.set_aside["heading"]:
            report["summary"] += (f"; {self.set_aside['heading']} heading samples set aside "
                                  f"({self.set_aside['why']})")
        for ch, seen in self.inputs_seen.items():
            if seen["denoised"]:
                report["summary"] += (f"; the measured {ch} carries noise of "
                                      f"{seen['noise_sd']:.2g} and was replayed as its "
                                      f"{seen['levels']} levels")
        if report["vehicle"]["differences"]:
            report["summary"] = ("not the vehicle the model describes: "
                                 + "; ".join(report["vehicle"]["differences"])
                                 + ". " + report["summary"])
        return Discovery(report, new_spec, before, after)

    def ratio_of(self, c: Candidate) -> float:
        r = c.resid if c.resid is not None else np.zeros(2)
        rho = float(np.corrcoef(r[:-1], r[1:])[0, 1]) if r.size > 3 and r.std() > 0 else 0.0
        return max(1e-3, (1 - rho) / (1 + rho)) if rho > 0 else 1.0

    def acceptable(self, c: Candidate, round_: int = 0) -> bool:
        """BIC margin, held-out share, physical size and parameters the data determine
        (none on a bound, an interval clear of "absent"): the gates before compare. In a
        later round, a held-out share of :attr:`Settings.later_holdout_share` stands for
        the coloured margin: the colour is then mostly what the run's low rate leaves
        (the inputs' timing), and what the fit predicts of the part it never saw does
        not depend on how many samples that colour leaves independent."""
        coloured = c.result["delta_bic_eff"] < -self.st.bic_margin or (
            round_ > 0 and c.result["holdout_share"] >= self.st.later_holdout_share)
        return (c.result["delta_bic"] < -self.st.bic_margin
                and coloured and c.result["significant"]
                and c.result["holdout_share"] >= self.st.min_holdout_share
                and c.result["determined"])

    def gates(self, c: Candidate, round_: int, current_score: float | None,
              control: Candidate | None = None) -> bool:
        """BIC margin, held-out share, physical size; then compare's gap against
        ``current_score`` (None: the model as it is, :meth:`base_gap`). A later round's
        effect that shrinks the gap by less than most of it passes if it removes most of
        what ``control`` (the model so far) leaves above its floor (:meth:`excess`)."""
        share = c.result["holdout_share"]
        ok = self.acceptable(c, round_)
        if ok:  # the final gate: the whole run, at the model's rate, through compare
            if current_score is None:
                current_score = self.base_gap()
            c.result["gap_score"] = self.gap_of(c)
            need = self.st.min_gap_shrink if round_ == 0 else self.st.second_min_gap_shrink
            ok = c.result["gap_score"] <= (1.0 - need) * current_score
            if not ok and round_ > 0 and control is not None \
                    and c.result["gap_score"] <= (1.0 - self.st.min_gap_shrink) * current_score:
                # Near the floor, the gap score is mostly noise and the inputs' timing,
                # which no effect removes: a third effect on a model that already
                # explains 99 % of the gap cannot shrink what is left by most of it.
                # What is left above the floor it can (and must).
                was = self.excess(control)
                c.result["excess_shrink"] = 1.0 - self.excess(c) / was if was > 0 else 0.0
                ok = c.result["excess_shrink"] >= self.st.second_min_gap_shrink
            # ... with its parameters determined as the report states them: with what the
            # run leaves unknown of its inputs, an interval may reach the value meaning
            # "absent" (a 0.1 s delay on a 5 Hz run), and then nothing is named.
            if ok and not self.reported_determined(c, c.effects[-1:]):
                ok = False
                c.result["reported_undetermined"] = True
        if self.progress:
            self.progress(f"round {round_ + 1}: {c.name} dBIC {c.result['delta_bic']:.1f} "
                          f"(coloured {c.result['delta_bic_eff']:.1f}) "
                          f"held-out share {share:.2f}"
                          + ("" if c.result["significant"] else " not significant")
                          + ("" if c.result["determined"] else " not determined")
                          + (f" gap {c.result['gap_score']:.3f} (was {current_score:.3f})"
                             if "gap_score" in c.result and current_score is not None else "")
                          + (f" above the floor {100 * c.result['excess_shrink']:.0f} % less"
                             if "excess_shrink" in c.result else "")
                          + (" not determined with the inputs' unknowns"
                             if c.result.get("reported_undetermined") else "")
                          + f" -> {'accept' if ok else 'reject'}")
        return ok

    def against_floor(self, model: Candidate, factor: float | None = None
                      ) -> tuple[dict, dict, bool]:
        """What ``model`` (fitted) leaves per channel and its floor, in noise units, and
        whether it is above ``factor`` (default ``noise_floor``) times the floor in any
        channel."""
        factor = self.st.noise_floor if factor is None else factor
        left, floor = self.fitter.times_noise(model), self.fitter.replay_floor(model)
        return left, floor, any(left[k] is not None and left[k] > factor * floor[k]
                                for k in left)

    def above_floor(self, model: Candidate, factor: float | None = None) -> bool:
        return self.against_floor(model, factor)[2]

    def excess(self, model: Candidate) -> float:
        """What ``model`` (fitted) leaves above its floor, summed over the channels as
        independent errors: the sum of ``left**2 - floor**2`` where positive (noise
        units squared; 0: at the floor)."""
        left, floor, _ = self.against_floor(model)
        return float(sum(max(0.0, left[k] ** 2 - floor[k] ** 2) for k in left
                         if left[k] is not None and floor[k] is not None))

    def seeded(self, effects: tuple[str, ...], source: Candidate) -> Candidate:
        """A candidate of ``effects`` starting from ``source``'s values where they share a
        parameter (the effects already fitted, the nuisance initial conditions)."""
        c = candidate(effects, self.nuisance)
        for i, p in enumerate(c.params):
            for j, q in enumerate(source.params):
                if p == q:
                    c.theta[i] = source.theta[j]
        return c

    def fit_round(self, bases: list[Candidate], control: Candidate,
                  previous: list[Candidate] = ()) -> list[Candidate]:
        """Fit every candidate ``base.effects + (e,)`` of each of ``bases`` (seeded from
        it; the same set of effects once) beside ``control`` (the model so far, fitted
        on in the same batches, so a new effect is judged against the best the old
        model can do, not its last step) and score each against it; ranked by BIC.
        The best few of ``previous`` (the same round before the inputs were timed
        again) are start points too, of the candidate with their effects."""
        cands, seen, delayed = [], set(), set()
        for b in bases:
            for e in self.st.effects:
                if e not in b.effects and frozenset(b.effects + (e,)) not in seen:
                    seen.add(frozenset(b.effects + (e,)))
                    cands.append(self.seeded(b.effects + (e,), b))
                    if any(not p.smooth for p in b.params):
                        delayed.add(id(cands[-1]))
        self.fitter.starts(cands)
        # A new timing of the inputs moves the coarse search's best point: an effect
        # that destabilises the heading (a Munk moment) can then start outside the basin
        # it was fitted in a moment ago, and be lost from the round.
        before = {frozenset(p.effects): p for p in previous[:PREVIOUS_STARTS]}
        for c in cands:
            p = before.get(frozenset(c.effects))
            if p is not None and p.params == c.params:
                c.alternates.append(p.theta.copy())
        control.done, control.lam = False, 1e-2
        self.fitter.fit(cands + [control], self.st.iterations, self.st.horizons)
        # A staircase parameter (a delay) was gridded with the initial conditions
        # as measured; grid it again around its value with the fitted ones, refit.
        # A delay fitted in an earlier round is only refined, tick by tick.
        stairs = [c for c in cands if not all(p.smooth for p in c.params)]
        for level, group in ((0, [c for c in stairs if id(c) not in delayed]),
                             (2, [c for c in stairs if id(c) in delayed])):
            if group:
                self.fitter.profile(group, max(4, self.st.iterations // 2), first_level=level)
        # ... but a delay fitted without an effect the data hold may have settled off its
        # value by more than a few ticks (0.56 s for a true 0.49 s, with a compass bias
        # missing): the best few with it are gridded again more widely.
        again = sorted((c for c in stairs if id(c) in delayed), key=lambda c: c.cost)[:2]
        if again:
            self.fitter.profile(again, max(4, self.st.iterations // 2), first_level=1)
        self.fitter.hold_out(cands + [control])
        self.score(cands, control)
        ranked = sorted(cands, key=lambda c: c.result["bic"])
        if self.progress:
            self.progress(f"  control {control.name} cost {control.cost:.1f} "
                          f"hold {control.hold:.2f}; "
                          + ", ".join(f"{c.name} {c.cost:.1f}/{c.hold:.2f}"
                                      for c in ranked[:4]))
        return ranked

    def score(self, cands: list[Candidate], control: Candidate) -> None:
        """Each candidate's evidence against ``control`` (both fitted, held out)."""
        bic_cur = bic(control.cost, self.n_res, len(control.params))
        for c in cands:
            c.result = {"name": c.effects[-1], "with": list(c.effects[:-1]),
                        "bic": bic(c.cost, self.n_res, len(c.params)),
                        "fit_cost": c.cost,
                        "improvement": (control.cost - c.cost) / control.cost}
            c.result["delta_bic"] = c.result["bic"] - bic_cur
            # The same with the samples counted as the residual's colour allows: a
            # disturbance leaves a residual of few independent samples, and a small
            # share of it fitted away is no evidence of a missing effect.
            ratio = self.ratio_of(c)
            n_eff = max(2.0, self.n_res * ratio)
            c.result["delta_bic_eff"] = (
                n_eff * math.log(max(c.cost, 1e-12) / max(control.cost, 1e-12))
                + (len(c.params) - len(control.params)) * math.log(n_eff))
            c.result["independent_samples"] = n_eff
            vals = c.values(c.theta)
            c.result["significant"] = any(
                abs(vals[p.target] - p.neutral) > max(p.least, self.sample_s
                                                      if p.sample_resolved else 0.0)
                for p in EFFECTS[c.effects[-1]].params)
            excess = max(control.hold - 1.0, 1e-9)   # above-noise error held out (variance)
            c.result["holdout_share"] = ((control.hold - c.hold) / excess
                                         if control.hold > 1.0 else 0.0)
            mine = {q.target for q in EFFECTS[c.effects[-1]].params}
            c.result["_own_params"] = [p for p in describe_params(c, self.n_res, ratio)
                                       if p["target"] in mine]
            c.result["determined"] = determined(c.result["_own_params"])

    def record(self, ranked: list[Candidate], round_: int) -> None:
        for c in ranked:
            self.candidates_out.append({k: v for k, v in c.result.items()
                                   if k not in ("fit_cost", "_effects", "_own_params")}
                                  | {"round": round_ + 1, "score": c.result["bic"],
                                     "params": c.result["_own_params"]})

    def choose(self, ranked: list[Candidate], round_: int, current_score: float | None,
               control: Candidate | None = None) -> Candidate | None:
        """The best by BIC that passes every gate (the first three are examined: one
        that fits the fitted part best can still fail the held-out part)."""
        return next((c for c in ranked[:3] if self.gates(c, round_, current_score,
                                                           control)), None)

    def aliases_of(self, best: Candidate, ranked: list[Candidate]) -> dict[str, list[str]]:
        """Per effect of ``best``, the effects that can take its place (the rest of the
        model the same) in an explanation the run does not reject.

        Indistinguishable: an acceptable explanation by itself that the run does
        not reject in favour of the chosen one, i.e. not worse by more than the
        BIC margin on both the fitted and the held-out part (samples counted as
        the residual's colour allows: a coloured residual has fewer independent
        ones). Two effects that differ by a few percent of a term fit each part
        about equally, and the parts then disagree on which is better."""
        n_eff = self.n_res * self.ratio_of(best)
        n_eff_hold = n_eff * self.hold.sum() / self.fit_mask.sum()

        def not_worse(c_parts: tuple[float, float], best_parts: tuple[float, float]) -> bool:
            worse_fit = n_eff * math.log(max(c_parts[0], 1e-12) / max(best_parts[0], 1e-12))
            worse_hold = n_eff_hold * math.log(max(c_parts[1], 1e-12)
                                               / max(best_parts[1], 1e-12))
            return not (worse_fit > self.st.bic_margin and worse_hold > self.st.bic_margin)

        def as_good(c: Candidate) -> bool:
            # With the run's steps timed, each model is also compared with its own
            # timing: the shared one is the chosen model's and favours it.
            mine, theirs = self.own_timing.get(c.effects), self.own_timing.get(best.effects)
            return self.acceptable(c) and (not_worse((c.cost, c.hold), (best.cost, best.hold))
                                      or (mine is not None and theirs is not None
                                          and not_worse(mine, theirs)))

        out: dict[str, list[str]] = {}
        for c in ranked:
            gone = [e for e in best.effects if e not in c.effects]
            came = [e for e in c.effects if e not in best.effects]
            # one effect swapped for another: the other is its alias
            if c is not best and len(gone) == 1 and len(came) == 1 and as_good(c):
                out.setdefault(gone[0], []).append(came[0])
        return out

    def gap_of(self, c: Candidate) -> float:
        """compare's gap score (the whole run, the model's rate) of ``c``'s model, replayed
        as the verdict replays it: from ``c``'s own fitted start, with the run's steps as
        timed so far. (From the run's first samples instead, a start velocity read off a
        few noisy positions, different with every dropped row, can hide what an effect
        explains: a true 0.41 s delay once made the gap grow.)"""
        if c.effects:
            c.result["_effects"] = effect_findings(c, self.n_res, self.ratio_of(c),
                                                 self.fitter.input_unknowns(c))
            spec = self.spec.with_params(model_values(self.spec, c.result["_effects"],
                                                      self.replay.roles))
        else:
            spec = self.spec
        return self.replayed(spec, c)["score"]

    def timed_inputs(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The inputs per tick with the run's steps as timed so far (None: the search
        simulates at another rate than the model's, whose ticks they are not)."""
        return ((self.replay.volts, self.replay.fin_deg) if self.rate == self.spec.rate_hz
                else None)

    def replayed(self, spec: ModelSpec, c: Candidate) -> dict[str, Any]:
        """compare of ``spec`` (``c``'s model) replayed at its best: from ``c``'s own
        fitted start, with the run's steps as timed."""
        return compare(spec, self.run, inputs=INPUTS, tick_inputs=self.timed_inputs(),
                       start=self.replay.start_of(c.values(c.theta)))

    def base_gap(self) -> float:
        """:meth:`gap_of` the model as it is (fitted as the control of every first
        round): what a first effect must shrink."""
        return self.gap_of(self.base)

    def stands(self, c: Candidate) -> bool:
        """Whether ``c`` passes every gate against the model as it was, with the
        parameters of each of its effects determined (not only the last one's)."""
        self.score([c], self.base)
        params = describe_params(c, self.n_res, self.ratio_of(c))
        return all(determined([p for p in params
                               if p["target"] in {q.target for q in EFFECTS[e].params}])
                   for e in c.effects) and self.gates(c, 0, None) \
            and self.reported_determined(c, c.effects)

    def reported_determined(self, c: Candidate, effects: tuple[str, ...]) -> bool:
        """Whether each of ``effects`` of ``c`` is determined by its parameters as the
        report states them (``c.result["_effects"]``, :meth:`gap_of`)."""
        found = {e["name"]: e for e in c.result.get("_effects", [])}
        return all(e in found and determined(found[e].get("components", found[e]["detail"]))
                   for e in effects)

    def refit_from(self, model: Candidate, lower: Candidate) -> Candidate:
        """A candidate of a later round reached a much lower cost but was not accepted:
        its values of ``model``'s parameters may lie in a better minimum than the one
        ``model``'s own fit settled in. ``model`` fitted again from there; the refit
        if it fits better and passes the same gates, else ``model``."""
        again = self.seeded(model.effects, lower)
        self.fitter.fit([again], self.st.iterations)
        if not all(p.smooth for p in again.params):
            self.fitter.profile([again], max(4, self.st.iterations // 2), first_level=2)
        if again.cost >= model.cost:
            return model
        self.fitter.hold_out([again])
        self.score([again], self.base)
        if self.progress:
            self.progress(f"  {model.name} refitted from {lower.name}'s values: cost "
                          f"{model.cost:.1f} -> {again.cost:.1f}")
        return again if self.gates(again, 0, None) else model

    def rechoose(self, pair: Candidate, ranked2: list[Candidate], steps):
        """The first effect was chosen without the second, which then lowered the cost
        many times over: the first may only have stood in for it. With the second in
        place (fitted alone from the pair's values), choose its partner again among
        every other effect, the first included: a partner that passes the gates
        against the second alone and beats the pair by the BIC margin replaces the
        first; none at all, and the second alone stands if it passes by itself."""
        second = pair.effects[-1]
        alone = self.seeded((second,), pair)
        ranked3 = self.fit_round([alone], alone)
        self.record(ranked3, 2)
        self.score([alone], self.base)
        alone_ok = self.gates(alone, 0, None)
        if "gap_score" not in alone.result:  # gates stopped before compare
            alone.result["gap_score"] = self.gap_of(alone)
        partner = self.choose(ranked3, 1, alone.result["gap_score"], alone)
        first_step = (alone, self.aliases_of(pair, ranked2))
        if partner is None:
            return [first_step] if alone_ok else steps
        if set(partner.effects) == set(pair.effects) \
                or partner.result["bic"] > pair.result["bic"] - self.st.bic_margin:
            return steps
        return [first_step, (partner, self.aliases_of(partner, ranked3))]

    def look_ahead(self, first: Candidate, ranked2: list[Candidate]) -> list:
        """No second effect explains most of what ``first`` left, but one passes every
        other gate and explains a fair share (:attr:`Settings.min_gap_shrink`): with two
        more effects hidden, each explains only part of the rest. It is taken on trial
        for a third round; a third that, with it, explains most of what ``first`` left
        (the second round's own gate) makes both steps; else nothing."""
        if not self.above_floor(first):
            return []
        trial = next((c for c in ranked2[:3] if "gap_score" in c.result
                      and c.result["gap_score"]
                      <= (1.0 - self.st.min_gap_shrink) * first.result["gap_score"]), None)
        if trial is None:
            return []
        ranked3, third = self.timed_round([trial], trial, 2, first.result["gap_score"])
        self.record(ranked3, 2)
        if third is None:
            return []
        return [(trial, self.aliases_of(trial, ranked2)), (third, self.aliases_of(third, ranked3))]

    def deeper_trial(self, ranked2: list[Candidate]) -> list:
        """No effect passed alone, nor a pair: with three effects hidden, each pair still
        lacks one, and its parameters stand in for it (a pair of a triple with a Munk
        moment left the yaw-unstable heading 200x the noise, every parameter undetermined).
        The best few pairs that beat the model as it was by the BIC margin are taken on
        trial for a third round; a third effect that passes its gates makes the steps
        (the pair, then the triple), if the triple also stands as a whole against the
        model as it was (:meth:`stands`); else nothing."""
        pairs = [c for c in ranked2[:3] if c.result["bic"] - bic(self.base.cost, self.n_res,
                                                                len(self.base.params))
                 < -self.st.bic_margin]
        if not pairs:
            return []
        trial = pairs[0]
        trial.result["gap_score"] = self.gap_of(trial)
        ranked3, third = self.timed_round(pairs, trial, 2, trial.result["gap_score"])
        self.record(ranked3, 2)
        if third is None:
            return []
        # A model no part of which passed alone must convince as a whole: three stand-ins
        # for a 1.5x mass (a current, a dead band, a thrust yaw moment) explained 63 % of
        # the held-out error and 79 % of the gap; three that are there explain it all.
        self.score([third], self.base)
        if third.result["holdout_share"] < TRIAL_HOLDOUT_SHARE or self.above_floor(third) \
                or not self.stands(third):
            if self.progress:
                self.progress(f"  trial {third.name}: held-out share "
                              f"{third.result['holdout_share']:.2f} against the model as it "
                              "was, above the floor, or not standing as a whole -> reject")
            return []
        pair = next((c for c in pairs if set(c.effects) <= set(third.effects)), trial)
        if "_effects" not in pair.result:
            pair.result["gap_score"] = self.gap_of(pair)
        return [(pair, self.aliases_of(pair, ranked2)), (third, self.aliases_of(third, ranked3))]

    def prune(self, final: Candidate) -> Candidate:
        """``final`` less the effects that do not earn their place with the others in
        (see the caller), each removal refitted from ``final``'s values; the model that
        results, its findings and gap computed."""
        model = final
        while len(model.effects) >= 3:
            reduced = [self.seeded(tuple(e for e in model.effects if e != drop), model)
                       for drop in model.effects]
            self.fitter.fit(reduced, self.st.iterations)
            if any(not all(p.smooth for p in c.params) for c in reduced):
                self.fitter.profile([c for c in reduced if not all(p.smooth for p in c.params)],
                               max(4, self.st.iterations // 2), first_level=2)
            bic_model = bic(model.cost, self.n_res, len(model.params))
            weakest = min(reduced, key=lambda c: bic(c.cost, self.n_res, len(c.params)))
            loss = bic(weakest.cost, self.n_res, len(weakest.params)) - bic_model
            if self.progress:
                dropped = set(model.effects) - set(weakest.effects)
                self.progress(f"  check: without {', '.join(dropped)} BIC +{loss:.1f}")
            if loss > self.st.bic_margin:
                break
            self.fitter.hold_out([weakest])
            self.score([weakest], self.base)
            weakest.result["gap_score"] = self.gap_of(weakest)
            model = weakest
        return model

    def timed(self, lead: Candidate) -> tuple[Candidate, float]:
        """``lead`` with the switch points of the run's stepped commands (:mod:`.timing`)
        fitted beside its own parameters, and its BIC. Over the whole run: a switch
        point is the data's, not the model's, and the held-out part's steps need
        theirs as much as the fitted part's."""
        own = tuple(p for p in lead.params if p not in NUISANCE)
        steps = tuple(s.param() for s in self.replay.steps)
        params = own + steps + lead.params[len(own):]  # a candidate's nuisance comes last
        theta = np.concatenate([lead.theta[:len(own)], [p.start for p in steps],
                                lead.theta[len(own):]])
        c = Candidate(lead.effects, params, theta)
        self.whole.fit([c], 2 * self.st.iterations)
        if not all(p.smooth for p in own):  # a delay: found again with the new timing
            self.whole.profile([c], max(4, self.st.iterations // 2), first_level=2)
        if c.resid is not None:  # its fit and held-out parts, as a round scores them
            r = c.resid.reshape(-1, self.t.size)
            self.own_timing[lead.effects] = (float(np.sum(r[:, self.fit_mask] ** 2)),
                                        float(np.mean(r[:, ~self.fit_mask] ** 2)))
        return c, bic(c.cost, self.n_whole, len(lead.params))

    def place_steps(self, contenders: list[Candidate]) -> dict[str, Any]:
        """Time the steps with each contender (the round's best few), keep the switch
        points of the one that fits best with its own, and replay every later
        simulation so: each model is judged with the timing that suits it, not with
        one that suits another."""
        fits = [self.timed(c) for c in contenders]
        best, _ = min(fits, key=lambda f: f[1])
        values = best.values(best.theta)
        self.replay.set_switch_points({s: values[s.target] for s in self.replay.steps})
        if self.progress:
            self.progress(f"  input steps: {len(self.replay.steps)} switch points fitted with "
                          + ", ".join(f"{c.name} (whole-run BIC {b:.1f})" for c, b in fits)
                          + f"; {best.name}'s kept")
        return {"steps": len(self.replay.steps), "fitted_with": list(best.effects)}

    def timed_round(self, bases: list[Candidate], control: Candidate, round_: int,
                    current_score: float | None) -> tuple[list[Candidate], Candidate | None]:
        """:func:`fit_round` and :func:`choose`, with the run's steps timed (first by the
        best models of the first round; later only to confirm a candidate that would
        be accepted) and the round fitted again on the inputs as they were; once
        more if that changed which model is best. The ranking and the choice."""
        # A later round starts on the inputs interpolated: the steps timed for the
        # model so far suit it, and would hide what it lacks.
        kept = (dict(self.replay.switch), self.timing)
        if round_ > 0 and self.timing is not None:
            self.replay.set_switch_points({})
            self.timing = None
        ranked = self.fit_round(bases, control)
        best = self.choose(ranked, round_, current_score, control)
        if best is None and kept[1] is not None:  # nothing new: the timing as it was
            self.replay.set_switch_points(kept[0])
            self.timing = kept[1]
            control.done, control.lam = False, 1e-2
            self.fitter.fit([control], self.st.iterations)
            return ranked, None
        for _ in range(2):
            if not self.replay.steps or (self.timing is not None and best is None):
                break
            # The model so far is always a contender: a new effect must prove itself
            # with the timing that suits the old model too.
            pool = [c for c in sorted(ranked, key=lambda c: c.cost)[:3]
                    if c.cost <= TIMING_CONTENDERS * min(ranked[0].cost, control.cost)]
            contenders = sorted(pool + [control], key=lambda c: c.cost)
            if (self.timing is not None
                    and contenders[0].effects == tuple(self.timing["fitted_with"])):
                break
            self.timing = self.place_steps(contenders)
            ranked = self.fit_round(bases, control, ranked)
            best = self.choose(ranked, round_, current_score, control)
        return ranked, best

    def gap(self, r):
        return {"heading_rms_deg": r["heading_rms_deg"], "position_rms_m": r["position_rms_m"],
                "score": r["score"]}

    def remaining(self, model: Candidate, comparison) -> tuple[bool, dict[str, Any]]:
        """What is left, against the sensor noise: measured on the fitted model (its
        initial conditions fitted too: a start read from one noisy sample is no model
        error), over the whole run; located by compare's windows and regimes."""
        left, floor, above = self.against_floor(model)
        res_h, res_p = left["heading"], left["position"]
        return above, {
            "heading_rms_deg": comparison["heading_rms_deg"],
            "position_rms_m": comparison["position_rms_m"],
            "times_noise": {"heading": res_h, "position": res_p},
            # what a perfect model would leave (noise and the inputs' sampling)
            "floor_times_noise": floor,
            "unexplained": above,
            "channel": "position" if (res_p or 0.0) > res_h else "heading",
            "regimes": {k: v for k, v in sorted(comparison["gap_by_regime"].items(),
                                                key=lambda kv: -kv[1]) if v >= 0.05},
            "windows": comparison["windows"][:3]}


def discover(spec: ModelSpec, run: MeasuredRun, settings: Settings | None = None,
             progress=None) -> Discovery:
    """Run the procedure of the module doc: a :class:`Discovery` (the JSON-ready
    report, the model with the effects added, the comparisons before and after).
    ``progress`` (optional) is called with a line of text at each step."""
    return Search(spec, run, settings, progress).discovery()
