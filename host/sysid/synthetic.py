"""Synthetic measured runs with a hidden effect, made by the project's simulator
(for testing identification, and for trying `sysid discover` without a vehicle).

The paper vehicle, driven by random thrust and fin steps (levels and times
drawn per seed, so the tool never sees the same sequence twice), sampled at
20 Hz with the real sensors' faults: compass noise 0.2 deg quantised to 0.1
deg, position noise 2 cm. The effect is switched on in the simulator (model
parameters), or in the sensors (compass bias) or the fin's measurement (the
true fin is the logged one plus an offset).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from auvrig.host.sysid.measured import MeasuredRun
from auvrig.shared.model import Engine, load_model

# effect -> (simulator overrides, fin offset deg, compass bias deg, expected params)
HIDDEN = {
    "current": ({"vehicle.current_mps": 0.1, "vehicle.current_dir_deg": 60.0}, 0.0, 0.0,
                {"speed": 0.1, "direction_deg": 60.0}),
    "linear_damping": ({"vehicle.X_u": 3.0, "vehicle.Y_v": 10.0, "vehicle.N_r": 0.5}, 0.0, 0.0,
                       {"X_u": 3.0, "Y_v": 10.0, "N_r": 0.5}),
    "thruster_deadband": ({"thruster.deadband_v": 0.3}, 0.0, 0.0, {"deadband_v": 0.3}),
    "thrust_delay": ({"thruster.delay_s": 0.8}, 0.0, 0.0, {"delay_s": 0.8}),
    "thrust_lag": ({"thruster.time_constant_s": 1.5}, 0.0, 0.0, {"time_constant_s": 1.5}),
    "thrust_saturation": ({"thruster.max_thrust_n": 2.5}, 0.0, 0.0, {"max_thrust_n": 2.5}),
    "heading_bias": ({}, 0.0, 5.0, {"bias_deg": 5.0}),
    "fin_offset": ({}, 2.0, 0.0, {"offset_deg": 2.0}),
    "thrust_yaw_moment": ({"vehicle.yaw_arm_m": 0.01}, 0.0, 0.0, {"arm_m": 0.01}),
    "munk_moment": ({"vehicle.munk_moment": 1.0}, 0.0, 0.0, {"scale": 1.0}),
}


def hidden_run(overrides=None, seconds=90.0, seed=3, fin_offset_deg=0.0, bias_deg=0.0,
               rate_hz=20.0, positions: bool = True) -> MeasuredRun:
    """A measured run of the paper vehicle with the given hidden effect; without
    ``positions`` only the inputs and the compass are logged."""
    spec = load_model("paper").with_params(overrides or {})
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds, spec.dt_s)
    volts, fin = np.zeros_like(t), np.zeros_like(t)
    edges = np.concatenate([[2.0], np.sort(rng.uniform(3, seconds, 8))])
    levels, fins = rng.uniform(0.2, 1.0, edges.size), rng.uniform(-12, 12, edges.size)
    for e, v, f in zip(edges, levels, fins, strict=True):
        volts[t >= e] = v
        fin[t >= e + 4] = f
    e = Engine(spec, drive={"thruster_v": (t, volts), "fin_deg": (t, fin + fin_offset_deg)})
    every = int(round(spec.rate_hz / rate_hz))
    rows = []
    for k in range(t.size):
        e.step()
        if k % every == 0:
            h = np.degrees(e.value("psi_rad")) + bias_deg + rng.normal(0, 0.2)
            rows.append((t[k], volts[k], fin[k], (round(h / 0.1) * 0.1) % 360.0,
                         e.value("x_m") + rng.normal(0, 0.02),
                         e.value("y_m") + rng.normal(0, 0.02)))
    a = np.array(rows)
    outputs = {"heading_deg": a[:, 3]}
    if positions:
        outputs |= {"x_m": a[:, 4], "y_m": a[:, 5]}
    return MeasuredRun(a[:, 0], a[:, 1], a[:, 2], outputs, "hidden")


def write_csv(run: MeasuredRun, path: Path) -> Path:
    names = ["t_s", "thruster_v", "fin_deg", *run.outputs]
    cols = [run.t_s, run.thruster_v, run.fin_deg, *run.outputs.values()]
    np.savetxt(path, np.column_stack(cols), delimiter=",", comments="", fmt="%.6f",
               header=",".join(names))
    return path
