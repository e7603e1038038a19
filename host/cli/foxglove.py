"""``auvrig foxglove``: a Foxglove WebSocket bridge to a live target, and its layout."""

from __future__ import annotations

import time

import click

from .durations import Seconds
from .output import Output, json_option
from .root import cli, target_client


@cli.command("foxglove")
@click.option("--target", "target_name", default=None,
              help="Target name [default: the global --target].")
@click.option("--connect", "endpoint", default=None,
              help="Zenoh endpoint [default: the global --connect].")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address the WebSocket server listens on (0.0.0.0: every interface).")
@click.option("--port", type=click.IntRange(0, 65535), default=8765, show_default=True,
              help="WebSocket port (0: any free one).")
@click.option("--layout", "layout_file", metavar="FILE", default=None,
              help="Write the shipped Foxglove layout to FILE and exit.")
@click.option("--duration", "duration_s", type=Seconds(), default=None,
              help="Serve this many seconds, then stop [default: until Ctrl-C].")
@click.option("--allow-origin", "allow_origins", multiple=True, metavar="ORIGIN",
              help="Also let in web pages from ORIGIN (scheme://host[:port]; repeat for "
                   "more). Foxglove's own app is always let in, programs that send no "
                   "Origin too; every other page is refused.")
@click.option("--read-only", is_flag=True,
              help="Serve signals and parameter values, refuse every parameter set.")
@json_option
@click.pass_context
def foxglove_cmd(ctx, target_name, endpoint, host, port, layout_file, duration_s,
                 allow_origins, read_only, json_out):
    """Serve the target live to Foxglove, and let it tune the parameters.

    Signals, the vehicle in 3D, events and scope captures go out on a Foxglove
    WebSocket; the Parameters panel lists the tunable parameters, and a set from it
    is atomic, bounds-checked and applied at a tick edge. Open the printed URL in
    Foxglove; --layout FILE writes the pool-test layout to import there (Layout >
    Import from file).

    A browser sends the page's Origin with the handshake: only Foxglove's app
    (https://app.foxglove.dev, the desktop app) and --allow-origin ones are let
    in, so another web page open in the same browser cannot retune the vehicle."""
    ui = Output(json_out)
    if layout_file:
        from ..layout import write_layout

        ui.result({"layout": str(write_layout(layout_file))}, f"wrote {layout_file}")
        return
    from ..bridge import Bridge

    with target_client(ctx, target_name, endpoint) as t, \
            Bridge(t, host, port, allow_origins=allow_origins, read_only=read_only) as b:
        ui.say(f"foxglove bridge for target '{t.name}' on {b.url}"
               + (" (read-only)" if read_only else ""))
        ui.say(f"  open {b.app_url()} (or Foxglove: Open connection > Foxglove WebSocket > "
               f"{b.url})")
        ui.json({"url": b.url, "app_url": b.app_url(), "port": b.port,
                 "read_only": read_only, "allowed_origins": sorted(b.front.allowed)})
        end = None if duration_s is None else time.monotonic() + duration_s
        said = None
        try:
            while end is None or time.monotonic() < end:
                if b.state != said and b.state != "starting":  # waiting, following, error
                    said = b.state
                    ui.say(f"  {said}")
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        ui.say(f"bridge stopped: {b.stats['telemetry']} samples, {b.stats['events']} "
               f"events, {b.stats['sets']} sets ({b.stats['refused']} refused, "
               f"{b.stats['coalesced']} merged, {b.stats['dropped']} dropped with their "
               f"client); {b.front.stats['refused']} handshakes refused")
