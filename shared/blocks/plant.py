"""The reference vehicle: 3-DOF horizontal-plane AUV of docs/model.md.

State ``[u, v, r, x, y, psi]``: body velocities relative to the water (m/s,
m/s, rad/s) and the pose over ground (m, m, rad; x north, y east, psi from
north, clockwise positive). Inputs: surge thrust ``tau_x`` (N) and fin angle
``phi`` (rad). Forces: ``tau_y = tau_x sin(phi)``, ``tau_n = (L/2) tau_x sin(phi)
+ l_t tau_x``, where ``l_t`` (``yaw_arm_m``, default 0 as in docs/model.md) is the
arm of a yaw moment that grows with thrust: a thrust line off the centre line.

    (m + a11) udot  = tau_x + (m + a22) v r - X_uu |u| u - X_u u
    (m + a22) vdot  = tau_y - (m + a11) u r - Y_vv |v| v - Y_v v
    (I_z + a66) rdot = tau_n + k_munk (a11 - a22) u v - N_rr |r| r - N_r r
    xdot = u cos(psi) - v sin(psi) + V_c cos(beta_c)
    ydot = u sin(psi) + v cos(psi) + V_c sin(beta_c)
    psidot = r

with ``a11 = -X_udot``, ``a22 = -Y_vdot``, ``a66 = -N_rdot`` (Fossen 2011,
sign convention of docs/model.md). The water current (speed ``V_c``, flowing toward
``beta_c``) is constant and irrotational, so writing the dynamics in the
relative velocity is exact (Fossen 2011, Property 8.1). The Munk moment
``(a11 - a22) u v`` is the added-mass part of the yaw Coriolis term; with
``munk_moment = 1`` the Coriolis terms do no work, with 0 (the ``paper``
preset, like Fossen's REMUS 100) it is left out.

Integration: classical fixed-step RK4 over each tick, ``substeps`` steps per
tick, inputs held. The same code runs on floats or numpy arrays (batches).
"""

from __future__ import annotations

import math
import sys

import numpy as np

from ..params import P
from .base import Block, Port

_DEG = math.pi / 180.0


class Auv3Dof(Block):
    type_name = "auv3dof"
    kind = "plant"
    summary = "3-DOF horizontal-plane AUV (docs/model.md), RK4, linear damping, Munk, current"
    feedthrough = False
    inputs = (
        Port("thrust_n", "N", "surge thrust tau_x"),
        Port("fin_rad", "rad", "control-surface angle phi (positive turns to positive r)"),
    )
    outputs = (
        Port("x_m", "m", "north position over ground"),
        Port("y_m", "m", "east position over ground"),
        Port("psi_rad", "rad", "heading, unwrapped"),
        Port("u_mps", "m/s", "surge speed relative to the water"),
        Port("v_mps", "m/s", "sway speed relative to the water"),
        Port("r_radps", "rad/s", "yaw rate"),
    )
    states = outputs
    params = (
        P("m", 14.0, "kg", "vehicle mass", min=0.0, min_open=True, max=1e5),
        P("I_z", 0.093, "kg m^2", "yaw moment of inertia", min=0.0, min_open=True,
          max=1e5),
        P("X_udot", -1.4, "kg", "surge added mass (Fossen sign: negative)", min=-1e5,
          max=0.0),
        P("Y_vdot", -29.4, "kg", "sway added mass (negative)", min=-1e5, max=0.0),
        P("N_rdot", -0.1, "kg m^2", "yaw added inertia (negative)", min=-1e5, max=0.0),
        P("X_uu", 0.75, "N s^2/m^2", "quadratic surge damping magnitude", min=0.0,
          max=1e5),
        P("Y_vv", 1.05, "N s^2/m^2", "quadratic sway damping magnitude", min=0.0,
          max=1e5),
        P("N_rr", 1.04, "N m s^2", "quadratic yaw damping magnitude", min=0.0, max=1e5),
        P("X_u", 0.0, "N s/m", "linear surge damping magnitude", min=0.0, max=1e5),
        P("Y_v", 0.0, "N s/m", "linear sway damping magnitude", min=0.0, max=1e5),
        P("N_r", 0.0, "N m s", "linear yaw damping magnitude", min=0.0, max=1e5),
        P("L", 0.60, "m", "length; the fin acts at L/2", min=0.0, min_open=True,
          max=100.0),
        P("yaw_arm_m", 0.0, "m", "arm of a thrust-proportional yaw moment (thrust line off "
          "the centre line; positive turns to positive r)", min=-1.0, max=1.0),
        P("munk_moment", 0.0, "", "scale of the Munk moment (0 off, 1 full)", min=0.0, max=2.0),
        P("current_mps", 0.0, "m/s", "water current speed over ground", min=0.0, max=5.0),
        P("current_dir_deg", 0.0, "deg", "direction the current flows toward (earth frame)",
          min=-360.0, max=360.0),
        P("x0_m", 0.0, "m", "initial north position", tunable=False, min=-1e4, max=1e4),
        P("y0_m", 0.0, "m", "initial east position", tunable=False, min=-1e4, max=1e4),
        P("psi0_deg", 0.0, "deg", "initial heading", tunable=False, min=-360.0, max=360.0),
        P("u0_mps", 0.0, "m/s", "initial surge speed (relative to the water)", tunable=False,
          min=-5.0, max=5.0),
        P("v0_mps", 0.0, "m/s", "initial sway speed", tunable=False, min=-5.0, max=5.0),
        P("r0_radps", 0.0, "rad/s", "initial yaw rate", tunable=False, min=-5.0, max=5.0),
        P("substeps", 1, "", "RK4 steps per tick", tunable=False, min=1, max=1000),
    )

    def configure(self):
        p = self.p
        a11, a22, a66 = -p["X_udot"], -p["Y_vdot"], -p["N_rdot"]
        self.m11 = p["m"] + a11
        self.m22 = p["m"] + a22
        self.m66 = p["I_z"] + a66
        self.h = self.dt / p["substeps"]
        self.n_sub = int(p["substeps"])
        self.coef = coefficients(p)
        if self.ops.batch:  # one row per coefficient, one column per vehicle
            self.coef_rows = self._rows(self.coef)

    def reset(self):
        p = self.p
        s0 = (p["u0_mps"], p["v0_mps"], p["r0_radps"], p["x0_m"], p["y0_m"],
              p["psi0_deg"] * _DEG)
        if self.ops.batch:  # the state as one (6, batch) array, rows u v r x y psi
            self.s = self._rows(s0)
        else:
            self.s = tuple(float(v) for v in s0)

    def output(self, t_s, u):
        s = self.s
        return (s[3], s[4], s[5], s[0], s[1], s[2])

    def update(self, t_s, u):
        if self.ops.batch and (self.ctx.batch >= COMPILED_FROM or _compiled_loaded()):
            # A new array each tick: outputs handed out before stay what they were.
            s_out = np.empty_like(self.s)
            _kernel().advance(self.s, s_out, self._column(u[0]), self._column(u[1]),
                              self.coef_rows, self.h, self.n_sub, _NO_TRACK, False)
            self.s = s_out
        elif self.ops.batch:  # a few vehicles: the same function, vehicle by vehicle
            tau, phi = self._column(u[0])[0], self._column(u[1])[0]
            rows = [rk4_tick(*self.s[:, j], tau[j], math.sin(phi[j]), self.h, self.n_sub,
                             *self.coef_rows[:, j]) for j in range(self.ctx.batch)]
            self.s = np.array(rows).T.copy()
        else:
            self.s = rk4_tick(*self.s, u[0], math.sin(u[1]), self.h, self.n_sub, *self.coef)

    def trajectory(self, inputs: list[np.ndarray]) -> np.ndarray:
        """Run ``n`` ticks open loop in one call (compiled): ``inputs`` are the thrust (N)
        and fin angle (rad) at every tick, each ``(n, batch)`` (``(n,)`` unbatched).
        Returns the outputs at every tick before its update, ``(6, n, batch)`` in the
        order of :attr:`outputs` (``(6, n)`` unbatched), and leaves the state after
        the last tick: what ``n`` calls of :meth:`output` and :meth:`update` give.
        Called by the engine's open-loop :meth:`~auvrig.shared.model.Engine.record`."""
        b = self.ctx.batch if self.ops.batch else 1
        tau, phi = (np.ascontiguousarray(np.broadcast_to(
            np.asarray(x, dtype=float).reshape(len(x), -1), (len(x), b))) for x in inputs)
        n = tau.shape[0]
        s_in = self.s if self.ops.batch else np.array(self.s).reshape(6, 1)
        coef = self.coef_rows if self.ops.batch else np.array(self.coef).reshape(-1, 1)
        s_out, track = np.empty_like(s_in), np.empty((6, n, b))
        _kernel().advance(s_in, s_out, tau, phi, coef, self.h, self.n_sub, track, True)
        if self.ops.batch:
            self.s = s_out
            return track
        self.s = tuple(float(v) for v in s_out[:, 0])
        return track[:, :, 0]

    def _column(self, x) -> np.ndarray:
        """An input as a (1, batch) float array (a signal may be one float for all)."""
        if type(x) is np.ndarray and x.shape == (self.ctx.batch,) and x.dtype == np.float64:
            return x.reshape(1, self.ctx.batch)
        return self._rows([x])

    def _rows(self, values) -> np.ndarray:
        """``values`` (floats, or arrays of one per vehicle) as a contiguous
        ``(len(values), batch)`` float array."""
        b = self.ctx.batch
        return np.ascontiguousarray(np.stack([np.broadcast_to(np.asarray(v, dtype=float), (b,))
                                              for v in values]))

    def kinetic_energy_j(self):
        """Kinetic energy of vehicle plus added mass, relative to the water (J)."""
        u, v, r = self.s[0], self.s[1], self.s[2]
        return 0.5 * (self.m11 * u * u + self.m22 * v * v + self.m66 * r * r)


_NO_TRACK = np.empty((6, 0, 0))
#: a batch of fewer vehicles steps in Python until the compiled loops are loaded
#: (loading them costs about 0.3 s, more than a small campaign's whole run)
COMPILED_FROM = 16


def _compiled_loaded() -> bool:
    return f"{__package__}.plant_kernel" in sys.modules


def _kernel():
    """The compiled loops over ticks and vehicles (:mod:`.plant_kernel`), imported on
    the first batch or open-loop run only: the target's scalar loop never needs them."""
    from . import plant_kernel

    return plant_kernel


def coefficients(p) -> tuple:
    """The right-hand side's constants from the block's parameters, in the order
    :func:`rk4_tick` takes them (each a float, or an array of one per vehicle):
    inverse masses folded in, so a tick scales the forces once."""
    a11, a22, a66 = -p["X_udot"], -p["Y_vdot"], -p["N_rdot"]
    i11, i22, i66 = 1.0 / (p["m"] + a11), 1.0 / (p["m"] + a22), 1.0 / (p["I_z"] + a66)
    beta = np.radians(p["current_dir_deg"])
    cos_b, sin_b = np.cos(beta), np.sin(beta)
    coef = (i11, i22, i66,
            (p["m"] + a22) * i11, (p["m"] + a11) * i22,           # Coriolis
            p["X_uu"] * i11, p["Y_vv"] * i22, p["N_rr"] * i66,    # quadratic damping
            p["X_u"] * i11, p["Y_v"] * i22, p["N_r"] * i66,       # linear damping
            p["munk_moment"] * (a11 - a22) * i66,                # Munk moment
            0.5 * p["L"], p["yaw_arm_m"],
            p["current_mps"] * cos_b, p["current_mps"] * sin_b)  # current, north and east
    if any(isinstance(c, np.ndarray) and c.ndim for c in coef):
        return coef
    return tuple(float(c) for c in coef)  # Python floats: the scalar loop's fast type


def rk4_tick(u, v, r, x, y, psi, tau_x, sin_phi, h, n_sub, i11, i22, i66, cu, cv,
             du_, dv_, dr_, lu, lv, lr, mk, half_L, arm, cx, cy, rates=None):
    """One tick of classical RK4 on docs/model.md's equations, on floats: ``n_sub``
    steps of ``h`` seconds with the inputs (thrust ``tau_x`` N, ``sin(phi)``) held.
    Returns the new ``(u, v, r, x, y, psi)``. The constants are
    :func:`coefficients`'. This one function is the plant's maths: the scalar loop
    calls it as Python, batches and open-loop runs as compiled code
    (:mod:`.plant_kernel`, which passes ``rates``: :func:`_rates` compiled).
    ``psidot = r`` is used directly."""
    if rates is None:
        rates = _rates
    hh, h6 = 0.5 * h, h / 6.0
    tau_y = tau_x * sin_phi
    k = (tau_x * i11, tau_y * i22, (half_L * tau_y + arm * tau_x) * i66,
         cu, cv, du_, dv_, dr_, lu, lv, lr, mk, cx, cy)
    for _ in range(n_sub):
        du1, dv1, dr1, dx1, dy1 = rates(u, v, r, psi, k)
        u2, v2, r2, p2 = u + hh * du1, v + hh * dv1, r + hh * dr1, psi + hh * r
        du2, dv2, dr2, dx2, dy2 = rates(u2, v2, r2, p2, k)
        u3, v3, r3, p3 = u + hh * du2, v + hh * dv2, r + hh * dr2, psi + hh * r2
        du3, dv3, dr3, dx3, dy3 = rates(u3, v3, r3, p3, k)
        u4, v4, r4, p4 = u + h * du3, v + h * dv3, r + h * dr3, psi + h * r3
        du4, dv4, dr4, dx4, dy4 = rates(u4, v4, r4, p4, k)
        x = x + h6 * (dx1 + 2.0 * (dx2 + dx3) + dx4)
        y = y + h6 * (dy1 + 2.0 * (dy2 + dy3) + dy4)
        psi = psi + h6 * (r + 2.0 * (r2 + r3) + r4)
        u = u + h6 * (du1 + 2.0 * (du2 + du3) + du4)
        v = v + h6 * (dv1 + 2.0 * (dv2 + dv3) + dv4)
        r = r + h6 * (dr1 + 2.0 * (dr2 + dr3) + dr4)
    return u, v, r, x, y, psi


def _rates(u, v, r, psi, k):
    """docs/model.md's right-hand side: (udot, vdot, rdot, xdot, ydot) at one state;
    ``k`` the forces already divided by the masses, then the constants."""
    fu, fv, fr, cu, cv, du_, dv_, dr_, lu, lv, lr, mk, cx, cy = k
    c, s = math.cos(psi), math.sin(psi)
    return (fu + cu * v * r - (du_ * abs(u) + lu) * u,
            fv - cv * u * r - (dv_ * abs(v) + lv) * v,
            fr + mk * u * v - (dr_ * abs(r) + lr) * r,
            u * c - v * s + cx, u * s + v * c + cy)
