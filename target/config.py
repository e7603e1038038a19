"""A target's settings (``[target]`` of ``--config FILE`` and the flags of ``auvrig target
serve``): :class:`DaemonConfig`, its plain settings' schema :data:`TARGET_SETTINGS`,
and the checks every value passes (one line naming the file, its line and the setting).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from auvrig.shared import topics as T
from auvrig.shared.errors import AuvrigError
from auvrig.shared.params import P
from auvrig.shared.tomlio import TomlChecker, read_toml
from auvrig.shared.zconfig import DEFAULT_ENDPOINT, session_config

from .io import Channel, check_driver_tables

# The [target] settings that are plain values, with their types, bounds and meaning.
TARGET_SETTINGS = (
    P("name", "auv1", "", "target name: 1-64 of A-Z a-z 0-9 _ -"),
    P("mode", "peer", "", "Zenoh mode", choices=("peer", "client", "router")),
    P("log_dir", "auvrig-logs", "", "where run logs go"),
    P("telemetry_hz", 20.0, "Hz", "telemetry rate", min=0.0, min_open=True, max=1000.0),
    P("spin_us", 200.0, "us", "spin before each deadline", min=0.0, max=100_000.0),
    P("max_overruns", 10, "", "overruns before a halt", min=0, max=1_000_000_000),
    P("grace_ticks", 100, "", "start-up ticks whose overruns do not count", min=0,
      max=1_000_000_000),
    P("overrun_action", "warn", "", "what overruns lead to", choices=("warn", "halt")),
    P("seed", 0, "", "default noise seed of a run", min=0, max=2**63 - 1),
    # The GIL passes between threads at most this often: the loop thread, woken
    # from its sleep, waits at most about this long for Zenoh's and the publisher's.
    P("switch_interval_us", 100.0, "us", "the interpreter's thread switch interval",
      min=1.0, max=1_000_000.0),
    # As ros2_control_node does by default. Needs CAP_SYS_NICE or root; refused, the
    # run goes on under the normal scheduler and logs a warning.
    P("realtime_priority", 50, "", "SCHED_FIFO priority of the loop (0: normal)", min=0,
      max=99),
    # A run whose log cannot be started (log disk full) is refused; "run_without_log": it
    # runs without one and says so (a vehicle that must move whatever the disk holds). A
    # log that fills up mid-run stops logging either way: control never stops for a disk.
    P("log_full", "refuse", "", "what a start does when its log cannot be written (disk "
      "full): refuse it, or run without a log", choices=("refuse", "run_without_log")),
)
_SCALARS = {s.name for s in TARGET_SETTINGS}
TARGET_KEYS = _SCALARS | {"listen", "connect", "autostart", "autostart_duration_s"}
_DEFAULT = {s.name: s.default for s in TARGET_SETTINGS}


@dataclass
class DaemonConfig:
    """Settings of a target, from ``--config FILE`` (TOML, table ``[target]``) and flags;
    the plain ones (types, bounds, defaults, meaning) are :data:`TARGET_SETTINGS`."""

    name: str = _DEFAULT["name"]
    listen: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    connect: list[str] = field(default_factory=list)
    mode: str = _DEFAULT["mode"]
    log_dir: str = _DEFAULT["log_dir"]
    autostart: str | None = None
    # how long the autostarted run lasts (s): None the model's duration, 0 until stopped
    autostart_duration_s: float | None = None
    telemetry_hz: float = _DEFAULT["telemetry_hz"]
    spin_us: float = _DEFAULT["spin_us"]
    max_overruns: int = _DEFAULT["max_overruns"]
    grace_ticks: int = _DEFAULT["grace_ticks"]
    overrun_action: str = _DEFAULT["overrun_action"]
    seed: int = _DEFAULT["seed"]
    switch_interval_us: float = _DEFAULT["switch_interval_us"]
    realtime_priority: int = _DEFAULT["realtime_priority"]
    log_full: str = _DEFAULT["log_full"]
    zenoh: dict[str, Any] = field(default_factory=dict)
    # [mavlink] table (see auvrig.target.mavlink); no "url": no MAVLink endpoint.
    mavlink: dict[str, Any] = field(default_factory=dict)
    # [[driver]] and [[channel]] tables (see auvrig.target.io); none: the whole
    # model runs on the target, vehicle included (pure simulation).
    drivers: list[dict[str, Any]] = field(default_factory=list)
    channels: list[dict[str, Any]] = field(default_factory=list)

    @classmethod
    def from_file(cls, path: str | Path) -> DaemonConfig:
        """Read a config file, or a shipped one by name (``sim-pool``); every setting is
        checked, a fault is one line naming the file, its line and the setting."""
        from importlib import resources

        shipped = resources.files("auvrig.target.configs").joinpath(f"{path}.toml")
        if not Path(path).exists() and shipped.is_file():
            path = str(shipped)
        doc = read_toml(path, "config")
        try:
            text = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            text = ""
        chk = TomlChecker(str(path), text, AuvrigError)
        chk.table(doc, "config", {"target", "zenoh", "mavlink", "driver", "channel"})
        # Every fault of the file at once (a user fixing one should not meet the next only
        # on the next start): each table is checked alone and its fault kept.
        faults: list[str] = []

        def checked(fn, *args, default=None):
            try:
                return fn(*args)
            except AuvrigError as exc:
                faults.append(str(exc))
                return default

        table = checked(chk.table, doc.get("target", {}), "[target]", TARGET_KEYS, "[target]",
                        default={})
        cfg = cls(**checked(chk.params, {k: v for k, v in table.items() if k in _SCALARS},
                            "[target]", TARGET_SETTINGS, "[target]", default={}))
        for key in ("listen", "connect"):
            if key in table:
                setattr(cfg, key, checked(chk.strings, table[key], f"[target] {key}", key,
                                          default=getattr(cfg, key)))
        if "autostart" in table:
            cfg.autostart = checked(chk.string, table["autostart"], "[target] autostart",
                                    "autostart")
        if "autostart_duration_s" in table:
            try:
                cfg.autostart_duration_s = check_duration(table["autostart_duration_s"])
            except AuvrigError as exc:
                faults.append(str(chk.err("[target]", str(exc), "autostart_duration_s")))
        cfg.zenoh = checked(chk.table, doc.get("zenoh", {}), "[zenoh]", None, "[zenoh]",
                            default={})
        cfg.mavlink = checked(chk.table, doc.get("mavlink", {}), "[mavlink]", None,
                              "[mavlink]", default={})
        drivers = checked(chk.tables, doc.get("driver", []), "[[driver]]", "[[driver]]",
                          default=[])
        if all([checked(check_driver_tables, [d], chk) for d in drivers]):
            cfg.drivers = checked(check_driver_tables, drivers, chk, default=[])  # names once
        cfg.channels = checked(chk.tables, doc.get("channel", []), "[[channel]]",
                               "[[channel]]", default=[])
        for c in cfg.channels:
            checked(Channel.from_table, c, chk)
        if len(faults) == 1:
            raise AuvrigError(faults[0])
        if faults:
            prefix = f"{path}:"
            raise AuvrigError(f"{path}: {len(faults)} faults: " + "; ".join(
                (f"line {f[len(prefix):]}" if f.startswith(prefix) else f) for f in faults))
        cfg.check()
        return cfg

    def zenoh_config(self):
        """The ``zenoh.Config`` this target's session opens with, assembled from the
        defaults, listen/connect and the ``[zenoh]`` table (one-line AuvrigError)."""
        return session_config(self.mode, self.listen, self.connect, self.zenoh)

    def check(self) -> None:
        """Every setting against its schema (flags and config alike): one-line AuvrigError."""
        if not isinstance(self.name, str) or not T.TARGET_NAME.fullmatch(self.name):
            raise AuvrigError(f"target name {self.name!r}: use 1-64 of A-Z a-z 0-9 _ -")
        chk = TomlChecker("", "", AuvrigError)
        values = chk.params({k: getattr(self, k) for k in _SCALARS}, "[target]", TARGET_SETTINGS)
        for k, v in values.items():
            setattr(self, k, v)
        for key in ("listen", "connect"):
            chk.strings(getattr(self, key), f"[target] {key}")
        if self.autostart is not None:
            chk.string(self.autostart, "[target] autostart")


def check_duration(value) -> float:
    """A run's length (s) from a request or a flag: 0 (until stopped) to 10^7."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            0.0 <= value <= 1e7):
        raise AuvrigError(f"duration_s must be a number of seconds from 0 (until stopped) "
                          f"to 1e7, got {value!r}")
    return float(value)
