"""The shipped Foxglove layout of the paper's pool test, built with the SDK's layout types.

``pool.json`` in :mod:`auvrig.host.layouts` is this layout exported (regenerate it
with ``python -m auvrig.host.layout``; a test checks the two agree). It shows
the 3D view following the vehicle in the pool, heading and its target, fin
command and angle, thruster voltage and propeller speed, the altimeter range
with the 2 m detection line, the Parameters panel and the event log: the
channels of the bridge and of every run log; and a Replay tab, the fin command and
heading of a run laid over those of its replay (``auvrig replay``, topics under
``/replay``) when both files are open.
"""

from __future__ import annotations

import json
import sys
from importlib import resources
from pathlib import Path

from auvrig.shared.safefile import write_regular

SHIPPED = "pool.json"


def build_layout_json() -> str:
    """The layout as the SDK writes it (the Foxglove layout format)."""
    import foxglove.layouts as fl

    def plot(title: str, *series: tuple[str, str], y_min=None, y_max=None,
             topic: str = "/signals"):
        # a series is (signal, label), or (topic.signal, label) with its topic named
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=sig if sig.startswith("/") else f"{topic}.{sig}",
                                 label=label, enabled=True, timestamp_method="receiveTime")
                   for sig, label in series],
            show_legend=True, legend_display="floating", time_window_mode="sliding",
            following_view_width=30.0, min_y_value=y_min, max_y_value=y_max))

    three_d = fl.ThreeDeePanel(title="Pool (3D)", config=fl.ThreeDeeConfig(
        follow_tf="vehicle", follow_mode="follow-position", fixed_frame="world",
        topics={"/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=plot("Heading and its target (deg)",
                                  ("heading_deg", "heading"),
                                  ("target_heading_deg", "target"))),
        fl.SplitItem(content=plot("Fin: command and angle (rad)", ("fin_cmd_rad", "command"),
                                  ("fin_rad", "angle"))),
        fl.SplitItem(content=plot("Thruster (V) and propeller (rev/s)",
                                  ("thruster_v", "thruster V"),
                                  ("prop_speed_rps", "propeller rev/s"),
                                  ("prop_speed_cmd_rps", "speed command"))),
        fl.SplitItem(content=plot("Altimeter range (m); the turn starts at 2 m",
                                  ("range_m", "range"), ("mission_phase", "phase"),
                                  y_min=0.0)),
    ])
    # `auvrig replay` writes its log under /replay, on the original's time base: opened
    # with the original (Foxglove opens several files at once), this tab lays them over
    replay = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=plot("Fin command (V): logged and replayed",
                                  ("fin_cmd_v", "logged"),
                                  ("/replay/signals.fin_cmd_v", "replayed"))),
        fl.SplitItem(content=plot("Heading (deg): logged and replayed",
                                  ("heading_deg", "logged"),
                                  ("/replay/signals.heading_deg", "replayed"))),
    ])
    side = fl.TabContainer(tabs=[
        fl.TabItem(title="Parameters", content=fl.ParametersPanel(title="Parameters")),
        fl.TabItem(title="Replay", content=replay),
        fl.TabItem(title="Events", content=fl.LogPanel(title="Events", config=fl.LogConfig(
            topic_to_render="/log", show_time=True, show_level=True))),
    ])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(content=side)])),
        fl.SplitItem(proportion=2, content=plots),
    ]))
    return json.dumps(json.loads(layout.to_json()), indent=1) + "\n"


def shipped_text() -> str:
    return resources.files("auvrig.host.layouts").joinpath(SHIPPED).read_text()


def write_layout(path: str | Path) -> Path:
    """Write the shipped layout to ``path`` (for Foxglove's Layout > Import from file)."""
    path = Path(path)
    write_regular(path, shipped_text().encode())
    return path


if __name__ == "__main__":  # regenerate the shipped file
    out = Path(__file__).parent / "layouts" / SHIPPED
    out.write_text(build_layout_json())
    print(f"wrote {out}", file=sys.stderr)
