"""``auvrig mission``: load a mission file onto a target, show what it holds, clear it."""

from __future__ import annotations

import click

from auvrig.shared.errors import AuvrigError

from .root import cli, target_command

TYPE_CHOICE = click.Choice(["mission", "fence", "rally"])


@cli.group()
def mission():
    """The target's mission, fence and rally points (what ground stations upload)."""


@target_command(mission, "load")
@click.argument("path", type=click.Path(dir_okay=False))
@click.option("--type", "kind", type=TYPE_CHOICE, default=None,
              help="The list a waypoint file holds (default mission); a .plan says its own.")
def mission_load(t, ui, path, kind):
    """Send PATH, a QGroundControl .plan or a MAVProxy waypoint file (QGC WPL 110), to the
    target: every list it holds, each checked whole first (the file, then the target)."""
    from auvrig.shared import mission as M
    from auvrig.shared.missionfiles import MAX_FILE_BYTES, read_file
    from auvrig.shared.safefile import read_regular

    data = read_regular(path, MAX_FILE_BYTES)
    try:
        text = data.decode()
    except UnicodeDecodeError:
        raise AuvrigError(f"{path} is not text") from None
    try:
        lists = read_file(text, M.TYPES[kind or "mission"])
    except M.MissionError as exc:
        raise AuvrigError(f"{path}: {exc}") from None
    if kind is not None and set(lists) != {M.TYPES[kind]}:
        raise AuvrigError(f"{path} is a .plan: it says which lists it holds (no --type)")
    done = {}
    for mt, items in sorted(lists.items()):
        done[M.TYPE_NAMES[mt]] = t.set_mission([i.as_dict() for i in items], mt)["count"]
    ui.result(done, "loaded " + ", ".join(f"{n} {k} item{'' if n == 1 else 's'}"
                                         for k, n in done.items())
              + (" (item 0 is home)" if "mission" in done else ""))


@target_command(mission, "show")
@click.option("--type", "kind", type=TYPE_CHOICE, default="mission", show_default=True)
@click.option("--save", type=click.Path(dir_okay=False), default=None,
              help="Also write the list as a waypoint file (QGC WPL 110) there.")
def mission_show(t, ui, kind, save):
    """The items the target holds (a mission's item 0 is home): seq, frame, command,
    x (north m, or latitude), y (east m, or longitude), z."""
    from auvrig.shared import mission as M
    from auvrig.shared.missionfiles import write_wpl
    from auvrig.shared.safefile import open_regular

    items = t.mission(M.TYPES[kind])
    if not items:
        ui.show(f"no {kind} items")
    ui.table([(i, _frame(it["frame"]), _command(it["command"]), f"{it['x']:.7g}",
               f"{it['y']:.7g}", f"{it['z']:g}") for i, it in enumerate(items)],
             ("SEQ", "FRAME", "COMMAND", "X", "Y", "Z"), right=(0, 3, 4, 5))
    if save:
        try:
            parsed = [M.item_from_dict(d) for d in items]
        except M.MissionError as exc:
            raise AuvrigError(f"the target's {kind}: {exc}") from None
        with open_regular(save, "wb") as fh:
            fh.write(write_wpl(parsed).encode())
        ui.say(f"wrote {len(parsed)} items to {save}")
    ui.json(items)


@target_command(mission, "clear")
@click.option("--type", "kind", type=TYPE_CHOICE, default="mission", show_default=True)
def mission_clear(t, ui, kind):
    """Empty the target's list (a mission keeps only its home)."""
    from auvrig.shared import mission as M

    t.clear_mission(M.TYPES[kind])
    ui.result({"cleared": kind}, f"cleared the {kind}")


def _frame(f: int) -> str:
    from auvrig.shared import mission as M

    return {M.FRAME_LOCAL_NED: "local NED", M.FRAME_MISSION: "mission"}.get(
        f, "global" if f in M.GLOBAL_FRAMES else str(f))


def _command(c: int) -> str:
    from auvrig.shared import mission as M

    return {M.NAV_WAYPOINT: "waypoint", M.RALLY_POINT: "rally point",
            M.FENCE_POLYGON_INCLUSION: "fence vertex (in)",
            M.FENCE_POLYGON_EXCLUSION: "fence vertex (out)",
            M.FENCE_CIRCLE_INCLUSION: "fence circle (in)",
            M.FENCE_CIRCLE_EXCLUSION: "fence circle (out)",
            M.FENCE_RETURN_POINT: "fence return"}.get(c, str(c))
