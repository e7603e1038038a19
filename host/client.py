"""The host's Python API to a target: ``Target`` (used by the CLI, scripts and campaigns).

    from auvrig.host.client import Target
    with Target("auv1", connect="tcp/127.0.0.1:7447") as t:
        t.load("paper-pool"); t.start()
        tick = t.set_params({"fin_ctrl.K": 1.5})   # the tick it took effect on
        t.watch(["heading_deg"], print, duration_s=5)
        t.stop(); t.pull(t.logs()[-1]["run"], "logs/")

Every call has a timeout; an unreachable target raises :class:`Unreachable`,
a refused request :class:`auvrig.shared.codec.RemoteError` with the target's
one-line reason.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from auvrig.shared import codec, replies
from auvrig.shared import topics as T
from auvrig.shared.errors import AuvrigError, clip
from auvrig.shared.model import load_model
from auvrig.shared.safefile import (
    check_regular_or_absent,
    make_folder,
    open_regular,
    sha256_of,
    write_regular,
)
from auvrig.shared.zconfig import DEFAULT_ENDPOINT, open_session, session_config

CHUNK_BYTES = 4 << 20
#: the largest log a pull takes, in bytes (4 GiB): hours of logging at 100 ticks/s, more
#: than any run; a target claiming more is broken or hostile (``max_bytes`` raises it)
MAX_PULL_BYTES = 4 << 30


class Unreachable(AuvrigError):
    """No target answered within the timeout."""


@dataclass(frozen=True)
class ParamLoad:
    """What ``param load`` did: the values set (at ``tick``; None when nothing
    runs or nothing changed) and the read-only ones it left as they were."""

    tick: int | None
    applied: dict[str, Any]
    skipped_read_only: list[str]


class Target:
    """A connection to one target (``auvrig/<name>/...``)."""

    def __init__(self, name: str = "auv1", connect: str | list[str] | None = DEFAULT_ENDPOINT,
                 timeout_s: float = 5.0, zenoh: dict[str, Any] | None = None,
                 mode: str = "peer", on_malformed: Callable[[str], None] | None = None):
        if not T.TARGET_NAME.fullmatch(name):
            raise AuvrigError(f"target name {name!r}: use 1-64 of A-Z a-z 0-9 _ -")
        self.name = name
        self.timeout_s = timeout_s
        endpoints = [connect] if isinstance(connect, str) else list(connect or [])
        self.endpoints = endpoints
        self.session = open_session(session_config(mode, None, endpoints, zenoh))
        self._answered_at = -1e9
        #: request key -> lines about rows of its replies left out as malformed (each
        #: once); ``on_malformed`` is also called with each
        self.left_out: dict[str, list[str]] = {}
        self._on_malformed = on_malformed

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        if self.session is not None:
            self.session.close()
            self.session = None

    # --- plumbing ----------------------------------------------------------------
    def _get(self, topic: str, request: dict | None, timeout_s: float | None) -> bytes:
        import zenoh

        timeout = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        payload = codec.encode(request or {})
        # A query only reaches queryables known when it is sent, so first wait
        # (up to the timeout) for the target's token; then send exactly once, as
        # requests such as start or a parameter set must not be repeated.
        if time.monotonic() - self._answered_at > 1.0:
            while not self.alive(min(0.3, max(0.05, deadline - time.monotonic()))):
                if time.monotonic() >= deadline:
                    raise self._unreachable(timeout)
                time.sleep(0.05)
        replies = self.session.get(T.key(self.name, topic), payload=payload,
                                   timeout=max(0.1, deadline - time.monotonic()),
                                   congestion_control=zenoh.CongestionControl.BLOCK)
        for reply in replies:
            if reply.ok is not None:
                self._answered_at = time.monotonic()
                return reply.ok.payload.to_bytes()
            raise AuvrigError(f"target '{self.name}': "
                              f"{clip(repr(reply.err.payload.to_bytes()))}")
        raise self._unreachable(timeout)

    def _unreachable(self, timeout: float) -> Unreachable:
        """Which of the two it is: nothing at the endpoint, or no target of this name."""
        where = clip(", ".join(map(str, self.endpoints))) or "the network"
        head = f"target '{self.name}' did not answer within {timeout:g} s"
        try:
            names = self.targets(0.5)
            info = self.session.info
            peers = list(info.peers_zid()) + list(info.routers_zid())
        except Exception:  # noqa: BLE001 (the session itself is gone: say the first)
            names, peers = [], []
        if names:
            return Unreachable(f"{head}: no target of that name at {where} (targets there: "
                               f"{', '.join(names)})")
        if not peers:
            return Unreachable(f"{head}: nothing is listening at {where} (or it refused "
                               "this host's credentials)")
        return Unreachable(f"{head}: {where} answers, but no target is there")

    def targets(self, timeout_s: float = 1.0) -> list[str]:
        """The names of the targets whose liveliness token this host sees, sorted."""
        replies = self.session.liveliness().get(T.key("*", "alive"), timeout=timeout_s)
        names = set()
        for r in replies:
            if r.ok is not None:
                parts = str(r.ok.key_expr).split("/")
                if len(parts) == 3 and T.TARGET_NAME.fullmatch(parts[1]):
                    names.add(parts[1])
        return sorted(names)

    def request(self, topic: str, request: dict | None = None,
                timeout_s: float | None = None) -> dict[str, Any]:
        """Send one query and return the reply object (``ok`` removed)."""
        with self._malformed(topic):
            reply = codec.decode_reply(self._get(topic, request, timeout_s))
        reply.pop("ok", None)
        return replies.check(topic, reply, self.name,
                             lambda line: self._left_out(topic, line))

    def _left_out(self, topic: str, line: str) -> None:
        lines = self.left_out.setdefault(topic, [])
        if line not in lines:
            lines.append(line)
            if self._on_malformed is not None:
                self._on_malformed(line)

    def blob(self, topic: str, request: dict) -> tuple[dict[str, Any], bytes]:
        """Send one query answered with a header and bytes; return both."""
        with self._malformed(topic):
            return codec.unpack_blob(self._get(topic, request, None))

    @contextlib.contextmanager
    def _malformed(self, topic: str):
        """A reply that is not one (not JSON, truncated) said as the target's fault."""
        try:
            yield
        except codec.CodecError as exc:
            raise replies.MalformedReply(f"target '{self.name}' sent a malformed reply to "
                                         f"{topic}: {exc}") from None

    def alive(self, timeout_s: float = 1.0) -> bool:
        """Whether the target's liveliness token is present."""
        replies = self.session.liveliness().get(T.key(self.name, "alive"), timeout=timeout_s)
        return any(r.ok is not None for r in replies)

    def wait_alive(self, timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.alive(0.3):
                return
            time.sleep(0.05)
        raise Unreachable(f"target '{self.name}' not seen within {timeout_s:g} s")

    # --- model, run ----------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        return self.request("q/status")

    def load(self, model: str | Path) -> dict[str, Any]:
        """Download a model (a file path or a preset name); it is validated locally first."""
        spec = load_model(model)
        return self.request("q/load", {"model_text": spec.source_text,
                                       "source": spec.source_name})

    def load_text(self, text: str, source: str = "<host>") -> dict[str, Any]:
        """Download model text as it is (validated by the target only)."""
        return self.request("q/load", {"model_text": text, "source": source})

    def start(self, seed: int | None = None, duration_s: float | None = None
              ) -> dict[str, Any]:
        """Start the loaded model; ``seed`` (default: the target's) seeds its noise;
        the run ends by itself after ``duration_s`` (default: the model's; 0: when
        stopped), its log closed and listed."""
        req: dict[str, Any] = {}
        if seed is not None:
            req["seed"] = int(seed)
        if duration_s is not None:
            req["duration_s"] = float(duration_s)
        return self.request("q/start", req)

    def stop(self) -> dict[str, Any]:
        return self.request("q/stop", timeout_s=max(self.timeout_s, 35.0))

    def signals(self) -> list[dict[str, Any]]:
        return self.request("q/signals")["signals"]

    # --- parameters ----------------------------------------------------------------
    def params(self) -> list[dict[str, Any]]:
        """Every parameter: ``name, value, min, max, units, tunable, doc``."""
        return self.request("q/params/list")["params"]

    def get(self, name: str) -> Any:
        for row in self.params():
            if row["name"] == name:
                return row["value"]
        raise AuvrigError(f"target '{self.name}' has no parameter '{name}'")

    def set_params(self, values: dict[str, Any]) -> int | None:
        """Set many values at once (all or none); returns the tick they took effect on."""
        return self.set(values)["tick"]

    def set(self, values: dict[str, Any], text: bool = False,
            model_sha256: str | None = None) -> dict[str, Any]:
        """Set many values at once (all or none), one request: names in any case, and with
        ``text`` values as command-line text the target parses by each parameter's type;
        with ``model_sha256``, only if the target's loaded model is that one (values
        made for a model: a tuning's). The target's answer: ``tick`` (None when nothing
        runs: from the next start) and ``values`` as it applied them (names as the model
        spells them, coerced)."""
        req: dict[str, Any] = {"values": values, "text": text}
        if model_sha256 is not None:
            req["model_sha256"] = model_sha256
        return self.request("q/params/set", req)

    def dump(self, path: str | Path) -> Path:
        """Write the running values to ``path``: TOML, MAVProxy ``.parm`` or ROS 2 YAML
        by its suffix (:mod:`auvrig.host.paramfiles`)."""
        from .paramfiles import file_format, render

        path = Path(path)
        text = render(self.params(), file_format(path), f"auvrig_{self.name}")
        write_regular(path, text.encode())
        return path

    def read_param_file(self, path: str | Path, rows: list[dict[str, Any]] | None = None
                        ) -> dict[str, Any]:
        """``{"block.param": value}`` from a parameter file of any of the formats."""
        from .paramfiles import read_file

        return read_file(path, rows or self.params())

    def diff(self, path: str | Path | None, rows: list[dict[str, Any]] | None = None,
             against_model: bool = False) -> list[dict[str, Any]]:
        """Parameters whose file value differs from the running one (``rows``: a fresh
        list); with ``path`` None and ``against_model``, the running values against the
        model's own (as loaded)."""
        from .paramfiles import equal

        rows = rows or self.params()
        running = {row["name"]: row["value"] for row in rows}
        if path is None:
            return [{"name": r["name"], "model": r.get("model_value"), "running": r["value"]}
                    for r in rows if not equal(r.get("model_value"), r["value"])]
        wanted = self.read_param_file(path, rows)
        out = []
        for name, value in wanted.items():
            if name not in running:
                out.append({"name": name, "file": value, "running": None})
            elif not equal(running[name], value):
                out.append({"name": name, "file": value, "running": running[name]})
        return out

    def load_params(self, path: str | Path) -> ParamLoad:
        """Apply a dump's values that differ from the running ones, in one atomic set.

        Read-only parameters are skipped (a dump holds them too) and reported as
        such; names the target does not know are sent, so the target refuses the
        set whole.
        """
        rows = self.params()
        read_only = {row["name"] for row in rows if not row["tunable"]}
        diffs = self.diff(path, rows)
        applied = {d["name"]: d["file"] for d in diffs if d["name"] not in read_only}
        skipped = [d["name"] for d in diffs if d["name"] in read_only]
        tick = self.set_params(applied) if applied else None
        return ParamLoad(tick=tick, applied=applied, skipped_read_only=skipped)

    # --- live signals --------------------------------------------------------------
    def watch(self, signals: list[str], callback: Callable[[dict[str, Any]], None],
              duration_s: float | None = None, stop: threading.Event | None = None) -> int:
        """Call ``callback({tick, t_s, signals})`` for each telemetry sample, filtered.

        Runs until ``duration_s`` has passed or ``stop`` is set; returns how many samples
        were dropped as malformed (not JSON, or not of the telemetry's shape).
        """
        wanted = set(signals)
        dropped = [0]

        def on_sample(sample):
            try:
                msg = codec.decode(sample.payload.to_bytes())
            except codec.CodecError:
                msg = None
            if not replies.is_telemetry(msg):
                dropped[0] += 1
                return
            sig = msg["signals"]
            if wanted and not wanted & set(sig):
                return
            msg["signals"] = {k: v for k, v in sig.items() if not wanted or k in wanted}
            callback(msg)

        sub = self.session.declare_subscriber(T.key(self.name, "telemetry"), on_sample)
        try:
            end = None if duration_s is None else time.monotonic() + duration_s
            stop = stop or threading.Event()
            while not stop.is_set() and (end is None or time.monotonic() < end):
                stop.wait(0.05)
        finally:
            sub.undeclare()
        return dropped[0]

    # --- scopes ----------------------------------------------------------------------
    def scopes(self) -> list[dict[str, Any]]:
        """The target's scopes: definition, ``state``, ``captures`` kept, ``last`` header."""
        return self.request("q/scopes/list")["scopes"]

    def scope_add(self, name: str, signals: list[str] | str, trigger: str, pre: int = 0,
                  post: int = 1, decimate: int = 1, mode: str = "single",
                  keep: int | None = None, armed: bool = True) -> dict[str, Any]:
        """Define a scope on the loaded model (see :mod:`auvrig.shared.scopes`); it samples
        from the next tick when a run is going and ``armed``. ``{scope, state}``."""
        table: dict[str, Any] = {"name": name, "signals": signals, "trigger": trigger,
                                 "pre": pre, "post": post, "decimate": decimate, "mode": mode,
                                 "armed": armed}
        if keep is not None:
            table["keep"] = keep
        return self.request("q/scopes/add", {"scope": table})

    def scope_remove(self, name: str) -> None:
        self.request("q/scopes/remove", {"name": name})

    def scope_arm(self, name: str) -> str:
        """Arm a scope (held or disarmed: a new capture); its state after."""
        return self.request("q/scopes/arm", {"name": name})["state"]

    def scope_disarm(self, name: str) -> str:
        return self.request("q/scopes/disarm", {"name": name})["state"]

    def scope_trigger(self, name: str) -> str:
        """Trigger an armed scope now (any trigger kind); its state after."""
        return self.request("q/scopes/trigger", {"name": name})["state"]

    def scope_get(self, name: str, seq: int | None = None):
        """A kept capture of ``name`` (the last, or number ``seq``) as a
        :class:`~auvrig.shared.scopes.Capture`, exact."""
        from auvrig.shared.scopes import Capture

        req: dict[str, Any] = {"name": name}
        if seq is not None:
            req["seq"] = int(seq)
        head, data = self.blob("q/scopes/get", req)
        return Capture.from_bytes(head, data)

    def wait_capture(self, name: str, timeout_s: float = 10.0, after_seq: int = 0):
        """Wait until ``name`` has a capture numbered above ``after_seq``; return it."""
        deadline = time.monotonic() + timeout_s
        while True:
            row = next((r for r in self.scopes() if r["name"] == name), None)
            if row is None:
                raise AuvrigError(f"target '{self.name}' has no scope '{name}'")
            if row["seqs"] and row["seqs"][-1] > after_seq:
                return self.scope_get(name, row["seqs"][-1])
            if time.monotonic() >= deadline:
                raise AuvrigError(f"scope '{name}' captured nothing within {timeout_s:g} s "
                                  f"(state: {row['state']})")
            time.sleep(0.05)

    # --- logs ------------------------------------------------------------------------
    def mission(self, mission_type: int = 0) -> list[dict[str, Any]]:
        """The items the target holds of ``mission_type`` (0 mission, item 0 home; 1
        fence; 2 rally): ``frame, command, x, y, z, param1..param4, autocontinue``."""
        return self.request("q/mission/get", {"mission_type": mission_type})["items"]

    def set_mission(self, items: list[dict[str, Any]], mission_type: int = 0
                    ) -> dict[str, Any]:
        """Replace the target's list of ``mission_type`` with ``items`` (checked whole;
        a mission's item 0 is home, which the target keeps its own): ``{mission_type,
        count}``."""
        return self.request("q/mission/set", {"items": items, "mission_type": mission_type})

    def clear_mission(self, mission_type: int = 0) -> dict[str, Any]:
        """Empty the target's list of ``mission_type``."""
        return self.request("q/mission/clear", {"mission_type": mission_type})

    def logs(self) -> list[dict[str, Any]]:
        """The target's runs: ``run, model, start, stop, size, sha256``."""
        return self.request("q/logs/list")["runs"]

    def erase_logs(self) -> int:
        """Delete every closed run's log on the target (never the open one); how many."""
        return self.request("q/logs/erase")["erased"]

    def read_chunk(self, run: str, offset: int, length: int) -> tuple[dict, bytes]:
        return self.blob("q/logs/read", {"run": run, "offset": offset, "length": length})

    def pull(self, run: str, out_dir: str | Path = ".", progress=None,
             chunk_bytes: int = CHUNK_BYTES, max_bytes: int = MAX_PULL_BYTES) -> Path:
        """Download a closed run's log into ``out_dir/<run>.mcap``, its manifest beside it
        (``<run>.json``).

        Resumes a ``.part`` file left by an interrupted pull, verifies the
        SHA-256 from the manifest, and renames to the final name only then.
        The size the target states is checked first: over ``max_bytes`` (bytes) or over
        the output folder's free space, nothing is pulled; a target that sends more than
        it stated is refused. The log, its ``.part`` and its manifest are written only as
        regular files, never through a symbolic link (checked before a byte is fetched).
        ``progress(done_bytes, total_bytes)`` is called after each chunk.
        """
        if not isinstance(run, str) or not T.RUN_ID.fullmatch(run) or ".." in run:
            raise AuvrigError(f"bad run id {clip(repr(run))}: a run id is a plain file name")
        entry = next((r for r in self.logs() if r["run"] == run), None)
        if entry is None:
            raise AuvrigError(f"target '{self.name}' has no run '{run}'")
        if entry.get("stop") is None or not entry.get("sha256"):
            raise AuvrigError(f"run '{run}' is still being written; stop it first")
        size = entry["size"]  # a whole number >= 0 (replies.LOG_ROW)
        if size > max_bytes:
            raise AuvrigError(f"run '{run}': the target states {size:,d} bytes, over the "
                              f"pull limit of {max_bytes:,d} bytes; nothing pulled")
        out_dir = make_folder(out_dir, "pull into")
        final = out_dir / f"{run}.mcap"
        part = final.with_name(final.name + ".part")
        manifest = final.with_suffix(".json")
        # Each path refused now if it is a link, a folder or a FIFO: before a long download,
        # not after it (open_regular checks each again when it is opened).
        here = check_regular_or_absent(final)
        check_regular_or_absent(manifest)
        done = os.lstat(part).st_size if check_regular_or_absent(part) else 0
        text = json.dumps(entry, indent=1).encode()
        if here:
            with open_regular(final, "rb") as fh:
                same = os.fstat(fh.fileno()).st_size == size and sha256_of(fh) == entry["sha256"]
            if same:
                self.skipped = True  # already here and verified
                if not manifest.exists():
                    write_regular(manifest, text)
                return final
        self.skipped = False
        if done > size:
            done = 0  # longer than the log, so not a start of it: truncated when opened
        free = shutil.disk_usage(out_dir).free
        if size - done > free:
            raise AuvrigError(f"run '{run}': {size - done:,d} bytes to pull, {out_dir} has "
                              f"{free:,d} bytes free; nothing pulled")
        with open_regular(part, "a+b", truncate=done == 0) as fh:
            done = os.fstat(fh.fileno()).st_size  # as opened (it may have changed)
            try:
                while done < size:
                    want = min(chunk_bytes, size - done)
                    meta, data = self.read_chunk(run, done, want)
                    if meta.get("offset") != done or not data:
                        raise AuvrigError(f"run '{run}': bad chunk at offset {done}")
                    if len(data) > want:  # past what it stated: refused, never written
                        raise AuvrigError(f"run '{run}': the target sent {len(data):,d} "
                                          f"bytes at offset {done:,d} where {want:,d} were "
                                          f"asked for, beyond the {size:,d} it stated; "
                                          "refusing")
                    fh.write(data)
                    done += len(data)
                    if progress is not None:
                        progress(done, size)
            except BaseException:
                if done == 0:  # nothing to resume from: leave nothing behind
                    part.unlink(missing_ok=True)
                raise
            fh.flush()
            os.fsync(fh.fileno())
            good = sha256_of(fh) == entry["sha256"]
        if not good:
            part.unlink()
            raise AuvrigError(f"run '{run}': SHA-256 mismatch after download (removed); "
                              "pull again")
        check_regular_or_absent(final)  # a link or folder put there meanwhile
        try:
            part.replace(final)  # rename(2) replaces a name, never writes through a link
        except OSError as exc:
            raise AuvrigError(f"cannot rename {part} to {final}: {exc.strerror}") from None
        # The manifest comes with the log: what it is, and its SHA-256 to check it again.
        write_regular(manifest, text)
        return final

    def closed_runs(self) -> list[dict[str, Any]]:
        """The target's runs whose logs are complete, oldest first."""
        return [r for r in self.logs()
                if isinstance(r, dict) and r.get("stop") is not None and r.get("sha256")]

