"""Example data for the identification commands, made from the reference model of
docs/model.md (``auvrig sysid synth KIND``), so every README command runs as written on
a fresh clone, and a user sees the files' shape before measuring their own.

Each maker returns ``(columns, what)``: the CSV's columns by name (numpy arrays) and a
line saying what the data are. The numbers are the reference model's (the paper's
Table 2) with sensor noise drawn from ``seed``; the propeller's and the compass's,
which the model does not hold, are stated example values.
"""

from __future__ import annotations

import numpy as np

from auvrig.shared.model import load_model

#: the propeller record's first-order-plus-dead-time model (example values)
PROPELLER = {"gain_rps_per_v": 8.0, "time_constant_s": 0.35, "delay_s": 0.1}
#: the compass's error in the spin (example values, deg), in the terms of the calibration
#: table (drivers/calibration.py): a0 + a1 sin h + b1 cos h (hard iron) + a2 sin 2h +
#: b2 cos 2h (soft iron)
COMPASS_ERROR = {"a0": 2.0, "a1": 3.0, "b1": -1.5, "a2": 0.8, "b2": 0.4}

def _param(name: str) -> float:
    return float(load_model("paper").parameters.defaults[name])


def damping(axis: str = "surge", seed: int = 0):
    """Steady speeds and the forces that held them (the paper's tow tests): ``speed``
    (m/s, rad/s for yaw) and ``force`` (N, N m), 2 % force noise."""
    rng = np.random.default_rng(seed)
    coef = {"surge": "vehicle.X_uu", "sway": "vehicle.Y_vv", "yaw": "vehicle.N_rr"}[axis]
    c = _param(coef)
    speed = np.linspace(0.1, 0.9 if axis != "yaw" else 1.5, 9)
    force = c * speed * np.abs(speed) * (1.0 + rng.normal(0.0, 0.02, speed.size))
    return ({"speed": speed, "force": force},
            f"{axis} damping of the reference model ({coef.split('.')[1]} = {c:g}), 2 % noise")


def thruster(seed: int = 0):
    """Bollard thrust at set voltages: ``voltage`` (V), ``thrust`` (N), 0.02 N noise."""
    rng = np.random.default_rng(seed)
    f_t = _param("thruster.f_T")
    voltage = np.linspace(-10.0, 10.0, 11)
    thrust = f_t * voltage + rng.normal(0.0, 0.02, voltage.size)
    return ({"voltage": voltage, "thrust": thrust},
            f"thrust per volt of the reference model (f_T = {f_t:g} N/V), 0.02 N noise")


def propeller(seed: int = 0):
    """A voltage step record at 50 Hz: ``t_s``, ``voltage`` (V), ``speed_rps``."""
    rng = np.random.default_rng(seed)
    p = PROPELLER
    t = np.arange(0.0, 8.0, 0.02)
    voltage = np.where(t >= 1.0, 6.0, 0.0) - np.where(t >= 5.0, 3.0, 0.0)
    speed = np.zeros_like(t)
    lag = int(round(p["delay_s"] / 0.02))
    for k in range(1, t.size):
        u = voltage[k - 1 - lag] if k - 1 - lag >= 0 else 0.0
        speed[k] = speed[k - 1] + 0.02 / p["time_constant_s"] * (
            p["gain_rps_per_v"] * u - speed[k - 1])
    speed = speed + rng.normal(0.0, 0.05, t.size)
    return ({"t_s": t, "voltage": voltage, "speed_rps": speed},
            "propeller steps, first order plus dead time (example: gain "
            f"{p['gain_rps_per_v']:g} rps/V, time constant {p['time_constant_s']:g} s, "
            f"delay {p['delay_s']:g} s), 0.05 rps noise")


def run(seed: int = 0, effect: str | None = None):
    """A measured run of the reference vehicle (docs/model.md's CSV), fin and thrust
    steps at 20 Hz with the paper's sensor noise; ``effect``: one of the library's,
    hidden in it (:data:`.synthetic.HIDDEN`'s values), for ``sysid discover``."""
    from .synthetic import HIDDEN, hidden_run

    overrides, fin_off, bias = ({}, 0.0, 0.0) if effect is None else HIDDEN[effect][:3]
    r = hidden_run(overrides, seed=seed + 3, fin_offset_deg=fin_off, bias_deg=bias)
    cols = {"t_s": r.t_s, "thruster_v": r.thruster_v, "fin_deg": r.fin_deg, **r.outputs}
    return cols, ("a 90 s run of the reference vehicle at 20 Hz"
                  + (f", {effect} hidden ({HIDDEN[effect][3]})" if effect else ""))


def spin(seed: int = 0):
    """A slow full-circle spin: ``heading_deg`` (the compass), ``reference_deg`` (the
    truth), with an offset and hard- and soft-iron errors, 0.2 deg noise."""
    rng = np.random.default_rng(seed)
    e = COMPASS_ERROR
    ref = np.linspace(0.0, 359.0, 360)
    r = np.radians(ref)
    err = (e["a0"] + e["a1"] * np.sin(r) + e["b1"] * np.cos(r) + e["a2"] * np.sin(2 * r)
           + e["b2"] * np.cos(2 * r))
    raw = (ref + err + rng.normal(0.0, 0.2, ref.size)) % 360.0
    return ({"heading_deg": raw, "reference_deg": ref},
            "a compass spin with an offset and hard- and soft-iron errors (example: "
            + ", ".join(f"{k} {v:g}" for k, v in e.items()) + " deg), 0.2 deg noise")
