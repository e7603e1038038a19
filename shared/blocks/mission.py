"""Mission logic: the paper's obstacle avoidance (section 7)."""

from __future__ import annotations

import math

from ..params import P
from .base import Block, Port
from .ops import wrap_deg_180, wrap_deg_360

_DEG = math.pi / 180.0

CRUISE, BRAKE, TURN, HOLD = 0.0, 1.0, 2.0, 3.0


class ObstacleAvoidance(Block):
    """Cruise; when the range ahead falls to ``detect_range_m``, turn by 90 deg, then hold.

    Phases (output ``phase``):

    - 0 cruise: fin at ``cruise_fin_deg``.
    - 1 brake (only when ``brake_max_s > 0``): ``brake`` is 1 (the model
      switches the thruster to a braking voltage) until the range stops
      closing (its rate rises above ``-brake_release_mps``) or ``brake_max_s``
      has passed; fin at ``cruise_fin_deg``.
    - 2 turn: fin at ``turn_fin_deg`` (positive turns to positive yaw rate)
      until the measured heading has changed by ``turn_angle_deg``.
    - 3 hold: the fin returns toward 0 under a proportional-derivative hold of
      the new heading (the paper's "rotates clockwise to its original position
      till the vehicle registers the 90 degrees heading"), limited to
      ``+-|turn_fin_deg|``; a new obstacle starts the sequence again.

    With the defaults this is the paper's logic exactly: no braking, fin to
    +10 deg at 2 m until the heading has turned 90 deg. The braking phase
    exists because the reference vehicle of docs/model.md skids (its sway damping is
    barely above its surge damping), so without it the momentum carries it far
    past a wall seen at 2 m. ``speed_cmd_rps`` is the propeller speed the
    mission asks for: ``cruise_speed_rps`` while cruising, ``turn_speed_rps``
    from the braking on.
    """

    type_name = "obstacle_avoidance"
    kind = "logic"
    summary = "paper section 7: cruise, turn at the wall (fin +10 deg) by 90 deg, hold"
    inputs = (Port("range_m", "m", "range ahead (altimeter)"),
              Port("heading_deg", "deg", "measured heading"))
    outputs = (Port("fin_cmd_rad", "rad", "fin angle command"),
               Port("speed_cmd_rps", "rev/s", "propeller speed command"),
               Port("brake", "", "1 while braking"),
               Port("phase", "", "0 cruise, 1 brake, 2 turn, 3 hold"),
               Port("target_heading_deg", "deg", "heading the turn aims for, 0-360"))
    states = (Port("phase"), Port("start_heading_deg"), Port("phase_start_s", "s"))
    params = (
        P("detect_range_m", 2.0, "m", "range that triggers the turn", min=0.0, max=1000.0),
        P("turn_fin_deg", 10.0, "deg", "fin angle during the turn", min=-45.0, max=45.0,
          per_vehicle=False),
        P("turn_angle_deg", 90.0, "deg", "heading change of the turn", min=1.0, max=180.0),
        P("cruise_fin_deg", 0.0, "deg", "fin angle while cruising", min=-45.0, max=45.0),
        P("cruise_speed_rps", 0.27, "rev/s", "propeller speed while cruising", min=-100.0,
          max=100.0),
        P("turn_speed_rps", 0.27, "rev/s", "propeller speed from the braking on",
          min=-100.0, max=100.0),
        P("brake_max_s", 0.0, "s", "longest braking (0: no braking phase)", min=0.0,
          max=60.0, per_vehicle=False),
        P("brake_release_mps", 0.05, "m/s", "braking ends when the range closes slower",
          min=0.0, max=10.0),
        P("hold_kp", 0.5, "deg/deg", "heading-hold fin degrees per degree of error", min=0.0,
          max=100.0),
        P("hold_kd", 0.3, "deg s/deg", "heading-hold damping on the heading rate", min=0.0,
          max=100.0),
        P("rate_filter_s", 0.5, "s", "filter of the heading and range rate estimates",
          min=0.0, max=100.0),
    )

    def configure(self):
        p = self.p
        self.a = p["rate_filter_s"] / (p["rate_filter_s"] + self.dt)
        self.sign = 1.0 if p["turn_fin_deg"] >= 0 else -1.0
        self.limit = abs(p["turn_fin_deg"])
        self.after_seen = BRAKE if p["brake_max_s"] > 0.0 else TURN

    def reset(self):
        f = self.full
        self.phase = f(CRUISE)
        self.start = f(0.0)
        self.since = f(0.0)
        self.prev = None
        self.hdg_rate = f(0.0)
        self.rng_rate = f(0.0)
        self._next = None

    def output(self, t_s, u):
        # One implementation for one vehicle or a batch: each transition is
        # computed only when some vehicle makes it (``ops.any``), which also keeps
        # the single-vehicle tick cheap.
        ops, p, a = self.ops, self.p, self.a
        rng, hdg = u
        if self.prev is None:
            hdg_rate, rng_rate = self.hdg_rate, self.rng_rate
        else:
            prev_rng, prev_hdg = self.prev
            hdg_rate = a * self.hdg_rate + (1 - a) * wrap_deg_180(ops, hdg - prev_hdg) / self.dt
            rng_rate = a * self.rng_rate + (1 - a) * (rng - prev_rng) / self.dt
        phase, start, since = self.phase, self.start, self.since
        # cruise or hold -> brake (or straight to turn when braking is off)
        seen = ((phase == CRUISE) | (phase == HOLD)) & (rng <= p["detect_range_m"])
        if ops.any(seen):
            phase = ops.where(seen, self.after_seen, phase)
            since = ops.where(seen, t_s, since)
            start = ops.where(seen, hdg, start)
        # brake -> turn once the range stops closing (or after brake_max_s)
        braking = phase == BRAKE
        if ops.any(braking):
            released = braking & ((rng_rate > -p["brake_release_mps"]) & (t_s - since > 0.3)
                                  | (t_s - since >= p["brake_max_s"]))
            phase = ops.where(released, TURN, phase)
            start = ops.where(released, hdg, start)
        turning = phase == TURN
        if ops.any(turning):
            done = turning & (self.sign * wrap_deg_180(ops, hdg - start)
                              >= p["turn_angle_deg"] - 1e-9)
            phase = ops.where(done, HOLD, phase)
            turning = phase == TURN
        target = start + self.sign * p["turn_angle_deg"]
        fin_deg = ops.where(turning, p["turn_fin_deg"], p["cruise_fin_deg"])
        holding = phase == HOLD
        if ops.any(holding):
            err = wrap_deg_180(ops, target - hdg)
            hold_fin = ops.clip(p["hold_kp"] * err - p["hold_kd"] * hdg_rate,
                                -self.limit, self.limit)
            fin_deg = ops.where(holding, hold_fin, fin_deg)
        speed = ops.where(phase == CRUISE, p["cruise_speed_rps"], p["turn_speed_rps"])
        brake = ops.where(phase == BRAKE, 1.0, 0.0)
        self._next = (phase, start, since, (rng, hdg), hdg_rate, rng_rate)
        return (fin_deg * _DEG, speed, brake, phase, wrap_deg_360(ops, target))

    def update(self, t_s, u):
        (self.phase, self.start, self.since, self.prev, self.hdg_rate,
         self.rng_rate) = self._next
