"""A measured run replayed through a model's plant, for many parameter sets at once.

:class:`Replay` drives the plant of a model with a measured run's inputs (the
thrust through the model's own thruster block, the measured fin angle), one
numpy batch for every parameter set asked for, and samples heading and
position at the run's times. :func:`noise_levels` estimates the measured
signals' noise, which scales every residual.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import Engine, ModelSpec

from .compare import plant_of, replay_inputs, start_ground_velocity
from .effects import WaterCurrent, role_params
from .measured import MeasuredRun
from .timing import UNTIMED, Step, find_steps, stepped_inputs

# Measured inputs are interpolated linearly for the replay and for the gaps reported
# (`auvrig sysid compare --inputs linear` reproduces them): a logger samples a
# faster controller, so a step falls between samples; a hold would bias a delay.
INPUTS = "linear"
#: members simulated in one batch at most: a batch keeps every tick of each (about
#: 0.9 MB a member for a 90 s run at 100 Hz), and a bigger one is no faster
MAX_BATCH = 32


class Replay:
    """The model's plant driven by a measured run, for many parameter sets at once.

    ``members`` are dicts of effect targets (``thruster.delay_s``...) -> value;
    targets not given keep the model's values. :meth:`run` returns heading
    (deg, what the compass reads) and position (m) at the run's sample times,
    each ``(len(members), samples)``.
    """

    def __init__(self, spec: ModelSpec, run: MeasuredRun, inputs: str = INPUTS):
        self.spec = spec
        self.run = run
        self.inputs = inputs
        self.plant = plant_of(spec)
        writers = {sig: b for b in spec.blocks for sig in b.outputs.values()}
        thrusters = [b for b in spec.blocks if b.type == "thruster"]
        fins = [b for b in spec.blocks if b.type == "convert"
                and b.outputs.get("y") == self.plant.inputs.get("fin_rad")]
        if len(thrusters) != 1 or not fins:
            raise AuvrigError(f"model '{spec.name}': discover needs one thruster block and a "
                              "deg_to_rad convert block feeding the plant's fin (as the paper "
                              "preset has)")
        self.thruster, self.fin = thrusters[0], fins[0]
        #: the blocks that play the effects' roles (see :mod:`.effects`)
        self.roles = {"vehicle": self.plant.name, "thruster": self.thruster.name,
                      "fin": self.fin.name}
        #: the thruster block's and the plant's parameters the effects set (as the
        #: library lists them: a new effect of these roles needs no change here)
        self.thruster_params = role_params("thruster")
        self.vehicle_params = role_params("vehicle")
        self.thrust_sig = self.plant.inputs["thrust_n"]
        self.fin_sig = self.plant.inputs["fin_rad"]
        for sig in (self.thrust_sig, self.fin_sig):
            if len(writers[sig].outputs) != 1:
                raise AuvrigError(f"model '{spec.name}': signal '{sig}' must come from a "
                                  "one-output block")
        #: no water current in the model: its initial conditions act rigidly
        self.still_water = float(self.plant.params["current_mps"]) == 0.0
        self.compass_bias = next((float(b.params["bias_deg"]) for b in spec.blocks
                                  if b.type == "compass"), 0.0)
        self.t = run.t_s - run.t_s[0]
        self.n = int(math.ceil(self.t[-1] * spec.rate_hz)) + 1
        self.t_tick = np.arange(self.n) / spec.rate_hz
        volts, fin_deg = replay_inputs(run, self.t_tick, inputs)
        self._base = {"thruster_v": volts, "fin_deg": fin_deg}
        #: the run's stepped commands (:mod:`.timing`), whose switch points a fit may set
        self.steps = find_steps(run)
        #: the stepped commands not timed: their switch points stay unknown, and a
        #: member may still set one (to see what it would change)
        self.untimed_steps = find_steps(run, UNTIMED)
        self._by_target = {s.target: s for s in self.steps + self.untimed_steps}
        self.set_switch_points({})
        out = run.outputs
        self.psi0 = float(out["heading_deg"][0])
        # Without positions the model's own start stands (and is not fitted).
        self.x0, self.y0 = (run.first_position() if run.has_position
                            else (float(self.plant.params["x0_m"]),
                                  float(self.plant.params["y0_m"])))
        #: the velocity over ground at the start, body axes (surge, sway; m/s): from
        #: the first second of positions; without them, at rest over ground
        self.ground_u0, self.ground_v0 = start_ground_velocity(run, self.psi0
                                                               - self.compass_bias)

    def set_switch_points(self, points: dict[Step, float]) -> None:
        """Replay every later simulation with these steps at these points of their
        intervals (fractions, :func:`.timing.stepped_inputs`); ``{}``: interpolated."""
        self.switch = dict(points)
        inputs = stepped_inputs(self.run, self.t_tick, self._base, self.switch)
        self.volts, self.fin_deg = inputs["thruster_v"], inputs["fin_deg"]
        self._thrust_cache: dict[tuple, np.ndarray] = {}

    def _inputs_of(self, m: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """A member's own input series (V, deg per tick), if it sets switch points."""
        mine = {self._by_target[k]: v for k, v in m.items() if k in self._by_target}
        if not mine:
            return self.volts, self.fin_deg
        inputs = stepped_inputs(self.run, self.t_tick, self._base, self.switch | mine)
        return inputs["thruster_v"], inputs["fin_deg"]

    def thrust(self, p: dict[str, float], volts: np.ndarray | None = None) -> np.ndarray:
        """The thruster block's thrust (N) per tick for the replayed voltage (cached), or
        for ``volts`` (a member's own series, not cached)."""
        keys = self.thruster_params
        params = {**self.thruster.params,
                  **{k: p[f"thruster.{k}"] for k in keys if f"thruster.{k}" in p}}
        if volts is not None and volts is not self.volts:
            return thrust_series(volts, params, self.spec.dt_s)
        key = tuple(round(float(params[k]), 9) for k in keys)
        hit = self._thrust_cache.get(key)
        if hit is not None:
            return hit
        out = thrust_series(self.volts, params, self.spec.dt_s)
        if len(self._thrust_cache) > 256:
            self._thrust_cache.clear()
        self._thrust_cache[key] = out
        return out

    def start_of(self, member: dict[str, float]) -> dict[str, float]:
        """The plant's start (its parameter -> value: heading, position, velocity through
        the water) that a member's initial conditions give, as :meth:`run_members`
        starts it."""
        fitted = WaterCurrent(member.get("vehicle.current_n", 0.0),
                              member.get("vehicle.current_e", 0.0))
        water = WaterCurrent.of_plant(self.plant.params) + fitted
        bias = np.array([member.get("compass.bias_deg", self.compass_bias)])
        return {f"{self.plant.name}.{k}": float(v[0])
                for k, v in self._start([member], bias, water).items()}

    def _start(self, members: list[dict[str, float]], bias: np.ndarray, water: WaterCurrent
               ) -> dict[str, np.ndarray]:
        psi0 = (np.array([self.psi0 + m.get("vehicle.psi0_deg", 0.0)
                          for m in members]) - bias) % 360.0
        # The plant starts at a velocity through the water: over ground less the current.
        ug = np.array([self.ground_u0 + m.get("vehicle.ground_u0", 0.0) for m in members])
        vg = np.array([self.ground_v0 + m.get("vehicle.ground_v0", 0.0) for m in members])
        u0, v0 = water.through_water(ug, vg, np.radians(psi0))
        return {"psi0_deg": psi0, "u0_mps": np.asarray(u0, dtype=float),
                "v0_mps": np.asarray(v0, dtype=float),
                "x0_m": np.array([self.x0 + m.get("vehicle.x0_m", 0.0) for m in members]),
                "y0_m": np.array([self.y0 + m.get("vehicle.y0_m", 0.0) for m in members])}

    def tick_inputs(self, volts: np.ndarray, fin_deg: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Other measured inputs (V, deg per sample of the run) as this replay feeds its
        own to the plant: per tick, in its input mode, with its switch points."""
        other = replace(self.run, thruster_v=volts, fin_deg=fin_deg)
        v, f = replay_inputs(other, self.t_tick, self.inputs)
        inputs = stepped_inputs(other, self.t_tick, {"thruster_v": v, "fin_deg": f},
                                self.switch)
        return inputs["thruster_v"], inputs["fin_deg"]

    def run_members(self, members: list[dict[str, float]], until_s: float | None = None,
                    inputs: list[tuple[np.ndarray, np.ndarray]] | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Simulate ``members`` together; with ``until_s`` only that much of the run
        (samples after it are NaN); with ``inputs``, each member driven by its own
        (V, deg per tick, as :meth:`tick_inputs` gives them) instead of the run's.
        Heading (deg), x and y (m), each ``(members, samples)``. At most
        :data:`MAX_BATCH` members are simulated at once (the same results, in a bounded
        memory: a batch keeps every tick of every member)."""
        parts = [self._run_batch(members[i:i + MAX_BATCH], until_s,
                                 None if inputs is None else inputs[i:i + MAX_BATCH])
                 for i in range(0, len(members), MAX_BATCH)]
        if len(parts) == 1:
            return parts[0]
        return tuple(np.concatenate(ch, axis=0) for ch in zip(*parts, strict=True))

    def _run_batch(self, members: list[dict[str, float]], until_s: float | None,
                   inputs: list[tuple[np.ndarray, np.ndarray]] | None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`run_members` for one batch."""
        b = len(members)
        n = self.n if until_s is None else min(self.n, int(math.ceil(
            until_s * self.spec.rate_hz)) + 2)
        offs = np.array([m.get("fin.offset", 0.0) for m in members])
        if inputs is not None or any(k in self._by_target for m in members for k in m):
            own = inputs if inputs is not None else [self._inputs_of(m) for m in members]
            thrust = np.stack([self.thrust(m, volts) for m, (volts, _) in
                               zip(members, own, strict=True)], axis=1)
            fin = np.radians(np.stack([f for _, f in own], axis=1) + offs[None, :])
        else:
            thrust = np.stack([self.thrust(m) for m in members], axis=1)
            fin = np.radians(self.fin_deg[:, None] + offs[None, :])
        veh = self.plant.name
        bias = np.array([m.get("compass.bias_deg", self.compass_bias) for m in members])
        vp: dict[str, np.ndarray] = {}

        def per_member(name: str, values) -> None:
            # The model's own value for every member stays a scalar: the plant
            # then leaves a term that is off out of its equations.
            arr = np.asarray(values, dtype=float)
            if not np.all(arr == self.plant.params[name]):
                vp[f"{veh}.{name}"] = arr

        for name in self.vehicle_params:
            per_member(name, [m.get(f"vehicle.{name}", self.plant.params[name])
                              for m in members])
        fitted = WaterCurrent(np.array([m.get("vehicle.current_n", 0.0) for m in members]),
                              np.array([m.get("vehicle.current_e", 0.0) for m in members]))
        water = WaterCurrent.of_plant(self.plant.params) + fitted  # over the model's own
        if np.any(fitted.north_mps != 0.0) or np.any(fitted.east_mps != 0.0):
            vp |= water.plant_params(veh)
        start = self._start(members, bias, water)
        if not (np.any(start["u0_mps"] != 0.0) or np.any(start["v0_mps"] != 0.0)):
            del start["u0_mps"], start["v0_mps"]
        vp |= {f"{veh}.{k}": v for k, v in start.items()}
        wanted = [self.plant.outputs[k] for k in ("psi_rad", "x_m", "y_m")]
        eng = Engine(self.spec, batch=b, batch_params=vp,
                     drive={self.thrust_sig: (self.t_tick, thrust),
                            self.fin_sig: (self.t_tick, fin)}, keep=wanted)
        rec = np.full((3, self.n, b), np.nan)  # ticks past n (a shorter replay) stay NaN
        rec[:, :n] = eng.record(wanted, n)
        # Sample at the run's times (linear between ticks).
        pos = self.t * self.spec.rate_hz
        i0 = np.clip(np.floor(pos).astype(int), 0, self.n - 2)
        w = (pos - i0)[:, None]
        at = rec[:, i0] * (1 - w) + rec[:, i0 + 1] * w      # (3, samples, b)
        head = np.degrees(at[0]).T + bias[:, None]
        return head, at[1].T, at[2].T


def thrust_series(volts: np.ndarray, p: dict, dt_s: float) -> np.ndarray:
    """The ``thruster`` block's output (N) at every tick for the voltages ``volts`` (V),
    computed on the whole series at once: the same limits, delay line, dead band,
    saturation and first-order lag, tick for tick (tests hold it to the block)."""
    from scipy.signal import lfilter

    from auvrig.shared.blocks.dsp import lag_coefficient

    def static(v):
        v = np.clip(v, p["v_min"], p["v_max"])
        if p["deadband_v"] > 0.0:
            v = np.sign(v) * np.maximum(np.abs(v) - p["deadband_v"], 0.0)
        return np.clip(p["f_T"] * v, -p["max_thrust_n"], p["max_thrust_n"])

    d, tc = p["delay_s"], p["time_constant_s"]
    if d == 0.0 and tc == 0.0:
        return static(volts)
    # A delay shorter than a tick still delays by one (the block's delay line).
    n = int(round(max(d, dt_s) / dt_s)) if d > 0.0 else 0
    delayed = np.concatenate([np.zeros(n), volts[:volts.size - n]]) if n else volts
    a = lag_coefficient(tc, dt_s)
    if a == 0.0:  # out[k] = static(v[k - n])
        return static(delayed)
    # out[0] = 0, out[k] = a out[k-1] + (1 - a) static(v[k-1-n])
    return lfilter([0.0, 1.0 - a], [1.0, -a], static(delayed))


def noise_levels(run: MeasuredRun) -> tuple[float, float | None]:
    """Heading (deg) and position (m; ``None`` if not measured) noise from the
    measured signals' second differences (a smooth trajectory has almost none),
    floored."""
    def level(x):
        d2 = np.diff(x, 2)
        return float(np.median(np.abs(d2 - np.median(d2))) * 1.4826 / math.sqrt(6))
    h = np.degrees(np.unwrap(np.radians(run.outputs["heading_deg"])))
    if not run.has_position:
        return max(level(h), 0.05), None
    ok = run.position_valid
    return max(level(h), 0.05), max(level(run.outputs["x_m"][ok]), level(run.outputs["y_m"][ok]),
                                    0.005)


