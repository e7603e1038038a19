"""Zenoh session configuration shared by the target daemon and the host client.

Embedded default: peer mode on loopback, multicast scouting off, a short
lease (a dead peer is noticed within about 2 s) and connect retries with a
short back-off, so host and target find each other again after either
restarts. ``extra`` carries anything else of Zenoh's configuration (JSON5
paths such as ``transport/auth/usrpwd/user`` or ``transport/link/tls/...``),
which is how TLS and user/password authentication are switched on.
"""

from __future__ import annotations

import json
import re
from typing import Any

from .errors import AuvrigError, clip

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LEASE_MS = 1000
KEEP_ALIVE = 4  # keep-alives per lease
#: the longest setting handed to Zenoh (characters of its JSON): Zenoh's parser takes
#: about 80 bytes of memory per character (a 50 MB value: 4 GB), and no real setting
#: (an endpoint list, a certificate path, an ACL) is near this
MAX_SETTING_CHARS = 64 * 1024


def session_config(mode: str = "peer", listen: list[str] | None = None,
                   connect: list[str] | None = None, extra: dict[str, Any] | None = None):
    """A ``zenoh.Config`` for this project; raises AuvrigError for a bad setting."""
    import zenoh

    cfg = zenoh.Config()
    settings: dict[str, Any] = {
        "mode": mode,
        "scouting/multicast/enabled": False,
        "transport/link/tx/lease": LEASE_MS,
        "transport/link/tx/keep_alive": KEEP_ALIVE,
        "connect/timeout_ms": 1000,
        "connect/exit_on_failure": False,
        "connect/retry": {"period_init_ms": 100, "period_max_ms": 1000,
                          "period_increase_factor": 2},
    }
    if listen:
        settings["listen/endpoints"] = list(listen)
    if connect:
        settings["connect/endpoints"] = list(connect)
    # A table is set leaf by leaf: inserting it whole would replace that part of the
    # configuration (a [zenoh.transport...] table would drop the lease set above).
    settings.update(_paths(extra or {}))
    for path, value in settings.items():
        text = json.dumps(value)
        if len(text) > MAX_SETTING_CHARS:
            raise AuvrigError(f"zenoh setting '{clip(path)}': {len(text):,d} characters, "
                              f"more than any setting has (at most {MAX_SETTING_CHARS:,d})")
        try:
            cfg.insert_json5(path, text)
        except Exception as exc:  # zenoh.ZError: unknown key or bad value
            raise AuvrigError(f"zenoh setting '{clip(path)}' = {clip(repr(value))} refused: "
                              f"{clip(str(exc))}") from None
    return cfg


def authenticates(cfg) -> bool:
    """Whether a ``zenoh.Config``, as Zenoh will read it, makes peers prove who they are
    (user/password, public keys, or mutual TLS), however the settings were spelled: paths
    (``"transport/auth/usrpwd/user"``), nested tables (``[zenoh.transport.auth.usrpwd]``)
    or one table at ``"transport/auth"``. Called once at start-up."""
    def leaves(path: str) -> list[Any]:
        try:
            return list(_leaves(json.loads(cfg.get_json(path))))
        except Exception:  # a path this Zenoh does not have
            return []

    def given(path: str) -> bool:
        return any(v not in (None, "", False, [], {}) for v in leaves(path))

    def endpoint_mtls(path: str) -> bool:
        # an endpoint's own settings (``tls/host:port#...;enable_mtls=true``) count too
        return any(isinstance(v, str) and _MTLS.search(v.partition("#")[2])
                   for v in leaves(path))

    return (given("transport/auth") or given("transport/link/tls/enable_mtls")
            or endpoint_mtls("listen/endpoints") or endpoint_mtls("connect/endpoints"))


_MTLS = re.compile(r"(^|;)\s*enable_mtls\s*=\s*(true|1|yes)\s*(;|$)", re.IGNORECASE)


def _paths(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b/c": 1}}`` -> ``{"a/b/c": 1}``: nested tables as Zenoh paths."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}{str(key).strip('/')}"
        if isinstance(value, dict) and value:
            out.update(_paths(value, path + "/"))
        else:
            out[path] = value
    return out


def _leaves(value: Any):
    if isinstance(value, dict):
        for v in value.values():
            yield from _leaves(v)
    elif isinstance(value, list):
        for v in value:
            yield from _leaves(v)
    else:
        yield value


def open_session(cfg):
    import zenoh

    try:
        return zenoh.open(cfg)
    except Exception as exc:
        raise AuvrigError(f"cannot open a Zenoh session: {clip(str(exc))}") from None
