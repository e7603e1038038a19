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

import numpy as np

from .base import Block, P, Port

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
        p, ops = self.p, self.ops
        a11, a22, a66 = -p["X_udot"], -p["Y_vdot"], -p["N_rdot"]
        self.m11 = p["m"] + a11
        self.m22 = p["m"] + a22
        self.m66 = p["I_z"] + a66
        beta = p["current_dir_deg"] * _DEG
        self.h = self.dt / p["substeps"]
        self.n_sub = int(p["substeps"])
        self.rk4 = _make_rk4(self.h, self.n_sub,
            m11=self.m11, m22=self.m22, m66=self.m66, X_uu=p["X_uu"], Y_vv=p["Y_vv"],
            N_rr=p["N_rr"], X_u=p["X_u"], Y_v=p["Y_v"], N_r=p["N_r"],
            munk=p["munk_moment"] * (a11 - a22), half_L=0.5 * p["L"], arm=p["yaw_arm_m"],
            cx=p["current_mps"] * ops.cos(beta), cy=p["current_mps"] * ops.sin(beta),
            sin=ops.sin, cos=ops.cos)

    def reset(self):
        p = self.p
        f = self.full
        self.s = (f(p["u0_mps"]), f(p["v0_mps"]), f(p["r0_radps"]),
                  f(p["x0_m"]), f(p["y0_m"]), f(p["psi0_deg"] * _DEG))

    def output(self, t_s, u):
        s = self.s
        return (s[3], s[4], s[5], s[0], s[1], s[2])

    def update(self, t_s, u):
        self.s = self.rk4(self.s, u[0], self.ops.sin(u[1]))

    def kinetic_energy_j(self):
        """Kinetic energy of vehicle plus added mass, relative to the water (J)."""
        u, v, r = self.s[:3]
        return 0.5 * (self.m11 * u * u + self.m22 * v * v + self.m66 * r * r)


def _make_rk4(h, n_sub, m11, m22, m66, X_uu, Y_vv, N_rr, X_u, Y_v, N_r, munk, half_L, arm,
              cx, cy, sin, cos):
    """One tick of classical RK4 on docs/model.md's equations, constants bound.

    Returns ``rk4(state, tau_x, sin_phi) -> state`` advancing ``(u, v, r, x, y,
    psi)`` by ``n_sub`` steps of ``h`` seconds with the inputs held; works on
    floats or numpy arrays (one value per vehicle) alike. The right-hand side
    is written once, with the inverse masses folded into its coefficients and
    the forces scaled once per tick; a term whose coefficient is zero for every
    vehicle (linear damping, Munk moment, current: off in docs/model.md) is left out
    of it, not computed as zero. ``psidot = r`` is used directly.
    """
    i11, i22, i66 = 1.0 / m11, 1.0 / m22, 1.0 / m66
    hh, h6 = 0.5 * h, h / 6.0
    cu, cv = m22 * i11, m11 * i22          # Coriolis coefficients
    du_, dv_, dr_ = X_uu * i11, Y_vv * i22, N_rr * i66

    def on(c):
        return bool(np.any(c != 0.0))

    if on(X_u) or on(Y_v) or on(N_r) or on(munk):
        lu, lv, lr, mk = X_u * i11, Y_v * i22, N_r * i66, munk * i66

        def dyn(u, v, r, fu, fv, fr):
            return (fu + cu * v * r - (du_ * abs(u) + lu) * u,
                    fv - cv * u * r - (dv_ * abs(v) + lv) * v,
                    fr + mk * u * v - (dr_ * abs(r) + lr) * r)
    else:
        def dyn(u, v, r, fu, fv, fr):
            return (fu + cu * v * r - du_ * abs(u) * u,
                    fv - cv * u * r - dv_ * abs(v) * v,
                    fr - dr_ * abs(r) * r)

    if on(cx) or on(cy):
        def kin(u, v, psi):
            c, s = cos(psi), sin(psi)
            return u * c - v * s + cx, u * s + v * c + cy
    else:
        def kin(u, v, psi):
            c, s = cos(psi), sin(psi)
            return u * c - v * s, u * s + v * c

    def rk4(state, tau_x, sin_phi):
        u, v, r, x, y, psi = state
        tau_y = tau_x * sin_phi
        fu, fv, fr = tau_x * i11, tau_y * i22, (half_L * tau_y + arm * tau_x) * i66
        for _ in range(n_sub):
            du1, dv1, dr1 = dyn(u, v, r, fu, fv, fr)
            dx1, dy1 = kin(u, v, psi)
            u2, v2, r2, p2 = u + hh * du1, v + hh * dv1, r + hh * dr1, psi + hh * r
            du2, dv2, dr2 = dyn(u2, v2, r2, fu, fv, fr)
            dx2, dy2 = kin(u2, v2, p2)
            u3, v3, r3, p3 = u + hh * du2, v + hh * dv2, r + hh * dr2, psi + hh * r2
            du3, dv3, dr3 = dyn(u3, v3, r3, fu, fv, fr)
            dx3, dy3 = kin(u3, v3, p3)
            u4, v4, r4, p4 = u + h * du3, v + h * dv3, r + h * dr3, psi + h * r3
            du4, dv4, dr4 = dyn(u4, v4, r4, fu, fv, fr)
            dx4, dy4 = kin(u4, v4, p4)
            x = x + h6 * (dx1 + 2.0 * (dx2 + dx3) + dx4)
            y = y + h6 * (dy1 + 2.0 * (dy2 + dy3) + dy4)
            psi = psi + h6 * (r + 2.0 * (r2 + r3) + r4)
            u = u + h6 * (du1 + 2.0 * (du2 + du3) + du4)
            v = v + h6 * (dv1 + 2.0 * (dv2 + dv3) + dv4)
            r = r + h6 * (dr1 + 2.0 * (dr2 + dr3) + dr4)
        return (u, v, r, x, y, psi)

    return rk4
