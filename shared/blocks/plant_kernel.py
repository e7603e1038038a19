"""Compiled loops of the reference plant (:mod:`.plant`): ticks times vehicles.

The maths is :func:`.plant.rk4_tick`, compiled here as it is written; these
loops only run it for every vehicle of a batch and every tick of an open-loop
run, where numpy would spend most of its time dispatching small array
operations (about 170 of them a tick). Imported on first use; numba caches the
compiled code beside the sources, so a process pays the compilation once per
machine, not per run.
"""

from __future__ import annotations

import math

import numba

from . import plant

# The plant's own functions, compiled as they are (rk4_tick is handed the compiled
# right-hand side).
_rates = numba.njit(cache=True, inline="always")(plant._rates)
_tick = numba.njit(cache=True, inline="always")(plant.rk4_tick)


@numba.njit(cache=True)
def advance(s_in, s_out, tau, phi, coef, h, n_sub, track, keep):
    """Advance every vehicle ``tau.shape[0]`` ticks.

    ``s_in``, ``s_out``: state ``(6, batch)`` rows u v r x y psi (``s_out`` is
    written); ``tau``: thrust (N) and ``phi``: fin angle (rad), ``(ticks, batch)``;
    ``coef``: :func:`.plant.coefficients` as rows ``(16, batch)``; ``h``: RK4 step
    (s), ``n_sub`` steps a tick. With ``keep``, ``track`` ``(6, ticks, batch)``
    receives the outputs (x y psi u v r) at every tick before its update."""
    n, b = tau.shape
    for j in range(b):
        u, v, r, x, y, psi = (s_in[0, j], s_in[1, j], s_in[2, j], s_in[3, j], s_in[4, j],
                              s_in[5, j])
        c = coef[:, j]
        for k in range(n):
            if keep:
                track[0, k, j] = x
                track[1, k, j] = y
                track[2, k, j] = psi
                track[3, k, j] = u
                track[4, k, j] = v
                track[5, k, j] = r
            u, v, r, x, y, psi = _tick(u, v, r, x, y, psi, tau[k, j], math.sin(phi[k, j]),
                                       h, n_sub, c[0], c[1], c[2], c[3], c[4], c[5], c[6],
                                       c[7], c[8], c[9], c[10], c[11], c[12], c[13], c[14],
                                       c[15], _rates)
        s_out[0, j], s_out[1, j], s_out[2, j] = u, v, r
        s_out[3, j], s_out[4, j], s_out[5, j] = x, y, psi
