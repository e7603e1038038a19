"""The effect library of ``auvrig sysid discover``: what a model may be missing.

Each :class:`Effect` names a physical effect and its parameters, each with the
model parameter it sets (``<role>.<param>``: role ``thruster``, ``vehicle``,
``compass`` or ``fin``), bounds a small vehicle could plausibly show, a start
value, the value at which the effect is absent and the smallest departure that
means anything physically. :data:`NUISANCE` are the unknown initial
conditions fitted beside every candidate. :func:`model_values` turns fitted
effects into the model parameters that add them.

A water current is one thing throughout: :class:`WaterCurrent`, north and east
components (m/s). The fit works in them (smooth, unlike a direction), the
replay adds them to the model's own current, and only the plant's parameters
(``current_mps``, ``current_dir_deg``) and the report's speed and direction
are derived from them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.model import ModelSpec


@dataclass(frozen=True)
class EffectParam:
    """One parameter of an effect: its name, the model parameter it sets, bounds, units."""

    name: str
    target: str           # "<role>.<param>": role thruster / vehicle / compass / fin
    lo: float
    hi: float
    start: float
    units: str
    step: float = 0.0     # finite-difference step (default 1e-3 of the range)
    smooth: bool = True   # False: the fit's cost is a staircase in it (a delay in ticks);
                          # it is found by grid search and held while the rest is fitted
    neutral: float = 0.0  # the value at which the effect is absent
    least: float = 0.0    # the smallest departure from neutral that means anything
                          # physically (a sensor's resolution); below it, no effect
    # A time the log's own sampling hides: below one sample interval of the run it
    # cannot be told from when, within a sample, a logged command really changed (a
    # command logged at the sample after it changed is half a sample "late").
    sample_resolved: bool = False


@dataclass(frozen=True)
class Effect:
    """One effect of the library, all of it: adding an entry to :data:`EFFECTS` is all a
    new effect needs, if its parameters are ones the replay varies (:func:`role_params`:
    a plant or thruster block parameter, the fin's offset, the compass's bias)."""

    name: str
    doc: str
    params: tuple[EffectParam, ...]
    #: what a run must show to decide it (facts of :class:`.excitation.Excitation`)
    needs: tuple[str, ...] = ("thrust_on",)
    #: its fit starts from several points of the coarse search, not its best only (a
    #: weak current's cost has a minimum for more than one direction)
    multistart: bool = False
    #: a two-component effect (a current's north and east): its coarse search is a
    #: ring of 8 directions at each of these magnitudes, not a scale of its start
    ring: tuple[float, ...] = ()


# The library. Bounds are what a small vehicle could plausibly show.
EFFECTS: dict[str, Effect] = {e.name: e for e in (
    Effect("current", "water current; the dynamics see the velocity relative to the water",
           (EffectParam("north_mps", "vehicle.current_n", -0.5, 0.5, 0.0, "m/s", least=0.01),
            EffectParam("east_mps", "vehicle.current_e", -0.5, 0.5, 0.0, "m/s", least=0.01)),
           needs=("positions",), multistart=True,
           # 0.05 and 0.15 m/s bracket the currents a small vehicle meets (the tests
           # draw 0.04-0.3): Levenberg-Marquardt climbs from the nearer one
           ring=(0.05, 0.15)),
    Effect("linear_damping", "linear damping beside the quadratic terms",
           (EffectParam("X_u", "vehicle.X_u", 0.0, 20.0, 0.5, "N s/m", least=0.1),
            EffectParam("Y_v", "vehicle.Y_v", 0.0, 60.0, 1.0, "N s/m", least=0.3),
            EffectParam("N_r", "vehicle.N_r", 0.0, 5.0, 0.05, "N m s", least=0.02)),
           needs=("thrust_on", "speeds")),
    Effect("thruster_deadband", "thruster dead band around 0 V",
           (EffectParam("deadband_v", "thruster.deadband_v", 0.0, 2.0, 0.05, "V", least=0.02),),
           needs=("thrust_on", "thrust_levels")),
    Effect("thrust_delay", "pure delay of the thrust",
           (EffectParam("delay_s", "thruster.delay_s", 0.0, 3.0, 0.2, "s", smooth=False,
                        least=0.03, sample_resolved=True),)),
    Effect("thrust_lag", "first-order lag of the thrust",
           (EffectParam("time_constant_s", "thruster.time_constant_s", 0.0, 5.0, 0.2, "s",
                        step=0.02, least=0.03, sample_resolved=True),)),
    Effect("thrust_saturation", "thrust limited to +-max_thrust_n",
           (EffectParam("max_thrust_n", "thruster.max_thrust_n", 0.1, 20.0, 4.0, "N",
                        neutral=math.inf),),
           needs=("thrust_on", "thrust_levels")),
    Effect("heading_bias", "the compass reads true heading plus a bias",
           (EffectParam("bias_deg", "compass.bias_deg", -30.0, 30.0, 0.0, "deg", least=0.2),),
           needs=("positions", "thrust_on")),
    Effect("fin_offset", "the true fin angle is the measured one plus an offset",
           (EffectParam("offset_deg", "fin.offset", -10.0, 10.0, 0.0, "deg", least=0.1),)),
    Effect("thrust_yaw_moment", "a yaw moment growing with thrust (thrust line off the "
           "centre line); on a heading-only run it looks like a fin offset",
           (EffectParam("arm_m", "vehicle.yaw_arm_m", -0.05, 0.05, 0.0, "m", least=0.001),)),
    Effect("munk_moment", "the Munk moment of docs/model.md, scaled",
           # least: a hundredth of the moment is 0.007 N m at 0.5 m/s and 0.05 m/s of
           # sway on docs/model.md's vehicle ((a22 - a11) = 28 kg), the moment of the
           # thrust yaw moment's least arm (1 mm) at 5 N; 0.035 left 800x the noise
           (EffectParam("scale", "vehicle.munk_moment", 0.0, 1.5, 0.5, "", least=0.01),),
           needs=("thrust_on", "fin_moves")),
)}
#: an effect's targets that the replay adds as a water current, not as plant parameters
CURRENT_TARGETS = ("vehicle.current_n", "vehicle.current_e")


def role_params(role: str) -> tuple[str, ...]:
    """The parameters of the block playing ``role`` (``vehicle``: the plant, varied per
    member of a batch; ``thruster``: the thrust series' block) that the library's
    effects set; a current's components aside (:data:`CURRENT_TARGETS`)."""
    return tuple(dict.fromkeys(p.target.split(".", 1)[1] for e in EFFECTS.values()
                               for p in e.params if p.target.split(".")[0] == role
                               and p.target not in CURRENT_TARGETS))


# The start of a measured run, fitted beside every candidate as offsets from what
# the run's first samples say (:class:`.replay.Replay`): heading, position, and the
# velocity over ground in body axes (surge, sway). A run need not start at rest, and
# one held still over ground in a current is moving through the water.
NUISANCE = (EffectParam("psi0_deg", "vehicle.psi0_deg", -8.0, 8.0, 0.0, "deg"),
            EffectParam("x0_m", "vehicle.x0_m", -1.0, 1.0, 0.0, "m"),
            EffectParam("y0_m", "vehicle.y0_m", -1.0, 1.0, 0.0, "m"),
            EffectParam("ground_u0_mps", "vehicle.ground_u0", -0.5, 0.5, 0.0, "m/s"),
            EffectParam("ground_v0_mps", "vehicle.ground_v0", -0.5, 0.5, 0.0, "m/s"))
#: the nuisance parameters whose change moves a still-water track rigidly (shifts it,
#: or turns it about its start): their Jacobian columns are exact (Fitter.ic_columns)
RIGID_NUISANCE = NUISANCE[:3]




@dataclass(frozen=True)
class WaterCurrent:
    """A water current as north and east components (m/s; floats or arrays, one per
    vehicle of a batch)."""

    north_mps: Any = 0.0
    east_mps: Any = 0.0

    @classmethod
    def of_plant(cls, params: Mapping[str, Any]) -> WaterCurrent:
        """The current an ``auv3dof`` block's parameters describe."""
        speed, beta = params["current_mps"], np.radians(params["current_dir_deg"])
        return cls(speed * np.cos(beta), speed * np.sin(beta))

    @classmethod
    def of_targets(cls, values: Mapping[str, Any]) -> WaterCurrent:
        """The current effect's fitted components (``vehicle.current_n``/``_e``)."""
        return cls(values.get("vehicle.current_n", 0.0), values.get("vehicle.current_e", 0.0))

    def __add__(self, other: WaterCurrent) -> WaterCurrent:
        return WaterCurrent(self.north_mps + other.north_mps, self.east_mps + other.east_mps)

    @property
    def speed_mps(self):
        return np.hypot(self.north_mps, self.east_mps)

    @property
    def direction_deg(self):
        """Where it flows toward, from north, clockwise, 0-360."""
        return np.degrees(np.arctan2(self.east_mps, self.north_mps)) % 360.0

    def through_water(self, ground_u, ground_v, psi_rad):
        """A velocity over ground in body axes (surge, sway; m/s) at heading ``psi_rad``
        less this current: the velocity through the water the plant starts with."""
        c, s = np.cos(psi_rad), np.sin(psi_rad)
        return (ground_u - (self.north_mps * c + self.east_mps * s),
                ground_v - (-self.north_mps * s + self.east_mps * c))

    def plant_params(self, plant: str) -> dict[str, Any]:
        """The plant's parameters for this current (direction in -180..180)."""
        d = (self.direction_deg + 180.0) % 360.0 - 180.0
        return {f"{plant}.current_mps": self.speed_mps, f"{plant}.current_dir_deg": d}


def model_values(spec: ModelSpec, effects: list[dict[str, Any]],
                 roles: Mapping[str, str]) -> dict[str, Any]:
    """The model parameter values that add ``effects`` (fitted) to ``spec``; ``roles``
    names the blocks that play ``vehicle``, ``thruster`` and ``fin``
    (:attr:`Replay.roles`). A current adds to the model's own, as in the replay."""
    vals: dict[str, Any] = {}
    compass = next((b.name for b in spec.blocks if b.type == "compass"), None)
    for e in effects:
        for p in e["detail"]:
            if e["name"] == "current":
                continue
            role, pname = p["target"].split(".")
            if role == "compass":
                if compass is None:
                    raise AuvrigError("heading_bias needs a compass block in the model")
                vals[f"{compass}.{pname}"] = p["value"]
            else:
                vals[f"{roles[role]}.{pname}"] = p["value"]
        if e["name"] == "current":
            plant = roles["vehicle"]
            fitted = WaterCurrent.of_targets({p["target"]: p["value"]
                                              for p in e["components"]})
            total = WaterCurrent.of_plant(spec.block(plant).params) + fitted
            vals |= {k: float(v) for k, v in total.plant_params(plant).items()}
    return vals


