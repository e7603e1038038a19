"""``auvrig target serve``: run a target daemon."""

from __future__ import annotations

import click

from .durations import Seconds
from .root import cli


@cli.group()
def target():
    """Run a target daemon."""


@target.command("serve")
@click.option("--name", help="Target name (default auv1).")
@click.option("--listen", "listen", multiple=True, metavar="ENDPOINT",
              help="Zenoh endpoint to listen on (default tcp/127.0.0.1:7447).")
@click.option("--connect", "connect", multiple=True, metavar="ENDPOINT",
              help="Zenoh endpoint to connect to (a router).")
@click.option("--log-dir", help="Where run logs go (default ./auvrig-logs).")
@click.option("--autostart", metavar="MODEL", help="Load and start MODEL at boot.")
@click.option("--duration", "duration_s", type=Seconds(),
              help="Length of the autostarted run in seconds (default: the model's; 0: until "
                   "stopped); at the end its log closes and is listed.")
@click.option("--config", "config_file", metavar="FILE", help="Target config (TOML).")
@click.option("--mavlink", "mavlink_url", metavar="URL",
              help="Also serve MAVLink: udpout:HOST:PORT (send to a ground station) or "
                   "udpin:HOST:PORT (listen for one).")
def target_serve(name, listen, connect, log_dir, autostart, duration_s, config_file,
                 mavlink_url):
    """Serve models in real time over Zenoh until SIGINT/SIGTERM."""
    from auvrig.target.daemon import Daemon, DaemonConfig

    cfg = DaemonConfig.from_file(config_file) if config_file else DaemonConfig()
    if mavlink_url:
        cfg.mavlink = {**cfg.mavlink, "url": mavlink_url}
    for attr, value in (("name", name), ("log_dir", log_dir), ("autostart", autostart)):
        if value is not None and not value:
            raise click.UsageError(f"--{attr.replace('_', '-')} is empty")
        if value:
            setattr(cfg, attr, value)
    if duration_s is not None:
        cfg.autostart_duration_s = duration_s
    if listen:
        cfg.listen = list(listen)
    if connect:
        cfg.connect = list(connect)
    if cfg.mavlink.get("url"):  # (no url: no endpoint, as the daemon reads it)
        from auvrig.target.mavlink import MavlinkConfig, check_security

        # a bad setting, or an unsigned endpoint beside authenticated Zenoh: one line now
        check_security(MavlinkConfig.from_dict(cfg.mavlink), cfg.zenoh_config())
    if cfg.autostart:
        from auvrig.shared.model import load_model

        load_model(cfg.autostart)  # a bad model: one line now, not a dead daemon later
    Daemon(cfg).serve_forever()
