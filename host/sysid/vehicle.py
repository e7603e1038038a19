"""Is the measured run from the vehicle the model describes?

What ``auvrig sysid import-log`` learnt of the logging vehicle travels with the
CSV as its sidecar (``RUN.csv.json``, docs/formats.md; :attr:`MeasuredRun.metadata`).
The models discover works with describe one vehicle: an underwater vehicle with
one thruster (``thruster_v``) and a fin (``fin_deg``). A run of a quadcopter, or
of a six-thruster BlueROV2 whose "fin" column is another motor, can still be
fitted, and discover still answers, but it says first that the run is not from
that vehicle: effects named on it describe the model's fit, not the vehicle.
"""

from __future__ import annotations

from typing import Any

from .importlog import MOTOR_FUNCTIONS

#: the vehicle kinds (import-log's words) a model of an underwater vehicle may be
UNDERWATER = {"submarine"}


def differences(metadata: dict[str, Any]) -> list[str]:
    """How the vehicle a run's sidecar describes differs from the model's (one
    thruster, a fin, under water), in words; [] when it does not, or nothing is known."""
    if not metadata:
        return []
    out = []
    kind, name = metadata.get("vehicle_kind"), metadata.get("vehicle") or "vehicle"
    firmware = metadata.get("firmware")
    if kind and kind not in UNDERWATER:
        out.append(f"the run is from a {name}" + (f" ({firmware})" if firmware else "")
                   + ", not an underwater vehicle")
    fin = (metadata.get("outputs") or {}).get("fin_deg") or {}
    if fin.get("role") and fin["role"] != "control surface":
        out.append(f"its fin_deg column is servo {fin.get('servo')}, "
                   f"{fin.get('function_name') or 'function ' + str(fin.get('function'))}: "
                   f"a {fin['role']}, not a fin")
    functions = metadata.get("servo_functions") or {}
    motors = sum(1 for f in functions.values() if f in MOTOR_FUNCTIONS)
    if motors > 1:
        out.append(f"it drives {motors} motors; the model has one thruster")
    return out
