"""Actuators: thruster, propeller speed, fin servo, power amplifier."""

from __future__ import annotations

import math

import numpy as np

from ..params import P
from .base import Block, Port
from .dsp import DelayLine, check_limits, lag_coefficient

_DEG = math.pi / 180.0


class Thruster(Block):
    """Steady-state thrust of the paper's eq. 7a, ``tau_x = f_T V``, and its imperfections.

    The voltage is limited to ``[v_min, v_max]``, delayed by ``delay_s``, passed
    through a dead band of half-width ``deadband_v``, scaled by ``f_T``, limited
    to ``+-max_thrust_n`` and lagged by a first-order ``time_constant_s``. With
    the defaults it is exactly eq. 7a.
    """

    type_name = "thruster"
    kind = "actuator"
    summary = "thrust = f_T * V (eq. 7a) with limits, dead band, delay, lag, saturation"
    inputs = (Port("voltage_v", "V", "thruster voltage"),)
    outputs = (Port("thrust_n", "N", "surge thrust"),)
    params = (
        P("f_T", 4.03, "N/V", "thrust per volt (eq. 7a)", min=0.0, max=1000.0),
        P("v_min", -12.0, "V", "lowest voltage the thruster takes", min=-1000.0, max=1000.0),
        P("v_max", 12.0, "V", "highest voltage the thruster takes", min=-1000.0, max=1000.0),
        P("deadband_v", 0.0, "V", "half-width of the dead band around 0 V", min=0.0, max=100.0),
        P("max_thrust_n", 1000.0, "N", "thrust saturation magnitude", min=0.0, min_open=True,
          max=1e6),
        P("delay_s", 0.0, "s", "pure delay of the voltage", tunable=False, min=0.0, max=60.0),
        P("time_constant_s", 0.0, "s", "first-order lag of the thrust", tunable=False,
          min=0.0, max=60.0),
    )

    @classmethod
    def is_feedthrough(cls, p):
        # In a batch, if it is for any vehicle (its output then needs this tick's input).
        return bool(np.any((np.asarray(p["delay_s"]) == 0.0)
                           & (np.asarray(p["time_constant_s"]) == 0.0)))

    @classmethod
    def check_params(cls, p):
        check_limits(p, "v_min", "v_max")

    def configure(self):
        tc = self.p["time_constant_s"]
        self.a = lag_coefficient(tc, self.dt) if not isinstance(tc, np.ndarray) else \
            np.where(tc > 0.0, np.exp(-self.dt / np.maximum(tc, 1e-300)), 0.0)

    def reset(self):
        d, tc = self.p["delay_s"], self.p["time_constant_s"]
        self.lagged = self.full(0.0)
        # One delay and lag for every vehicle: a delay line; else each vehicle its own
        # (a Monte-Carlo draw of them stays one batch).
        self._per_vehicle = isinstance(d, np.ndarray) or isinstance(tc, np.ndarray)
        if self._per_vehicle:
            b = self.ctx.batch
            d = np.broadcast_to(np.asarray(d, dtype=float), (b,))
            # A delay shorter than a tick still delays by one, as the delay line does.
            self.n_ticks = np.where(d > 0.0, np.rint(np.maximum(d, self.dt) / self.dt),
                                    0).astype(int)
            self.hist = np.zeros((int(self.n_ticks.max()) + 1, b))
            self.cols = np.arange(b)
            self.k = 0
            return
        # A delay shorter than a tick still delays by one, so output() never reads u.
        self.delay = DelayLine(max(d, self.dt) if d > 0.0 else 0.0, self.dt, self.full(0.0))
        self._lag_mode = not self.is_feedthrough(self.p)

    def _static(self, v):
        ops, p = self.ops, self.p
        v = ops.clip(v, p["v_min"], p["v_max"])
        db = p["deadband_v"]
        v = ops.sign(v) * ops.maximum(abs(v) - db, 0.0) if ops.any(db > 0.0) else v
        return ops.clip(p["f_T"] * v, -p["max_thrust_n"], p["max_thrust_n"])

    def _delayed(self, now):
        """Per vehicle: its input ``n_ticks`` ago (this tick's for no delay)."""
        past = self.hist[(self.k - self.n_ticks) % len(self.hist), self.cols]
        return np.where(self.n_ticks == 0, now, past)

    def output(self, t_s, u):
        if self._per_vehicle:
            return (np.where(self.a == 0.0, self._static(self._delayed(u[0])), self.lagged),)
        if self._lag_mode:
            if self.a == 0.0:
                return (self._static(self.delay.head()) if self.delay.n else self.lagged,)
            return (self.lagged,)
        return (self._static(u[0]),)

    def update(self, t_s, u):
        if self._per_vehicle:
            v = self._delayed(u[0])
            self.hist[self.k % len(self.hist)] = u[0]
            self.k += 1
            self.lagged = np.where(self.a > 0.0,
                                   self.a * self.lagged + (1.0 - self.a) * self._static(v),
                                   self.lagged)
            return
        if not self._lag_mode:
            return
        v = self.delay.push(u[0])
        if self.a == 0.0:
            return
        self.lagged = self.a * self.lagged + (1.0 - self.a) * self._static(v)


class Propeller(Block):
    """Propeller speed as the paper's first-order-plus-dead-time model (section 4).

    ``Omega(s) / V(s) = K exp(-T_d s) / (tau s + 1)`` with the paper's
    ``K = 0.028``, ``T_d = 1 s``, ``tau = 0.01 s``. Discretised exactly under a
    zero-order hold; the output is the lag's state, so it is not feedthrough.
    """

    type_name = "propeller"
    kind = "actuator"
    summary = "propeller speed, first order plus dead time (paper section 4)"
    feedthrough = False
    inputs = (Port("voltage_v", "V", "thruster voltage"),)
    outputs = (Port("speed_rps", "rev/s", "propeller shaft speed"),)
    states = outputs
    params = (
        P("gain_rps_per_v", 0.028, "rev/s/V", "steady-state speed per volt (paper: 0.028)",
          min=0.0, max=1000.0),
        P("delay_s", 1.0, "s", "dead time", tunable=False, min=0.0, max=60.0, per_vehicle=False),
        P("time_constant_s", 0.01, "s", "time constant", min=0.0, max=60.0, per_vehicle=False),
    )

    def configure(self):
        self.a = lag_coefficient(self.p["time_constant_s"], self.dt)

    def reset(self):
        self.delay = DelayLine(self.p["delay_s"], self.dt, self.full(0.0))
        self.speed = self.full(0.0)

    def output(self, t_s, u):
        return (self.speed,)

    def update(self, t_s, u):
        v = self.delay.push(u[0])
        self.speed = self.a * self.speed + (1.0 - self.a) * self.p["gain_rps_per_v"] * v


class FinServo(Block):
    """Fin (control-surface) servo of the paper's eq. 13: ``tau_m phidd + phid = K_m V``.

    Linear, so it is discretised exactly under a zero-order hold (stable at any
    tick rate). A mechanical stop holds ``|phi| <= limit_deg`` and stops the
    motion into the stop. The paper gives no ``K_m``; the project assumes
    2 rad/s per volt (a 10 V amplifier then turns the fin at most ~1150 deg/s).
    """

    type_name = "fin_servo"
    kind = "actuator"
    summary = "fin servo, tau_m phi'' + phi' = K_m V (eq. 13), exact discretisation, stops"
    feedthrough = False
    inputs = (Port("voltage_v", "V", "servo motor voltage"),)
    outputs = (
        Port("angle_rad", "rad", "fin angle phi"),
        Port("rate_radps", "rad/s", "fin angular rate"),
    )
    states = outputs
    params = (
        P("tau_m_s", 0.01, "s", "motor time constant (paper: 0.01 s)", min=0.0, min_open=True,
          max=10.0),
        P("K_m", 2.0, "rad/s/V", "motor gain (not in the paper; assumed)", min=0.0,
          min_open=True, max=1000.0),
        P("limit_deg", 35.0, "deg", "mechanical stop", min=0.0, min_open=True, max=90.0),
        P("angle0_deg", 0.0, "deg", "initial angle", tunable=False, min=-90.0, max=90.0),
    )

    def configure(self):
        a = np.exp(-self.dt / np.asarray(self.p["tau_m_s"], float))  # an array when batched
        self.a = float(a) if a.ndim == 0 else a
        self.limit = self.p["limit_deg"] * _DEG

    def reset(self):
        self.phi = self.full(self.p["angle0_deg"] * _DEG)
        self.w = self.full(0.0)

    def output(self, t_s, u):
        return (self.phi, self.w)

    def update(self, t_s, u):
        ops, tau, a = self.ops, self.p["tau_m_s"], self.a
        w_ss = self.p["K_m"] * u[0]
        phi = self.phi + w_ss * self.dt + (self.w - w_ss) * tau * (1.0 - a)
        w = w_ss + (self.w - w_ss) * a
        at_stop = abs(phi) >= self.limit
        self.phi = ops.clip(phi, -self.limit, self.limit)
        self.w = ops.where(at_stop & (w * phi > 0) if ops.batch else (at_stop and w * phi > 0),
                           0.0, w)


class Amplifier(Block):
    """Power amplifier: ``y = clip(gain u + offset, v_min, v_max)``."""

    type_name = "amplifier"
    kind = "actuator"
    summary = "power amplifier gain, offset and output limits"
    inputs = (Port("input_v", "V", "command voltage"),)
    outputs = (Port("output_v", "V", "amplified voltage"),)
    params = (
        P("gain", 1.0, "V/V", "voltage gain", min=-1000.0, max=1000.0),
        P("offset_v", 0.0, "V", "output offset", min=-1000.0, max=1000.0),
        P("v_min", -10.0, "V", "lower output limit", min=-1000.0, max=1000.0),
        P("v_max", 10.0, "V", "upper output limit", min=-1000.0, max=1000.0),
    )

    @classmethod
    def check_params(cls, p):
        check_limits(p, "v_min", "v_max")

    def output(self, t_s, u):
        p = self.p
        return (self.ops.clip(p["gain"] * u[0] + p["offset_v"], p["v_min"], p["v_max"]),)


class DcMotor(Block):
    """Brushed DC motor with a propeller load, the paper's eqs. 3-4.

        L_m dI/dt = V - R_m I - K_e Omega                    (4)
        J_m dOmega/dt = K_m I - b Omega - K_Q |Omega| Omega    (3, with the load Q)

    ``Omega`` in rad/s, ``I`` in A. With ``L_m = 0`` the current follows the
    voltage at once (``I = (V - K_e Omega) / R_m``), which is eq. 3 as the paper
    writes it. RK4 with ``substeps`` per tick (the electrical time constant
    ``L_m / R_m`` is short). The paper gives none of these constants; the
    defaults are those of a small 12 V brushed motor with a 0.18 m propeller.
    """

    type_name = "dc_motor"
    kind = "actuator"
    summary = "brushed DC motor with propeller load (paper eqs. 3-4), RK4"
    feedthrough = False
    inputs = (Port("voltage_v", "V", "armature voltage"),)
    outputs = (Port("speed_rps", "rev/s", "shaft speed"),
               Port("current_a", "A", "armature current"))
    states = (Port("speed_radps", "rad/s"), Port("current_a", "A"))
    params = (
        P("R_m", 2.0, "ohm", "armature resistance", min=0.0, min_open=True, max=1e4),
        # Zero or not picks the equation (3 or 4): one value per batch.
        P("L_m", 0.0, "H", "armature inductance (0: eq. 3, current follows at once)",
          min=0.0, max=10.0, per_vehicle=False),
        P("K_m", 0.05, "N m/A", "torque constant", min=0.0, min_open=True, max=100.0),
        P("K_e", 0.05, "V s/rad", "back-emf constant", min=0.0, min_open=True, max=100.0),
        P("J_m", 2e-4, "kg m^2", "rotor and propeller inertia", min=0.0, min_open=True,
          max=100.0),
        P("b", 1e-5, "N m s/rad", "viscous friction", min=0.0, max=100.0),
        P("K_Q", 2e-6, "N m s^2/rad^2", "propeller torque coefficient, Q = K_Q |W| W",
          min=0.0, max=100.0),
        P("substeps", 10, "", "RK4 steps per tick", tunable=False, min=1, max=10000),
    )

    def reset(self):
        self.w = self.full(0.0)
        self.i = self.full(0.0)

    def output(self, t_s, u):
        return (self.w * (1.0 / (2.0 * math.pi)), self.i)

    def _deriv(self, w, i, v):
        p = self.p
        if p["L_m"] > 0.0:
            di = (v - p["R_m"] * i - p["K_e"] * w) / p["L_m"]
        else:
            i = (v - p["K_e"] * w) / p["R_m"]
            di = 0.0 * i
        dw = (p["K_m"] * i - p["b"] * w - p["K_Q"] * abs(w) * w) / p["J_m"]
        return dw, di, i

    def update(self, t_s, u):
        v = u[0]
        n = int(self.p["substeps"])
        h = self.dt / n
        w, i = self.w, self.i
        for _ in range(n):
            k1w, k1i, _ = self._deriv(w, i, v)
            k2w, k2i, _ = self._deriv(w + 0.5 * h * k1w, i + 0.5 * h * k1i, v)
            k3w, k3i, _ = self._deriv(w + 0.5 * h * k2w, i + 0.5 * h * k2i, v)
            k4w, k4i, _ = self._deriv(w + h * k3w, i + h * k3i, v)
            w = w + h / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w)
            i = i + h / 6.0 * (k1i + 2 * k2i + 2 * k3i + k4i)
        if self.p["L_m"] == 0.0:
            i = (v - self.p["K_e"] * w) / self.p["R_m"]
        self.w, self.i = w, i
