"""Controllers: PID, the paper's sliding-mode and an LQR fin controller, heading autopilot."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import scipy.linalg

from ..errors import ParamError
from ..params import P
from .base import Block, Port
from .dsp import FilteredDerivative, PidCore, check_limits, pid_params
from .ops import wrap_deg_180

_DEG = math.pi / 180.0


class Pid(Block):
    """PID: ``e = setpoint - measurement``, ``u = kp e + ki int(e) + kd de/dt``.

    Filtered derivative (time constant ``tf_s``), output limits and anti-windup
    as in :class:`auvrig.shared.blocks.dsp.PidCore`.
    """

    type_name = "pid"
    kind = "controller"
    summary = "PID with filtered derivative, output limits, anti-windup"
    inputs = (Port("setpoint", "", "reference"), Port("measurement", "", "measured value"))
    outputs = (Port("u", "", "control output"),)
    states = (Port("integral", "", "integrator"),)
    params = pid_params(P, "", "")

    @classmethod
    def check_params(cls, p):
        check_limits(p)

    def configure(self):
        if hasattr(self, "core"):
            self.core.set_gains(self.p)

    def reset(self):
        self.core = PidCore(self.ops, self.dt, self.p)

    def output(self, t_s, u):
        return (self.core.output(u[0] - u[1], u[1]),)

    def update(self, t_s, u):
        self.core.update()


_SERVO_DESIGN = (
    P("K_m", 2.0, "rad/s/V", "servo gain the controller was designed with", min=0.0,
      min_open=True, max=1000.0),
    P("tau_m_s", 0.01, "s", "servo time constant the controller was designed with",
      min=0.0, min_open=True, max=10.0),
    P("rate_filter_s", 0.01, "s", "filter of the rate estimates", min=0.0, max=10.0),
    P("v_min", -10.0, "V", "lower voltage limit", min=-1000.0, max=1000.0),
    P("v_max", 10.0, "V", "upper voltage limit", min=-1000.0, max=1000.0),
)


class _FinController(Block):
    """What the fin-angle controllers share: ports, the servo they were designed for, limits."""

    kind = "controller"
    inputs = (Port("angle_cmd_rad", "rad", "desired fin angle"),
              Port("angle_rad", "rad", "measured fin angle"))
    outputs = (Port("voltage_v", "V", "servo voltage"),)

    @classmethod
    def check_params(cls, p):
        check_limits(p, "v_min", "v_max")


class SlidingModeFin(_FinController):
    """The paper's sliding-mode fin-angle controller (section 6, eqs. 10-16).

    Tracking error ``e = phi - phi_d``, sliding variable ``s = de/dt + lambda e``
    (eq. 10), virtual reference rate ``phi_r' = phi_d' - lambda e`` (eq. 12). The
    control law is eq. 16 with the chattering removed by a ``sat`` boundary
    layer of width ``boundary`` (rad/s), plus, when ``equivalent_control`` is on,
    the model-based term ``phi_r' / K_m`` that eq. 13 calls for (for the servo
    ``tau_m phi'' + phi' = K_m V`` it cancels the known part of ``tau_m s'``):

        V = phi_r'/K_m - (1/K_m) (K_d s + K sat(s / boundary))

    ``K_m`` and ``tau_m`` here are the *design* values, which may differ from the
    servo's true ones. Rates come from filtered derivatives of the measured
    angle and of the command. The defaults (eq. 16 alone, lambda 6 1/s) track a
    10 deg step without overshoot, also with +-10 % error in K_m and tau_m.
    """

    type_name = "smc_fin"
    kind = "controller"
    summary = "sliding-mode fin-angle controller (paper eqs. 10-16, sat boundary layer)"
    params = (
        P("lambda_per_s", 6.0, "1/s", "sliding-surface bandwidth lambda", min=0.0,
          min_open=True, max=1000.0),
        P("K_d", 0.5, "", "linear gain on s", min=0.0, max=1000.0),
        P("K", 2.0, "rad/s", "switching gain", min=0.0, max=1000.0),
        P("boundary", 0.5, "rad/s", "boundary-layer width of sat(s / boundary)", min=0.0,
          min_open=True, max=1000.0),
        P("equivalent_control", False, "", "add the model-based term phi_r'/K_m (eq. 13)"),
        *_SERVO_DESIGN,
    )

    def reset(self):
        self.rate = FilteredDerivative(self.p["rate_filter_s"], self.dt)
        self.cmd_rate = FilteredDerivative(self.p["rate_filter_s"], self.dt)

    def configure(self):
        p = self.p
        self.lam, self.inv_bl, self.inv_km = p["lambda_per_s"], 1.0 / p["boundary"], 1.0 / p["K_m"]

    def output(self, t_s, u):
        p, ops = self.p, self.ops
        phi_d, phi = u
        e = phi - phi_d
        rate, cmd_rate = self.rate.peek(phi), self.cmd_rate.peek(phi_d)
        s = rate - cmd_rate + self.lam * e
        sat = ops.clip(s * self.inv_bl, -1.0, 1.0)
        v = -(p["K_d"] * s + p["K"] * sat) * self.inv_km
        if p["equivalent_control"]:
            v = v + (cmd_rate - self.lam * e) * self.inv_km
        self._rates = (rate, cmd_rate)
        return (ops.clip(v, p["v_min"], p["v_max"]),)

    def update(self, t_s, u):
        rate, cmd_rate = self._rates
        self.cmd_rate.advance(u[0], cmd_rate)
        self.rate.advance(u[1], rate)


def fin_servo_lqr_gain(K_m: float, tau_m_s: float, q_angle: float, q_rate: float, r: float):
    """LQR gain ``K`` (1x2) for the fin servo, state ``[phi - phi_d, phi']``, input V.

    Servo ``tau_m phi'' + phi' = K_m V`` gives ``A = [[0, 1], [0, -1/tau_m]]``,
    ``B = [[0], [K_m / tau_m]]``; ``K = R^-1 B^T P`` with ``P`` from
    :func:`scipy.linalg.solve_continuous_are`. Returns ``(K, P)``.
    """
    A = np.array([[0.0, 1.0], [0.0, -1.0 / tau_m_s]])
    B = np.array([[0.0], [K_m / tau_m_s]])
    Q = np.diag([q_angle, q_rate])
    R = np.array([[r]])
    Pm = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return (np.linalg.solve(R, B.T @ Pm)), Pm


class LqrFin(_FinController):
    """LQR fin-angle controller: ``V = -K [phi - phi_d, phi']`` (gain from the Riccati equation).

    The gain is computed from the design ``K_m``, ``tau_m_s`` and the weights
    ``Q = diag(q_angle, q_rate)``, ``R = r`` whenever they change.
    """

    type_name = "lqr_fin"
    kind = "controller"
    summary = "LQR fin-angle controller, gain from scipy.linalg.solve_continuous_are"
    params = (
        P("q_angle", 100.0, "1/rad^2", "weight on the angle error", min=0.0, max=1e9,
          per_vehicle=False),
        P("q_rate", 0.01, "s^2/rad^2", "weight on the rate", min=0.0, max=1e9, per_vehicle=False),
        P("r", 1.0, "1/V^2", "weight on the voltage", min=0.0, min_open=True, max=1e9,
          per_vehicle=False),
        # One Riccati solution per design: the design is one for a whole batch.
        *(replace(p, per_vehicle=False) if p.name in ("K_m", "tau_m_s") else p
          for p in _SERVO_DESIGN),
    )

    @classmethod
    def check_params(cls, p):
        super().check_params(p)
        if p["q_angle"] <= 0.0:
            raise ParamError("parameter 'q_angle' must be above 0 for the LQR to track")

    def configure(self):
        p = self.p
        K, _ = fin_servo_lqr_gain(p["K_m"], p["tau_m_s"], p["q_angle"], p["q_rate"], p["r"])
        self.k_angle, self.k_rate = float(K[0, 0]), float(K[0, 1])

    def reset(self):
        self.rate = FilteredDerivative(self.p["rate_filter_s"], self.dt)

    def output(self, t_s, u):
        p = self.p
        self._rate = self.rate.peek(u[1])
        v = -(self.k_angle * (u[1] - u[0]) + self.k_rate * self._rate)
        return (self.ops.clip(v, p["v_min"], p["v_max"]),)

    def update(self, t_s, u):
        self.rate.advance(u[1], self._rate)


class HeadingAutopilot(Block):
    """Heading autopilot: PID on the wrapped heading error, fin angle out.

    ``e = wrap180(heading_cmd - heading)`` in degrees; the output is the fin
    angle command in radians, limited to ``+-fin_limit_deg``. A positive fin
    turns the vehicle to positive yaw rate (heading increases).
    """

    type_name = "heading_autopilot"
    kind = "controller"
    summary = "heading autopilot: PID on the wrapped heading error, fin angle command"
    inputs = (Port("heading_cmd_deg", "deg", "desired heading"),
              Port("heading_deg", "deg", "measured heading"))
    outputs = (Port("fin_cmd_rad", "rad", "fin angle command"),)
    params = (
        P("kp", 0.5, "deg/deg", "fin degrees per degree of heading error", min=0.0, max=100.0),
        P("ki", 0.0, "deg/(deg s)", "integral gain", min=0.0, max=100.0),
        P("kd", 1.0, "deg s/deg", "derivative gain (on the measured heading)", min=0.0,
          max=100.0),
        P("tf_s", 0.3, "s", "derivative filter", min=0.0, max=100.0),
        P("fin_limit_deg", 15.0, "deg", "fin command limit", min=0.0, min_open=True,
          max=90.0),
    )

    def _gains(self):
        p = self.p
        return {"kp": p["kp"], "ki": p["ki"], "kd": p["kd"], "tf_s": p["tf_s"],
                "out_min": -p["fin_limit_deg"], "out_max": p["fin_limit_deg"],
                "antiwindup": "clamp", "kaw": 0.0, "derivative_on": "measurement"}

    def configure(self):
        if hasattr(self, "core"):
            self.core.set_gains(self._gains())

    def reset(self):
        self.core = PidCore(self.ops, self.dt, self._gains())

    def output(self, t_s, u):
        ops = self.ops
        err = wrap_deg_180(ops, u[0] - u[1])
        # Differentiate a continuous heading, not one that jumps at 0/360.
        prev = self.core.deriv.prev
        meas = u[1] if prev is None else -prev + wrap_deg_180(ops, u[1] + prev)
        return (self.core.output(err, meas) * _DEG,)

    def update(self, t_s, u):
        self.core.update()
