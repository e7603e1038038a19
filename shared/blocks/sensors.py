"""Sensors: compass, forward-looking altimeter in a rectangular pool, encoder, generic sensor.

A sensor samples its input at its own update rate (``rate_hz``, at most the
tick rate) and holds the reading in between, adds Gaussian noise and
quantises to its resolution, as the real device does. Readings at tick ``k``
come from the input at tick ``k`` when a sample is due (no added delay).
Noise comes from the block's own seeded generator, so runs are reproducible.
"""

from __future__ import annotations

import math

from ..params import P
from .base import Block, Port
from .ops import wrap_deg_360

_RAD2DEG = 180.0 / math.pi


class _Sampled(Block):
    """Shared sample-and-hold timing: a sample is due every ``1 / rate_hz`` seconds."""

    kind = "sensor"

    def configure(self):
        # A device at least as fast as the tick samples every tick: no timing to keep.
        self.every_tick = self.p["rate_hz"] * self.dt >= 1.0 - 1e-9

    def reset(self):
        self.next_sample_s = 0.0
        self.held = None

    def due(self, t_s) -> bool:
        """Whether a sample is taken at ``t_s``; called once per tick from output()."""
        slack = 0.1 * self.dt  # absorbs floating-point drift of t_s
        if t_s + slack < self.next_sample_s:
            return False
        period = 1.0 / self.p["rate_hz"]
        self.next_sample_s += period
        if self.next_sample_s <= t_s + slack:  # device faster than the tick: every tick
            self.next_sample_s = t_s + period
        return True

    def quantise(self, x, resolution):
        if resolution <= 0.0:
            return x
        return self.ops.round(x / resolution) * resolution

    def output(self, t_s, u):
        if self.every_tick:
            return self.measure(u)
        if self.due(t_s):
            self.held = self.measure(u)
        return self.held

    def measure(self, u) -> tuple:
        raise NotImplementedError


def _rate_param(default):
    return P("rate_hz", default, "Hz", "update rate of the device", min=0.0, min_open=True,
             max=100000.0, per_vehicle=False)


class Compass(_Sampled):
    """Magnetic compass: heading in degrees 0-360, noisy, quantised, at its own rate.

    ``heading = wrap360(round((deg(psi) + bias + noise) / res) * res)``.
    """

    type_name = "compass"
    summary = "compass heading 0-360 deg, bias, noise, quantisation, own update rate"
    inputs = (Port("psi_rad", "rad", "true heading"),)
    outputs = (Port("heading_deg", "deg", "measured heading, 0-360"),)
    params = (
        _rate_param(20.0),
        P("resolution_deg", 0.1, "deg", "output resolution", min=0.0, max=45.0, per_vehicle=False),
        P("noise_deg", 0.2, "deg", "standard deviation of the noise", min=0.0, max=45.0,
          per_vehicle=False),
        P("bias_deg", 0.0, "deg", "constant reading error", min=-180.0, max=180.0),
    )

    def measure(self, u):
        p = self.p
        deg = u[0] * _RAD2DEG + p["bias_deg"]
        if p["noise_deg"] > 0.0:
            deg = deg + self.noise(p["noise_deg"])
        return (wrap_deg_360(self.ops, self.quantise(deg, p["resolution_deg"])),)


class Altimeter(_Sampled):
    """Forward-looking altimeter (the paper's PA200 looks ahead) in a rectangular pool.

    The range is the distance along the body x axis from the vehicle's centre
    to the first pool wall, minus ``mount_offset_m`` (the transducer sits
    ahead of the centre), clipped to ``[min_range_m, max_range_m]``; beyond
    ``max_range_m`` the device reports ``max_range_m``. Pool walls are the
    lines ``x = x_min, x_max`` and ``y = y_min, y_max`` (earth frame, m).
    ``obstacle`` is the device's detect line (the paper's TTL signal): 1 from
    the moment the range falls to ``detect_m``, 0 again only above ``release_m``.
    """

    type_name = "altimeter"
    summary = "forward range to the walls of a rectangular pool, noise, quantisation"
    inputs = (
        Port("x_m", "m", "north position"),
        Port("y_m", "m", "east position"),
        Port("psi_rad", "rad", "heading"),
    )
    outputs = (Port("range_m", "m", "measured range ahead"),
               Port("obstacle", "", "detect line: 1 near an obstacle, with hysteresis"))
    params = (
        _rate_param(10.0),
        P("detect_m", 2.0, "m", "detect line on at or below this range", min=0.0,
          max=1000.0),
        P("release_m", 2.5, "m", "detect line off above this range", min=0.0, max=1000.0),
        P("x_min_m", -5.0, "m", "south wall", min=-1e4, max=1e4),
        P("x_max_m", 25.0, "m", "north wall", min=-1e4, max=1e4),
        P("y_min_m", -10.0, "m", "west wall", min=-1e4, max=1e4),
        P("y_max_m", 10.0, "m", "east wall", min=-1e4, max=1e4),
        P("mount_offset_m", 0.3, "m", "transducer ahead of the centre", min=0.0, max=10.0),
        P("min_range_m", 0.1, "m", "shortest range reported", min=0.0, max=1000.0),
        P("max_range_m", 30.0, "m", "longest range reported", min=0.0, min_open=True,
          max=1000.0),
        P("resolution_m", 0.01, "m", "output resolution", min=0.0, max=10.0, per_vehicle=False),
        P("noise_m", 0.01, "m", "standard deviation of the noise", min=0.0, max=10.0,
          per_vehicle=False),
    )

    @classmethod
    def check_params(cls, p):
        from ..errors import ParamError

        if p["x_min_m"] >= p["x_max_m"] or p["y_min_m"] >= p["y_max_m"]:
            raise ParamError("pool walls must satisfy x_min_m < x_max_m and y_min_m < y_max_m")
        if p["release_m"] < p["detect_m"]:
            raise ParamError("release_m must be >= detect_m")

    def reset(self):
        super().reset()
        self.line = self.full(0.0)

    def measure(self, u):
        rng = ray_to_walls(self.ops, u[0], u[1], u[2], self.p)
        p = self.p
        rng = rng - p["mount_offset_m"]
        if p["noise_m"] > 0.0:
            rng = rng + self.noise(p["noise_m"])
        rng = self.ops.clip(self.quantise(rng, p["resolution_m"]), p["min_range_m"],
                            p["max_range_m"])
        ops = self.ops
        self.line = ops.where(rng <= p["detect_m"], 1.0,
                              ops.where(rng > p["release_m"], 0.0, self.line))
        return (rng, self.line)


def ray_to_walls(ops, x, y, psi, p):
    """Distance (m) from (x, y) along heading ``psi`` to the first wall of the pool ``p``."""
    c, s = ops.cos(psi), ops.sin(psi)
    eps = 1e-12
    far = 1e9

    def along(pos, direction, lo, hi):
        safe = ops.where(abs(direction) > eps, direction, 1.0)
        toward = ops.where(direction > 0, (hi - pos) / safe, (lo - pos) / safe)
        return ops.where(abs(direction) > eps, ops.maximum(toward, 0.0), far)

    return ops.minimum(along(x, c, p["x_min_m"], p["x_max_m"]),
                       along(y, s, p["y_min_m"], p["y_max_m"]))


class Encoder(Block):
    """Quadrature encoder on a shaft: counts of ``cpr`` per revolution (paper: 24).

    The shaft angle integrates the input speed; the count is its floor in
    counts (what a counter channel reads). Not feedthrough.
    """

    type_name = "encoder"
    kind = "sensor"
    summary = "quadrature encoder counts (24 CPR) from shaft speed"
    feedthrough = False
    inputs = (Port("speed_rps", "rev/s", "shaft speed"),)
    outputs = (Port("counts", "counts", "accumulated count"),)
    states = (Port("revolutions", "rev", "shaft angle"),)
    params = (P("cpr", 24, "counts/rev", "counts per revolution", min=1, max=1_000_000),)

    def reset(self):
        self.rev = self.full(0.0)

    def output(self, t_s, u):
        return (self.ops.floor(self.rev * self.p["cpr"] + 1e-9),)

    def update(self, t_s, u):
        self.rev = self.rev + u[0] * self.dt


class Sensor(_Sampled):
    """Generic measurement of any signal: ``round((scale x + bias + noise) / res) * res``."""

    type_name = "sensor"
    summary = "generic sensor: scale, bias, noise, quantisation, own update rate"
    inputs = (Port("value", "", "true value"),)
    outputs = (Port("measured", "", "measured value"),)
    params = (
        _rate_param(1000.0),
        P("scale", 1.0, "", "scale factor", min=-1e6, max=1e6),
        P("bias", 0.0, "", "additive bias", min=-1e6, max=1e6),
        P("noise", 0.0, "", "standard deviation of the noise", min=0.0, max=1e6,
          per_vehicle=False),
        P("resolution", 0.0, "", "quantisation step (0: none)", min=0.0, max=1e6,
          per_vehicle=False),
    )

    def measure(self, u):
        p = self.p
        x = p["scale"] * u[0] + p["bias"]
        if p["noise"] > 0.0:
            x = x + self.noise(p["noise"])
        return (self.quantise(x, p["resolution"]),)


class Health(Block):
    """Whether a sensor is fresh: ``ok`` is 1 while ``signal`` is fresh, 0 while stale.

    Offline there is nothing to go stale, so it is always 1; on a target the
    driver layer sets it from the channel of ``signal`` (older than the
    channel's timeout, or flagged invalid: 0). This is how a model sees the
    staleness of its sensors.
    """

    type_name = "health"
    kind = "sensor"
    summary = "1 while a sensor channel is fresh, 0 while stale (set by the drivers)"
    outputs = (Port("ok", "", "1 fresh, 0 stale"),)
    params = (P("signal", "heading_deg", "", "the sensor signal it reports on",
                tunable=False),)

    def output(self, t_s, u):
        return (self.full(1.0),)
