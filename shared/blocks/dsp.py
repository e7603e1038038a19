"""Small discrete-time pieces that several blocks share (delay, lag, derivative, PID).

They work on floats or numpy arrays alike, take the tick period ``dt_s`` at
construction, and are stepped by their owning block exactly once per tick.
"""

from __future__ import annotations

import math
from collections import deque


class DelayLine:
    """Pure delay of ``round(delay_s / dt_s)`` ticks; ``initial`` fills the line."""

    def __init__(self, delay_s: float, dt_s: float, initial):
        self.n = int(round(delay_s / dt_s))
        self.buf = deque([initial] * self.n)

    def push(self, x):
        """Insert this tick's input, return the input of ``n`` ticks ago."""
        if self.n == 0:
            return x
        self.buf.append(x)
        return self.buf.popleft()

    def head(self):
        """The value the next ``push`` returns: the input of ``n - 1`` ticks ago (n > 0)."""
        return self.buf[0]


def lag_coefficient(time_constant_s: float, dt_s: float) -> float:
    """Exact zero-order-hold pole of a first-order lag: ``exp(-dt / tau)`` (0 if tau is 0)."""
    return 0.0 if time_constant_s <= 0.0 else math.exp(-dt_s / time_constant_s)


class FilteredDerivative:
    """Derivative with a first-order filter, backward difference (Tustin-free, always stable).

    ``y_k = a y_{k-1} + (1 - a) (x_k - x_{k-1}) / dt`` with ``a = tf / (tf + dt)``.
    The first sample gives 0 rather than a spike.
    """

    def __init__(self, filter_s: float, dt_s: float):
        self.a = filter_s / (filter_s + dt_s)
        self.dt = dt_s
        self.prev = None
        self.y = 0.0

    def peek(self, x):
        """Derivative estimate at this tick for input ``x`` (does not advance)."""
        if self.prev is None:
            return self.y * 0.0 + x * 0.0
        return self.a * self.y + (1.0 - self.a) * (x - self.prev) / self.dt

    def advance(self, x, y):
        """Advance with ``x`` whose estimate ``y = peek(x)`` the caller already has."""
        self.y = y
        self.prev = x


class PidCore:
    """PID with filtered derivative, output limits and anti-windup.

    ``u = kp e + I + D`` where ``I`` integrates ``ki e`` (forward Euler) and
    ``D`` is the filtered derivative of ``kd e`` (or of ``-kd y`` with
    derivative on measurement). Anti-windup ``clamp`` stops integrating while
    the output is saturated and the error would push it further;
    ``backcalc`` feeds ``kaw (u_sat - u)`` back into the integrator.
    ``output`` and ``update`` are called once per tick, in that order.
    """

    def __init__(self, ops, dt_s: float, gains: dict):
        self.ops = ops
        self.dt = dt_s
        self.integral = 0.0
        self.deriv = FilteredDerivative(gains["tf_s"], dt_s)
        self.set_gains(gains)
        self._pending = None

    def set_gains(self, g: dict):
        self.kp, self.ki, self.kd = g["kp"], g["ki"], g["kd"]
        self.lo, self.hi = g["out_min"], g["out_max"]
        self.mode = g["antiwindup"]
        self.kaw = g["kaw"]
        self.on_measurement = g["derivative_on"] == "measurement"
        self.deriv.a = g["tf_s"] / (g["tf_s"] + self.dt)

    def output(self, error, measurement):
        ops = self.ops
        d_in = -measurement if self.on_measurement else error
        rate = self.deriv.peek(d_in)
        u_raw = self.kp * error + self.integral + self.kd * rate
        u = ops.clip(u_raw, self.lo, self.hi)
        self._pending = (error, d_in, rate, u_raw, u)
        return u

    def update(self):
        error, d_in, rate, u_raw, u = self._pending
        self.deriv.advance(d_in, rate)
        step = self.ki * error * self.dt
        if self.mode == "clamp":
            pushing_out = ((u_raw > self.hi) & (error > 0)) | ((u_raw < self.lo) & (error < 0))
            self.integral = self.integral + self.ops.where(pushing_out, 0.0, step)
        elif self.mode == "backcalc":
            self.integral = self.integral + step + self.kaw * (u - u_raw) * self.dt
        else:
            self.integral = self.integral + step


def pid_params(P, units_in: str, units_out: str, kp=1.0, ki=0.0, kd=0.0, tf_s=0.02,
               out_min=-10.0, out_max=10.0):
    """The parameter schema of a PID (shared by every block built on :class:`PidCore`)."""
    gain_u = f"{units_out}/{units_in}" if units_in and units_out else ""
    return (
        P("kp", kp, gain_u, "proportional gain", min=-1e6, max=1e6),
        P("ki", ki, f"{gain_u}/s" if gain_u else "1/s", "integral gain", min=-1e6, max=1e6),
        P("kd", kd, f"{gain_u} s" if gain_u else "s", "derivative gain", min=-1e6, max=1e6),
        P("tf_s", tf_s, "s", "derivative filter time constant", min=0.0, max=100.0),
        P("out_min", out_min, units_out, "lower output limit", min=-1e6, max=1e6),
        P("out_max", out_max, units_out, "upper output limit", min=-1e6, max=1e6),
        P("antiwindup", "clamp", "", "anti-windup: clamp, backcalc or none",
          choices=("clamp", "backcalc", "none")),
        P("kaw", 1.0, "1/s", "back-calculation gain (antiwindup = backcalc)", min=0.0, max=1e6),
        P("derivative_on", "measurement", "", "differentiate the error or the measurement",
          choices=("error", "measurement")),
    )


def check_limits(p: dict, lo: str = "out_min", hi: str = "out_max") -> None:
    from ..errors import ParamError

    if p[lo] > p[hi]:
        raise ParamError(f"parameter '{lo}' ({p[lo]:g}) is above '{hi}' ({p[hi]:g})")
