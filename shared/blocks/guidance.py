"""Guidance: line-of-sight waypoint following (Fossen, Handbook of Marine Craft
Hydrodynamics and Motion Control, 2011, section 10.3.2, "Lookahead-based steering")."""

from __future__ import annotations

import math

import numpy as np

from ..params import P
from .base import Block, Port
from .ops import wrap_deg_360

_RAD = 180.0 / math.pi
END_ACTIONS = ("stop", "loiter", "continue")


class LosGuidance(Block):
    """Fly a mission's waypoints by line of sight; heading and speed references out.

    The path is the polyline from where the vehicle was when the mission (re)started
    through each waypoint in turn (a resume or a jump to a waypoint flies straight from
    where the vehicle is then to that waypoint, and the path goes on from there). On
    the segment from ``p_k`` to ``p_k+1`` with course ``alpha_k = atan2(y_k+1 - y_k,
    x_k+1 - x_k)`` (north x, east y: a heading, from north, clockwise), the cross-track
    error is ``e = -(x - x_k) sin(alpha_k) + (y - y_k) cos(alpha_k)`` (m, positive right
    of the path) and the desired heading
    ``psi_d = alpha_k + atan(-e / Delta)`` with lookahead distance ``Delta``
    (``lookahead_m``). A waypoint is reached when the vehicle is within its circle of
    acceptance (``acceptance_m``); the next segment begins there.

    After the last waypoint (``done`` = 1), ``end_action``: ``stop`` (the default: no
    speed, the last segment's course held), ``loiter`` (circle the last waypoint
    clockwise at ``loiter_radius_m``, at cruise speed, by the same lookahead rule on
    the radial error) or ``continue`` (the last course, at cruise speed).

    Waypoints and whether guidance flies come from the runtime between ticks
    (:meth:`set_guidance`: the target's mission store, or the model file's
    ``[mission]``); while not flying (any mode but AUTO) the heading reference is the
    measured heading and the speed reference 0. ``wp_seq`` is the mission item
    (MAVLink seq) flown to (or to be flown to, while not flying; 0: no waypoints),
    ``reached_seq`` the last one reached (0: none yet).
    """

    type_name = "los_guidance"
    kind = "logic"
    summary = "line-of-sight waypoint guidance (Fossen): heading and speed references"
    inputs = (Port("x_m", "m", "north position"), Port("y_m", "m", "east position"),
              Port("heading_deg", "deg", "measured heading"))
    outputs = (Port("heading_cmd_deg", "deg", "desired heading, 0-360"),
               Port("speed_cmd_rps", "rev/s", "propeller speed reference"),
               Port("wp_seq", "", "mission seq of the waypoint flown to (0: none)"),
               Port("reached_seq", "", "mission seq of the last waypoint reached (0: none)"),
               Port("done", "", "1 once the last waypoint is reached"),
               Port("cross_track_m", "m", "cross-track error, positive right of the path"))
    states = (Port("index"), Port("from_here"), Port("start_x_m", "m"), Port("start_y_m", "m"))
    params = (
        P("lookahead_m", 4.0, "m", "lookahead distance Delta (larger: gentler convergence)",
          min=0.1, max=1000.0),
        P("acceptance_m", 2.0, "m", "radius of the circle of acceptance of a waypoint",
          min=0.1, max=1000.0),
        P("cruise_speed_rps", 0.27, "rev/s", "propeller speed reference while flying",
          min=-100.0, max=100.0),
        P("end_action", "stop", "", "after the last waypoint: stop (no speed, last course "
          "held), loiter (circle the last waypoint), continue (last course, cruise speed)",
          choices=END_ACTIONS, per_vehicle=False),
        P("loiter_radius_m", 5.0, "m", "radius of the loiter circle", min=0.5, max=1000.0),
    )

    def reset(self):
        f = self.full
        self.seqs = np.zeros(0)
        self.wx = np.zeros(0)
        self.wy = np.zeros(0)
        self.active = True
        self.index = f(0.0)
        # 1 while the leg flown starts where the vehicle was (a start, a resume, a jump),
        # 0 once it runs from the waypoint before
        self.from_here = f(1.0)
        self.start_x = None  # where the vehicle was: set at the next output
        self.start_y = None
        self.reached = f(0.0)
        self._next = None

    def set_guidance(self, waypoints, active, restart: bool | int = False) -> None:
        """Between ticks: ``waypoints`` ``[(seq, x_m, y_m), ...]`` (None: unchanged; a new
        list is flown from its first waypoint), ``active`` (None: unchanged; AUTO again
        resumes, straight from where the vehicle is to the waypoint it was flying to, as
        ArduPilot does by default), ``restart``: True, from the first waypoint again; a
        whole number k, from waypoint k (0-based) on."""
        if waypoints is not None:
            self.seqs = np.array([float(s) for s, _, _ in waypoints])
            self.wx = np.array([x for _, x, _ in waypoints], dtype=float)
            self.wy = np.array([y for _, _, y in waypoints], dtype=float)
            restart = restart or True
        if active is not None:
            if active and not self.active:
                self._from_here()
            self.active = bool(active)
        if restart is not False and restart is not None:
            k = 0 if restart is True else int(restart)
            self.index = self.full(float(min(max(k, 0), len(self.wx))))
            self.reached = self.full(0.0)
            self._from_here()

    def _from_here(self) -> None:
        self.from_here = self.full(1.0)
        self.start_x = self.start_y = None

    def _pick(self, arr, i):
        """``arr[i]``: i a float index (scalar) or one per vehicle."""
        if self.ops.batch:
            return arr[np.asarray(i, dtype=np.intp)]
        return float(arr[int(i)])

    def output(self, t_s, u):
        ops, p = self.ops, self.p
        x, y, hdg = u
        n = len(self.wx)
        sx = x if self.start_x is None else self.start_x
        sy = y if self.start_y is None else self.start_y
        if not self.active or n == 0:
            self._next = (self.index, self.from_here, sx, sy, self.reached)
            zero = self.full(0.0)
            # the waypoint it will fly to (a mission's current item, flown or not)
            seq = self._pick(self.seqs, ops.minimum(self.index, n - 1)) if n else zero
            return (wrap_deg_360(ops, hdg), zero, seq, self.reached,
                    ops.where(self.index > n - 0.5, 1.0, 0.0) + zero, zero)
        i = self.index
        last = n - 1
        k = ops.minimum(i, last)  # the waypoint aimed at (the last, once done)
        tx, ty = self._pick(self.wx, k), self._pick(self.wy, k)
        first = (self.from_here > 0.5) | (k < 0.5) if ops.batch else (
            self.from_here > 0.5 or k < 0.5)
        kp = ops.maximum(k - 1.0, 0.0)
        px = ops.where(first, sx, self._pick(self.wx, kp))
        py = ops.where(first, sy, self._pick(self.wy, kp))
        done = i > last + 0.5
        # A segment of no length (a start on the waypoint): aim straight at it.
        dx, dy = tx - px, ty - py
        alpha = ops.atan2(dy, dx)
        e = -(x - px) * ops.sin(alpha) + (y - py) * ops.cos(alpha)
        psi_d = alpha + ops.atan2(-e, p["lookahead_m"])
        speed = self.full(p["cruise_speed_rps"])
        if ops.any(done):
            end = p["end_action"]
            if end == "loiter":
                rx, ry = x - tx, y - ty
                dist = ops.sqrt(rx * rx + ry * ry)
                beta = ops.atan2(ry, rx)
                psi_loiter = beta + 0.5 * math.pi + ops.atan2(dist - p["loiter_radius_m"],
                                                               p["lookahead_m"])
                psi_d = ops.where(done, psi_loiter, psi_d)
                e = ops.where(done, dist - p["loiter_radius_m"], e)
            else:
                psi_d = ops.where(done, alpha, psi_d)
                if end == "stop":
                    speed = ops.where(done, 0.0, speed)
        dtx, dty = x - tx, y - ty
        inside = (dtx * dtx + dty * dty <= p["acceptance_m"] ** 2) & ~done if ops.batch else (
            dtx * dtx + dty * dty <= p["acceptance_m"] ** 2 and not done)
        seq = self._pick(self.seqs, k)
        reached = ops.where(inside, seq, self.reached)
        self._next = (ops.where(inside, i + 1.0, i), ops.where(inside, 0.0, self.from_here),
                      sx, sy, reached)
        return (wrap_deg_360(ops, psi_d * _RAD), speed, seq, self.reached,
                ops.where(done, 1.0, 0.0), e)

    def update(self, t_s, u):
        self.index, self.from_here, self.start_x, self.start_y, self.reached = self._next
