"""Figures of run logs (PNG, matplotlib's Agg back-end: no screen needed)."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backend_bases import FigureCanvasBase  # noqa: E402

from auvrig.shared.errors import AuvrigError  # noqa: E402
from auvrig.shared.runlog import RunLog  # noqa: E402
from auvrig.shared.safefile import open_regular  # noqa: E402

from .angles import is_heading  # noqa: E402
from .pool import pool_geometry  # noqa: E402

#: what a figure's suffix may be: matplotlib's formats (the Agg canvas writes each)
FORMATS = tuple(sorted(FigureCanvasBase.get_supported_filetypes()))


def save(fig, path: str | Path, dpi: int) -> Path:
    """Write ``fig`` to exactly ``path``, in the format its suffix names (none: PNG), as
    a regular file only (never through a link; a FIFO, device or folder is refused),
    and close it. AuvrigError, one line, for an unknown suffix or a path the OS
    refuses (too long, no such folder)."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".") or "png"
    try:
        if fmt not in FORMATS:
            raise AuvrigError(f"{path}: a figure is one of .{', .'.join(FORMATS)}, not "
                              f"'{path.suffix}'")
        with open_regular(path, "wb") as fh:
            fig.savefig(fh, format=fmt, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def pool_figure(log: RunLog, path: str | Path, title: str | None = None) -> Path:
    """Track with the pool walls, heading, fin angle and altimeter range, as one PNG."""
    t = log.t_s
    s = log.signals
    geo = pool_geometry(log)
    fig, ax = plt.subplots(2, 2, figsize=(11, 8), constrained_layout=True)
    a = ax[0, 0]
    xw = [geo["x_min_m"], geo["x_max_m"], geo["x_max_m"], geo["x_min_m"], geo["x_min_m"]]
    yw = [geo["y_min_m"], geo["y_min_m"], geo["y_max_m"], geo["y_max_m"], geo["y_min_m"]]
    a.plot(yw, xw, color="0.3", lw=2, label="pool walls")
    a.plot(s["y_m"], s["x_m"], color="C0", label="track")
    a.plot(s["y_m"][0], s["x_m"][0], "o", color="C2", label="start")
    if "mission_phase" in s and (s["mission_phase"] > 0).any():
        i = int(np.argmax(s["mission_phase"] > 0))
        a.plot(s["y_m"][i], s["x_m"][i], "x", color="C3", ms=10, label="wall seen")
    a.set_xlabel("y east (m)")
    a.set_ylabel("x north (m)")
    a.set_aspect("equal")
    a.legend(loc="best", fontsize=8)
    a.set_title("track")
    a = ax[0, 1]
    # Unwrapped (starting within +-180), so noise around north paints no 0-360
    # stripes; the target is drawn on the same turn as the heading.
    heading = as_drawn("heading_deg", s["heading_deg"], near=0.0)
    a.plot(t, heading, label="compass heading")
    if "target_heading_deg" in s:
        target = s["target_heading_deg"]
        target = target + 360.0 * np.round((heading - target) / 360.0)
        a.plot(t, target, "--", label="turn target", alpha=0.7)
    a.set_ylabel("heading (deg)")
    a.set_xlabel("t (s)")
    a.legend(fontsize=8)
    a = ax[1, 0]
    if "fin_cmd_rad" in s:
        a.plot(t, np.degrees(s["fin_cmd_rad"]), label="fin command")
    a.plot(t, np.degrees(s["fin_rad"]), label="fin angle")
    a.set_ylabel("fin (deg)")
    a.set_xlabel("t (s)")
    a.legend(fontsize=8)
    a = ax[1, 1]
    a.plot(t, s["range_m"], label="altimeter range")
    a.axhline(2.0, color="C3", ls=":", label="2 m")
    a.set_ylabel("range (m)")
    a.set_xlabel("t (s)")
    a.legend(fontsize=8)
    _mark_param_changes(log, ax.flat[1:])
    fig.suptitle(title or f"{log.metadata.get('auvrig.model', {}).get('name', 'run')}")
    return save(fig, path, 110)


def _unwrap_deg(deg):
    return np.degrees(np.unwrap(np.radians(deg)))


def as_drawn(name: str, y, near: float | None = None) -> np.ndarray:
    """A signal as a figure draws it: a heading in degrees (``*heading*_deg``, a compass
    reading of 0-360) unwrapped, so a turn through north is a line, not a jump across
    the panel, and starting within 0-360, or within 180 of ``near`` (another trace's
    start, so runs that start either side of north are drawn together); anything else
    as it is."""
    y = np.asarray(y, float)
    if is_heading(name) and y.size:
        y = _unwrap_deg(y)
        if near is None:
            y = y - 360.0 * np.floor(y[0] / 360.0)
        else:
            y = y - 360.0 * np.round((y[0] - near) / 360.0)
    return y


def panels(names: list[str]) -> list[tuple[str, list[str]]]:
    """Signals grouped for plotting: a command (``fin_cmd_rad``) and its response
    (``fin_rad``) share one panel titled after them; others have a panel each."""
    out: list[tuple[str, list[str]]] = []
    placed: set[str] = set()
    for name in names:
        if name in placed:
            continue
        base, sep, unit = name.partition("_cmd_")
        response = f"{base}_{unit}" if sep else None
        if response in names and response not in placed:
            out.append((f"{base}: command and response", [name, response]))
            placed.update((name, response))
            continue
        command = next((n for n in names if n not in placed and n != name
                        and n.replace("_cmd_", "_", 1) == name and "_cmd_" in n), None)
        if command is not None:
            out.append((f"{command.partition('_cmd_')[0]}: command and response",
                        [command, name]))
            placed.update((name, command))
            continue
        out.append((name, [name]))
        placed.add(name)
    return out


#: the unit a signal's name says (its last part), where the log's model gives none
SUFFIX_UNITS = {"deg": "deg", "rad": "rad", "m": "m", "mps": "m/s", "dps": "deg/s",
                "rps": "rad/s", "v": "V", "n": "N", "nm": "N m", "s": "s", "hz": "Hz",
                "rpm": "rpm", "a": "A", "w": "W"}


def signal_units(log: RunLog) -> dict[str, str]:
    """Each logged signal's unit: the model file's (attached to the log), else what the
    name's last part says (``range_m``: m); '' when neither says."""
    units: dict[str, str] = {}
    if log.model_text:
        from auvrig.shared.model import parse_model

        try:
            units = dict(parse_model(log.model_text, "model.toml").signal_units)
        except AuvrigError:
            units = {}
    return {n: unit_of(n, units) for n in log.signals}


def unit_of(name: str, units: dict[str, str]) -> str:
    """A signal's unit: ``units``' (a model's), else what its name's last part says
    (``range_m``: m); '' when neither says."""
    suffix = name.rpartition("_")[2].lower() if "_" in name else ""
    return units.get(name) or SUFFIX_UNITS.get(suffix, "")


def signals_figure(log: RunLog, path: str | Path, signals: list[str] | None = None) -> Path:
    """Any run: each signal (up to 8 panels) against time, its unit on the axis; a
    command and its response share a titled panel; headings unwrapped, on one branch
    (from about 0 when they start about north); the run named above. A run that logs
    ``x_m`` and ``y_m`` also gets its track (y east, x north) on top, with the
    waypoints of the model's ``[mission]``."""
    units = signal_units(log)
    track = signals is None and {"x_m", "y_m"} <= set(log.signals)
    names = [n for n in (signals or list(log.signals)) if not (track and n in ("x_m", "y_m"))]
    groups = panels(names)[:8]
    branch: list[float] = []

    def values(name):
        raw = log.signal(name)
        y = as_drawn(name, raw, branch[0] if branch else near_north(name, raw))
        if is_heading(name) and y.size and not branch:
            branch.append(float(y[0]))
        return y

    if track:
        fig = plt.figure(figsize=(9, 1.8 * len(groups) + 0.9 + 4.5), layout="constrained")
        top, bottom = fig.subfigures(2, 1, height_ratios=[4.5, 1.8 * len(groups) + 0.9])
        _track_axes(top.subplots(), log)
        axes = _panels_on(bottom, groups, log.t_s, values, units)
    else:
        fig, axes = _panel_figure(groups, log.t_s, values, 0.9, units)
    axes[-1, 0].set_xlabel("t (s)")
    _mark_param_changes(log, axes[:, 0])
    run = log.metadata.get("auvrig.run", {})
    model = log.metadata.get("auvrig.model", {}).get("name", "")
    fig.suptitle(" ".join(x for x in (model, "run", run.get("run_id", ""),
                                      f"({run.get('mode')})" if run.get("mode") else "")
                          if x), fontsize=10)
    return save(fig, path, 100)


def _track_axes(a, log: RunLog) -> None:
    """The run's track (y east, x north, equal scales), its start, and the waypoints of
    its model's mission (local ones: by latitude they need a datum the log lacks)."""
    s = log.signals
    a.plot(s["y_m"], s["x_m"], color="C0", label="track")
    a.plot(s["y_m"][0], s["x_m"][0], "o", color="C2", label="start")
    wps = []
    if log.model_text:
        from auvrig.shared.mission import MissionError, waypoints
        from auvrig.shared.model import parse_model

        with contextlib.suppress(AuvrigError, MissionError):
            wps = waypoints(list(parse_model(log.model_text, "model.toml").mission), None)
    if wps:
        a.plot([w[2] for w in wps], [w[1] for w in wps], "x", color="C3", ms=9, mew=2,
               label="waypoints")
        for seq, x, y in wps:
            a.annotate(str(seq), (y, x), xytext=(4, 4), textcoords="offset points",
                       fontsize=8, color="C3")
    a.set_xlabel("y east (m)")
    a.set_ylabel("x north (m)")
    a.set_aspect("equal", adjustable="datalim")
    a.set_title("track", fontsize=9)
    a.legend(fontsize=8, loc="best")


def _panel_figure(groups, t, values, head_in: float, units: dict[str, str] | None = None):
    """One panel per group of :func:`panels` against ``t``; ``values(name)`` gives a
    signal's series, ``units`` its unit for the axis label. Returns the figure and its
    axes (n x 1)."""
    fig = plt.figure(figsize=(9, 1.8 * len(groups) + head_in), layout="constrained")
    return fig, _panels_on(fig, groups, t, values, units)


def _panels_on(container, groups, t, values, units: dict[str, str] | None = None):
    """:func:`_panel_figure`'s panels on ``container`` (a figure or a subfigure): the
    axes (n x 1)."""
    units = units or {}
    axes = container.subplots(len(groups), 1, sharex=True, squeeze=False)
    for a, (title, names) in zip(axes[:, 0], groups, strict=True):
        for name in names:
            a.plot(t, values(name), label=name,
                   ls="--" if "_cmd_" in name and len(names) > 1 else "-")
        if len(names) > 1:
            a.set_title(title, fontsize=9)
            a.legend(fontsize=7, loc="best")
        unit = units.get(names[-1], "")
        label = names[-1] if len(names) == 1 else names[-1].rsplit("_", 1)[0]
        a.set_ylabel(f"{label} ({unit})" if unit else label, fontsize=8)
    return axes


def _mark_param_changes(log: RunLog, axes) -> None:
    """A line at each change; the changes of one tick in one label, and labels that would
    touch (closer than 3 % of the time axis) merged, so none is drawn over another."""
    changes: dict[float, list[str]] = {}
    for p in log.params:
        if p.get("source") == "initial" or not math.isfinite(p.get("t_s", math.nan)):
            continue
        changes.setdefault(p["t_s"], []).append(f"{p['name']}={p['value']}")
    if not changes:
        return
    span = max(float(log.t_s[-1] - log.t_s[0]), 1e-9) if len(log.t_s) else 1.0
    groups: list[tuple[float, list[str]]] = []
    for t in sorted(changes):
        for a in axes:
            a.axvline(t, color="C5", ls="--", lw=0.8)
        if groups and t - groups[-1][0] < 0.03 * span:
            groups[-1][1].extend(changes[t])
        else:
            groups.append((t, list(changes[t])))
    for t, labels in groups:
        text = ", ".join(labels) if len(labels) <= 2 else f"{labels[0]} +{len(labels) - 1}"
        axes[0].annotate(text, (t, 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                         rotation=90, va="top", ha="right", color="C5")


def is_pool_run(log: RunLog) -> bool:
    need = {"x_m", "y_m", "heading_deg", "fin_rad", "range_m"}
    return need <= set(log.signals)


def damping_figure(speed, force, result, path) -> Path:
    """Steady-speed points with the quadratic and linear+quadratic fits."""
    axis = result["axis"]
    lin = {"surge": "X_u", "sway": "Y_v", "yaw": "N_r"}[axis]
    quad = {"surge": "X_uu", "sway": "Y_vv", "yaw": "N_rr"}[axis]
    u = np.linspace(min(0.0, float(np.min(speed))), float(np.max(speed)), 100)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    ax.plot(speed, force, "o", label="measured")
    q, lq = result["quadratic"], result["linear_quadratic"]
    ax.plot(u, q[quad] * u * np.abs(u), label=f"quadratic {quad}={q[quad]:.3f}")
    ax.plot(u, lq[lin] * u + lq[quad] * u * np.abs(u), "--",
            label=f"linear+quadratic {lin}={lq[lin]:.3f}, {quad}={lq[quad]:.3f}")
    ax.set_xlabel("yaw rate (rad/s)" if axis == "yaw" else f"{axis} speed (m/s)")
    ax.set_ylabel("yaw moment (N m)" if axis == "yaw" else f"{axis} force (N)")
    ax.legend(fontsize=8)
    ax.set_title(f"{axis} damping; supported: {result['supported']}")
    return save(fig, path, 100)


def compare_figure(run, sim, path, title: str = "") -> Path:
    """Measured against simulated: track, heading, and each further measured channel,
    each axis with its unit; ``title`` above (the models and the gap, as the command
    that draws it says them).

    ``sim`` is one simulation (a dict of signals) or ``{label: simulation}``.
    """
    sims = {"simulated": sim} if "x_m" in sim else dict(sim)
    t = run.t_s - run.t_s[0]
    names = [n for n in ("heading_deg", "u_mps", "r_dps") if n in run.outputs]
    fig, axes = plt.subplots(1 + len(names), 1, figsize=(9, 3 + 2.2 * len(names)),
                             constrained_layout=True, squeeze=False)
    a = axes[0, 0]
    if run.has_position:
        a.plot(run.outputs["y_m"], run.outputs["x_m"], color="C0", label="measured")
    else:
        a.set_title("track (no positions measured: simulated only)", fontsize=9)
    for i, (label, s) in enumerate(sims.items()):  # the same colour in every panel
        a.plot(s["y_m"], s["x_m"], "--", color=f"C{i + 1}", label=label)
    a.set_xlabel("y east (m)")
    a.set_ylabel("x north (m)")
    a.set_aspect("equal", adjustable="datalim")
    a.legend(fontsize=8)
    for a, name in zip(axes[1:, 0], names, strict=True):
        meas = run.outputs[name]
        shift = 360.0 * np.round(_unwrap_deg(meas)[0] / 360.0) if name == "heading_deg" else 0
        a.plot(t, _unwrap_deg(meas) - shift if name == "heading_deg" else meas,
               color="C0", label="measured")
        for i, (label, s) in enumerate(sims.items()):
            y = s[name]
            a.plot(t, _unwrap_deg(y) - shift if name == "heading_deg" else y, "--",
                   color=f"C{i + 1}", label=label)
        unit = unit_of(name, {})
        a.set_ylabel(f"{name} ({unit})" if unit else name)
        a.legend(fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path, 100)


def residuals_figure(run, sims: dict, path, windows=(), title: str = "") -> Path:
    """Heading and position residuals (measured - simulated) of each simulation;
    ``windows`` (``t0_s``, ``t1_s``, ``regime``, ``share``) shaded: where a gap is left;
    ``title`` above."""
    t = run.t_s - run.t_s[0]
    out = run.outputs
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True, constrained_layout=True)
    for w in windows:
        for a in axes:
            a.axvspan(w["t0_s"], w["t1_s"], color="C3", alpha=0.12, lw=0)
        axes[0].text(w["t0_s"], 1.0, f" {w['regime']} {100 * w['share']:.0f} %", fontsize=7,
                     va="top", transform=axes[0].get_xaxis_transform())
    # each simulation in the colour compare_figure gives it (C0 is the measurement's)
    for i, (label, s) in enumerate(sims.items()):
        eh = (out["heading_deg"] - s["heading_deg"] + 180.0) % 360.0 - 180.0
        axes[0].plot(t, eh, lw=0.8, color=f"C{i + 1}", label=label)
        if run.has_position:
            ep = np.hypot(out["x_m"] - s["x_m"], out["y_m"] - s["y_m"])
            axes[1].plot(t, ep, lw=0.8, color=f"C{i + 1}", label=label)
    if not run.has_position:
        axes[1].text(0.5, 0.5, "no positions measured", ha="center", va="center",
                     transform=axes[1].transAxes)
    axes[0].set_ylabel("heading residual (deg)")
    axes[1].set_ylabel("position error (m)")
    axes[1].set_xlabel("t (s)")
    axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path, 100)


def capture_figure(c, path: str | Path) -> Path:
    """A scope capture (:class:`~auvrig.shared.scopes.Capture`): its signals against time
    from the trigger (s), the trigger marked, the pre-trigger part shaded, and a note
    when samples before the trigger are missing."""
    t = c.t_s - c.trigger_t_s

    def values(name):
        y = c.signal(name)
        if is_heading(name) and len(y):  # 359 -> 0 is no jump
            y = _unwrap_deg(y)
            y = y - 360.0 * np.round(y[c.trigger_index] / 360.0)
        return y

    fig, axes = _panel_figure(panels(list(c.signals))[:8], t, values, 0.9,
                              {n: unit_of(n, {}) for n in c.signals})
    for a in axes[:, 0]:
        a.axvline(0.0, color="crimson", lw=1.2)
        if len(t) and t[0] < 0:
            a.axvspan(t[0], 0.0, color="0.92", zorder=0)
    head = (f"scope {c.scope} #{c.seq}: trigger '{c.trigger}' at tick {c.trigger_tick} "
            f"(t = {c.trigger_t_s:.3f} s); {c.trigger_index} samples before, "
            f"{len(t) - c.trigger_index} from it on, every {c.decimate} tick(s)")
    if c.missing_pre:
        head += f"\n{c.missing_pre} of {c.pre} pre-trigger samples missing (armed too late)"
    fig.suptitle(head, fontsize=9)
    axes[-1, 0].set_xlabel("t from the trigger (s)")
    return save(fig, path, 100)


def before_after_figure(t_s: np.ndarray, before: dict[str, np.ndarray],
                        after: dict[str, np.ndarray], path: str | Path,
                        title: str = "", labels: tuple[str, str] = ("before", "after")
                        ) -> Path:
    """The same run with two sets of values (a tuning's start and its best): each
    signal of ``before`` against time, both drawn (before wide and grey, after thin on
    it, so where they agree both still show), and the track (y east, x north, its start
    marked) where ``x_m`` and ``y_m`` are among them; one legend for all. A heading is
    unwrapped, from about 0 when it starts about north, both on one branch. ``path``'s
    suffix names the format."""
    names = [n for n in before if n not in ("x_m", "y_m")]
    track = "x_m" in before and "y_m" in before
    panels = len(names) + (1 if track else 0)
    cols = 2 if panels > 1 else 1
    rows = math.ceil(panels / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 3.0 * rows + 0.9),
                             constrained_layout=True, squeeze=False)
    flat = list(axes.flat)
    styles = (dict(color="0.6", lw=2.6), dict(color="C0", lw=1.0))
    if track:
        a = flat.pop(0)
        for sig, style, label in zip((before, after), styles, labels, strict=True):
            a.plot(sig["y_m"], sig["x_m"], label=label, **style)
        a.plot(before["y_m"][0], before["x_m"][0], "o", color="k", ms=4, label="start")
        a.set_xlabel("y east (m)")
        a.set_ylabel("x north (m)")
        a.set_title("track", fontsize=9)
        a.set_aspect("equal", adjustable="datalim")
    for a, name in zip(flat, names, strict=False):
        near = near_north(name, before[name])
        first = as_drawn(name, before[name], near)
        for y, style, label in ((first, styles[0], labels[0]),
                                (as_drawn(name, after[name], float(first[0])) if
                                 len(first) else after[name], styles[1], labels[1])):
            a.plot(t_s, y, label=label, **style)
        a.set_xlabel("t (s)")
        unit = unit_of(name, {})
        a.set_ylabel(f"{name} ({unit})" if unit else name)
    for a in flat[len(names):]:
        a.set_visible(False)
    handles, texts = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, texts, loc="outside lower center", ncols=len(texts),
               fontsize="small")
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path, dpi=110)


def near_north(name: str, y) -> float | None:
    """0 for a heading that starts within 30 deg of north (drawn from about 0, not 360),
    else None (:func:`as_drawn`'s own choice)."""
    y = np.asarray(y, float)
    if not is_heading(name) or not y.size:
        return None
    start = float(y[0]) % 360.0
    return 0.0 if min(start, 360.0 - start) < 30.0 else None
