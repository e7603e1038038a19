"""Measured runs: the CSV of docs/model.md or the project's own MCAP logs, in one form.

A :class:`MeasuredRun` holds time (s), the inputs that drove the vehicle
(``thruster_v`` in V, ``fin_deg`` in deg) and what was measured
(``heading_deg`` 0-360; ``x_m`` and ``y_m`` where the run has a position fix,
both or neither; optionally ``u_mps``, ``r_dps``, ``range_m``). The vehicle
starts at rest at ``t_s = 0`` (docs/model.md). A run without positions (a vehicle
under water with no acoustic fix, most ArduSub logs) is compared and
identified on its heading alone.

``metadata`` is what is known of the vehicle that made the run: for a CSV, its
sidecar ``RUN.csv.json`` (written by ``auvrig sysid import-log``: firmware,
vehicle, frame, what each servo drives; docs/formats.md), for a project log
the model that ran; empty when nothing is known.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auvrig.shared.errors import AuvrigError

REQUIRED = ("t_s", "thruster_v", "fin_deg", "heading_deg")
OPTIONAL = ("x_m", "y_m", "u_mps", "r_dps", "range_m")
MIN_SAMPLES = 20
MIN_SECONDS = 2.0


@dataclass
class MeasuredRun:
    t_s: np.ndarray
    thruster_v: np.ndarray
    fin_deg: np.ndarray
    outputs: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = ""
    #: what is known of the vehicle that made the run (module doc); {} if nothing
    metadata: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def has_position(self) -> bool:
        """Whether positions (``x_m``, ``y_m``) were measured (in some rows at least)."""
        return "x_m" in self.outputs and "y_m" in self.outputs

    @property
    def position_valid(self) -> np.ndarray:
        """Per sample: whether a position was measured (rows of an import where the
        estimator reported none are empty: NaN)."""
        if not self.has_position:
            return np.zeros(self.t_s.size, dtype=bool)
        return np.isfinite(self.outputs["x_m"]) & np.isfinite(self.outputs["y_m"])

    def first_position(self) -> tuple[float, float]:
        """The first measured position (m)."""
        i = int(np.argmax(self.position_valid))
        return float(self.outputs["x_m"][i]), float(self.outputs["y_m"][i])


def load_measured(path: str | Path) -> MeasuredRun:
    """Read a measured run; one-line errors for missing columns, bad time, NaN, short runs."""
    path = Path(path)
    if path.suffix == ".mcap":
        cols, metadata = _from_mcap(path)
    else:
        cols, metadata = _from_csv(path), read_metadata(path)
    t = cols["t_s"]
    if t.size < MIN_SAMPLES or t[-1] - t[0] < MIN_SECONDS:
        raise AuvrigError(f"{path}: {t.size} samples over {t[-1] - t[0]:.2f} s is too short to "
                          f"identify anything (need {MIN_SAMPLES} samples and {MIN_SECONDS} s)")
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0)) + 1
        raise AuvrigError(f"{path}: time does not increase at row {i + 1} (t_s = {t[i]:g})")
    if ("x_m" in cols) != ("y_m" in cols):
        have, lack = ("x_m", "y_m") if "x_m" in cols else ("y_m", "x_m")
        raise AuvrigError(f"{path}: column '{have}' without '{lack}' (positions come in pairs)")
    if "x_m" in cols:
        valid = np.isfinite(cols["x_m"]) & np.isfinite(cols["y_m"])
        if np.any(np.isfinite(cols["x_m"]) != np.isfinite(cols["y_m"])):
            raise AuvrigError(f"{path}: a row has an x_m without a y_m (positions come in "
                              "pairs)")
        if valid.sum() < MIN_SAMPLES:  # too few to be measured positions: heading alone
            del cols["x_m"], cols["y_m"]
    outputs = {k: cols[k] for k in ("heading_deg", *OPTIONAL) if k in cols}
    return MeasuredRun(t, cols["thruster_v"], cols["fin_deg"], outputs, str(path), metadata)


def metadata_path(csv: str | Path) -> Path:
    """The sidecar of a measured-run CSV: ``RUN.csv.json`` beside ``RUN.csv``."""
    csv = Path(csv)
    return csv.with_name(csv.name + ".json")


def read_metadata(csv: str | Path) -> dict:
    """The CSV's sidecar as a dict ({} without one); a damaged one is a one-line error."""
    side = metadata_path(csv)
    try:
        text = side.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as exc:
        raise AuvrigError(f"{side}: cannot read: {getattr(exc, 'strerror', None) or exc}"
                          ) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise AuvrigError(f"{side}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(doc, dict):
        raise AuvrigError(f"{side}: must hold a JSON object, not {type(doc).__name__}")
    return doc


def _from_csv(path: Path) -> dict[str, np.ndarray]:
    from .tables import read_columns

    return read_columns(path, REQUIRED, optional=OPTIONAL, may_be_empty=OPTIONAL)


def _from_mcap(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    from auvrig.shared.runlog import read_run

    log = read_run(path)
    s = log.signals
    fin = s.get("fin_meas_rad", s.get("fin_rad"))
    need = {"thruster_v": s.get("thruster_v"), "fin": fin, "heading_deg": s.get("heading_deg")}
    missing = [k for k, v in need.items() if v is None]
    if missing:
        raise AuvrigError(f"{path}: the log has no '{missing[0]}' signal for a measured run")
    cols = {"t_s": log.t_s, "thruster_v": need["thruster_v"], "fin_deg": np.degrees(fin),
            "heading_deg": need["heading_deg"]}
    if "x_m" in s and "y_m" in s:
        cols["x_m"], cols["y_m"] = s["x_m"], s["y_m"]
    if "u_mps" in s:
        cols["u_mps"] = s["u_mps"]
    if "r_radps" in s:
        cols["r_dps"] = np.degrees(s["r_radps"])
    if "range_m" in s:
        cols["range_m"] = s["range_m"]
    model = log.metadata.get("auvrig.model", {})
    return cols, {"metadata": "auvrig measured run", "made_by": "auvrig run log",
                  "model": model.get("name")}
