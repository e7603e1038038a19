"""Fault suite: hostile peers and broken parts against the real daemon on loopback.

Each row is one fault, what it must not do, and what was measured:

- host killed mid-watch and mid-pull: the target runs on at rate; the pull resumes;
- daemon SIGKILL mid-run: ticks lost at the end; the run recovered, listed closed,
  pullable with its SHA-256 verified;
- full log disk (a file-size limit): control kept at rate, the fault said in words,
  the run closed and pullable;
- compass garbage (random bytes, bad checksums) and silence: no bad sentence
  accepted; stale and failsafe within the channel's timeout;
- an unauthenticated Zenoh host, an unsigned MAVLink sender, a wildcard command
  query: nothing read, nothing changed;
- floods of malformed Zenoh requests and MAVLink datagrams: overruns against an idle
  window of the same run, every request answered;
- devices, FIFOs, over-long names and deeply nested settings files given to the CLI:
  each refused in one line within seconds;
- a wrongly signed frame with a timestamp near 2^48 on the ground station's stream
  (from another port and from its own): the station's next signed set still applies;
- Zenoh credentials written as nested TOML tables: an unsigned MAVLink endpoint beside
  them is refused at boot, and a host without them gets nothing;
- a full log disk at boot: the daemon boots, says "log disk full" in one line and
  refuses a start in one line;
- a hostile target's malformed replies (lists that are not lists, sizes that are
  text, rows without names): each command refused in one line.

Run: ``python benchmarks/faults.py [--json FILE]`` (about two minutes on 2 cores).
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1] / "tests"))
from _daemon import BenchDaemon, model_at_rate  # noqa: E402
from _report import parser, write_json  # noqa: E402

from auvrig.host.client import Target, Unreachable  # noqa: E402
from auvrig.shared import codec  # noqa: E402
from auvrig.shared.zconfig import open_session, session_config  # noqa: E402
from hostile_target import HONEST, HostileTarget  # noqa: E402

AUVRIG = str(Path(sys.executable).with_name("auvrig"))
POOL = ("--autostart", "paper-pool", "--duration", "0")


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _rate(t: Target, seconds: float = 1.0) -> tuple[float, int]:
    """Ticks per second over ``seconds``, and overruns meanwhile."""
    a = t.status()
    time.sleep(seconds)
    b = t.status()
    return (b["ticks"] - a["ticks"]) / seconds, b["overruns"] - a["overruns"]


def _row(fault: str, ok: bool, detail: str, **figures) -> dict:
    return {"fault": fault, "result": "survived" if ok else "FAILED", "detail": detail,
            **figures}


def host_killed_mid_watch() -> dict:
    with BenchDaemon(args=POOL) as d:
        watcher = subprocess.Popen([AUVRIG, "--connect", d.endpoint, "watch", "heading_deg",
                                    "--duration", "30"], stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL)
        time.sleep(2.0)
        watcher.kill()
        watcher.wait()
        rate, overruns = _rate(d.client, 1.5)
        st = d.client.status()
    ok = st["state"] == "running" and rate > 95
    return _row("host killed mid-watch", ok, f"target at {rate:.0f} ticks/s after",
                ticks_per_s=rate, overruns=overruns)


PULL_CHILD = """
import sys, time
from auvrig.host.client import Target
t = Target("auv1", sys.argv[1], 20.0)
t.pull(sys.argv[2], sys.argv[3], progress=lambda done, total: time.sleep(0.02),
       chunk_bytes=8192)
"""


def host_killed_mid_pull() -> dict:
    with BenchDaemon(config=None) as d:
        t = d.client
        t.load_text(model_at_rate("paper-pool", 1000.0), "pool-1khz.toml")
        run = t.start(duration_s=6.0)["run"]
        while t.status()["state"] == "running":
            time.sleep(0.2)
        out = Path(d.tmp.name) / "pulled"
        child = subprocess.Popen([sys.executable, "-c", PULL_CHILD, d.endpoint, run, str(out)])
        part = out / f"{run}.mcap.part"
        deadline = time.monotonic() + 20
        while (not part.exists() or part.stat().st_size < 64 << 10) \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        child.kill()
        child.wait()
        had = part.stat().st_size if part.exists() else 0
        path = t.pull(run, out)
        entry = {r["run"]: r for r in t.logs()}[run]
        ok = 0 < had < entry["size"] and _sha(path) == entry["sha256"]
        rate, _ = _rate(t, 0.2) if t.status()["state"] == "running" else (0.0, 0)
    return _row("host killed mid-pull", ok, f"resumed from {had} of {entry['size']} bytes, "
                "SHA-256 verified", resumed_from=had, size=entry["size"])


def daemon_killed_mid_run() -> dict:
    d = BenchDaemon(args=POOL)
    log_dir, port = d.log_dir, d.port
    keep = tempfile.TemporaryDirectory(prefix="auvrig-faults-")
    try:
        t = d.client
        while t.status()["ticks"] < 500:
            time.sleep(0.05)
        run = t.status()["run"]
        time.sleep(0.3)
        at_kill = t.status()["ticks"]
        d.kill()
        d2 = BenchDaemon(log_dir=str(log_dir), port=port)
        try:
            entry = {r["run"]: r for r in d2.client.logs()}[run]
            path = d2.client.pull(run, keep.name)
            ok = (entry["stop_reason"] == "target killed" and entry["sha256"] == _sha(path))
            lost = at_kill - (entry["ticks"] or 0)
        finally:
            d2.close()
    finally:
        d.close()
        keep.cleanup()
    return _row("daemon SIGKILL mid-run", ok and lost < 200,
                f"recovered closed ({entry['stop_reason']}), {lost} ticks lost at the end, "
                "pulled, SHA-256 verified", ticks_lost=lost)


def full_log_disk() -> dict:
    with BenchDaemon(args=POOL, fsize_limit=64_000) as d:
        t = d.client
        deadline = time.monotonic() + 30
        while (st := t.status()).get("logging", True) and time.monotonic() < deadline:
            time.sleep(0.1)
        rate, overruns = _rate(t, 1.5)
        run = t.stop()["run"]
        entry = {r["run"]: r for r in t.logs()}[run]
        path = t.pull(run, Path(d.tmp.name) / "pulled")
        ok = (not st.get("logging", True) and rate > 95 and entry["stop"] is not None
              and _sha(path) == entry["sha256"])
    return _row("full log disk", ok, f"control at {rate:.0f} ticks/s; status: "
                f"{st.get('log_error')}; run closed, pulled", ticks_per_s=rate,
                overruns=overruns)


def compass_garbage() -> dict:
    from auvrig.drivers.compass import SerialCompass
    from auvrig.drivers.nmea import make_sentence

    master, slave = os.openpty()
    import tty

    tty.setraw(slave)
    drv = SerialCompass("c", {"port": os.ttyname(slave), "baud": 115200})
    rng = random.Random(7)
    seen, bad_sent = set(), 0
    with drv:
        drv.start()
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            os.write(master, make_sentence("HCHDT,100.0,T"))
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120)))
            wrong = make_sentence("HCHDT,270.0,T")
            wrong = wrong[:-4] + b"00\r\n"  # a checksum that does not match
            os.write(master, junk + wrong + b"$HCHDT,333.3,T*ZZ\r\n" + b"x" * 300 + b"\r\n")
            bad_sent += 3
            r = drv.read()
            if r.valid:
                seen.add(round(r.value, 1))
            time.sleep(0.01)
        count = drv.read().count
    os.close(master)
    os.close(slave)
    ok = seen == {100.0} and count > 50
    return _row("compass garbage", ok, f"{count} good sentences read, {bad_sent} bad ones "
                f"sent, headings accepted: {sorted(seen)}", good=count, bad_sent=bad_sent)


def compass_silence() -> dict:
    import tomllib
    from importlib import resources

    from auvrig.shared.model import Engine, load_model
    from auvrig.target.clock import MonotonicClock
    from auvrig.target.io import DriverIO
    from auvrig.target.loop import Loop

    cfg = tomllib.loads(resources.files("auvrig.target.configs")
                        .joinpath("sim-pool.toml").read_text())
    spec = load_model("paper-pool")
    ctrl = Engine(spec, side="controller")
    events = []
    io = DriverIO(spec, ctrl, cfg["driver"], cfg["channel"],
                  on_event=lambda k, t, kind, d: events.append((k, kind)))
    io.open()
    io.start()
    loop = Loop(ctrl, MonotonicClock(spec.rate_hz), None, io=io)
    loop.run(100)
    io.drivers["compass"].unplug()
    loop.run(150)
    io.stop()
    io.close()
    timeout = next(c.timeout_s for c in io.channels if c.signal == "heading_deg")
    stale = next((k for k, kind in events if kind == "stale"), None)
    fail = next((k for k, kind in events if kind == "failsafe_on"), None)
    ok = stale is not None and fail is not None and (fail - 100) / spec.rate_hz <= timeout + 0.1
    lat = None if fail is None else (fail - 100) / spec.rate_hz
    return _row("compass silence", ok, f"stale and failsafe {lat} s after the line went "
                f"quiet (timeout {timeout} s)", failsafe_after_s=lat, timeout_s=timeout)


AUTH = """[target]
name = "auv1"
[zenoh]
"transport/auth/usrpwd/user" = "auv"
"transport/auth/usrpwd/password" = "target-secret"
"transport/auth/usrpwd/dictionary_file" = "{users}"
"""


def unauthenticated_zenoh() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        users = Path(tmp) / "users.txt"
        users.write_text("auv:target-secret\noperator:op-secret\n")
        good = {"transport/auth/usrpwd/user": "operator",
                "transport/auth/usrpwd/password": "op-secret"}
        with BenchDaemon(config=AUTH.format(users=users), args=POOL, zenoh=good) as d:
            before = d.client.get("fin_ctrl.K")
            refused = 0
            for creds in ({}, {"transport/auth/usrpwd/user": "operator",
                               "transport/auth/usrpwd/password": "wrong"}):
                with Target("auv1", d.endpoint, 1.5, zenoh=creds) as t:
                    for call in (t.status, lambda t=t: t.set_params({"fin_ctrl.K": 0.5}),
                                 t.logs):
                        try:
                            call()
                        except Unreachable:
                            refused += 1
            after = d.client.status()
            ok = (refused == 6 and d.client.get("fin_ctrl.K") == before
                  and after["state"] == "running")
    return _row("unauthenticated Zenoh", ok, f"{refused} of 6 requests got nothing; "
                "nothing changed", refused=refused)


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _gcs(port: int):
    from pymavlink.dialects.v20 import common

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(5.0)
    _, peer = sock.recvfrom(65535)  # the target's first datagram: its address

    class Out:
        def write(self, buf):
            sock.sendto(buf, peer)

    return sock, peer, common.MAVLink(Out(), srcSystem=255, srcComponent=190)


def unsigned_mavlink() -> dict:
    port = _udp_port()
    config = f'[mavlink]\nurl = "udpout:127.0.0.1:{port}"\nsigning_passphrase = "faults-pass"\n'
    with BenchDaemon(config=config, args=POOL) as d:
        t = d.client
        t.stop()
        t.start(duration_s=0)
        sock, _, mav = _gcs(port)
        try:
            mav.param_set_send(1, 1, b"FIN_CTRL_K", 0.25, 9)
            mav.log_erase_send(1, 1)
            mav.log_request_list_send(1, 1, 0, 0xFFFF)
            mav.log_request_data_send(1, 1, 1, 0, 4096)
            # a mission upload, a clear and a mode change: state changes too
            mav.mission_count_send(1, 1, 3, 0)
            mav.mission_clear_all_send(1, 1, 0)
            mav.set_mode_send(1, 1, 3)  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO
            time.sleep(1.5)
        finally:
            sock.close()
        st = t.status()
        counts = st["mavlink"]
        closed = [r for r in t.logs() if r.get("stop")]
        ok = (t.get("fin_ctrl.K") == 2.0 and len(closed) == 1 and counts["unsigned_rejected"] >= 7
              and st["mode"] == "MANUAL" and st["mission_items"] == 0)
    return _row("unsigned MAVLink", ok, f"{counts['unsigned_rejected']} unsigned messages "
                "ignored; nothing set, read or erased, no mission uploaded or cleared, the "
                "mode unchanged", rejected=counts["unsigned_rejected"])


def wildcard_query() -> dict:
    with BenchDaemon(args=POOL) as d:
        before = d.client.status()
        s = open_session(session_config("peer", None, [d.endpoint]))
        try:
            time.sleep(0.5)
            replies = list(s.get("auvrig/**", payload=b"{}", timeout=3.0))
        finally:
            s.close()
        refused = 0
        for r in replies:
            body = r.ok.payload.to_bytes() if r.ok is not None else b""
            try:
                refused += codec.decode(body).get("ok") is False
            except codec.CodecError:  # a blob (log read): its header says
                n = int.from_bytes(body[:4], "big")
                refused += json.loads(body[4:4 + n]).get("ok") is False
        after = d.client.status()
        ok = refused == len(replies) > 0 and after["run"] == before["run"] \
            and after["state"] == "running"
    return _row("wildcard command query", ok, f"{refused} of {len(replies)} replies are "
                "refusals; the run goes on", replies=len(replies))


def floods() -> dict:
    port = _udp_port()
    config = f'[mavlink]\nurl = "udpout:127.0.0.1:{port}"\n'
    rng = random.Random(3)
    with BenchDaemon(config=config) as d:
        t = d.client
        t.load_text(model_at_rate("paper-pool", 500.0), "pool-500hz.toml")
        t.start(duration_s=0)
        time.sleep(1.0)
        _, idle_overruns = _rate(t, 4.0)
        sock, peer, _ = _gcs(port)
        s = open_session(session_config("peer", None, [d.endpoint]))
        answered, sent_z, stop = [0], [0], threading.Event()

        def zenoh_flood():
            keys = [f"auvrig/auv1/{k}" for k in ("q/params/set", "q/load", "q/logs/read",
                                                   "q/start", "q/signals")]
            while not stop.is_set():
                junk = rng.choice([b"{", b"[]", b'{"values": {"a": 1e999}}', b"\xff" * 64,
                                   b'{"model_text": "[model"}', b'{"offset": -1}'])
                for _ in s.get(rng.choice(keys), payload=junk, timeout=2.0):
                    answered[0] += 1
                sent_z[0] += 1

        th = threading.Thread(target=zenoh_flood)
        th.start()
        a = t.status()
        sent_m, end = 0, time.monotonic() + 4.0
        while time.monotonic() < end:
            sock.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280))), peer)
            sock.sendto(b"\xfd" * 1400, peer)
            sent_m += 2
            time.sleep(0.002)
        b = t.status()
        stop.set()
        th.join(10)
        s.close()
        sock.close()
        flood_overruns = b["overruns"] - a["overruns"]
        rate = (b["ticks"] - a["ticks"]) / 4.0
        ok = answered[0] == sent_z[0] and rate > 475 and flood_overruns <= idle_overruns + 5
    return _row("floods of malformed requests", ok,
                f"{sent_z[0]} Zenoh requests ({answered[0]} answered) and {sent_m} MAVLink "
                f"datagrams in 4 s at 500 Hz: {flood_overruns} overruns (idle: "
                f"{idle_overruns}), {rate:.0f} ticks/s", zenoh_requests=sent_z[0],
                mavlink_datagrams=sent_m, overruns_flood=flood_overruns,
                overruns_idle=idle_overruns, ticks_per_s=rate)


def crafted_paths() -> dict:
    """Devices, FIFOs, an over-long name and a deeply nested settings file as the CLI's
    inputs and outputs: each refused in one line within seconds (none hangs, none is
    taken as done)."""
    with tempfile.TemporaryDirectory(prefix="auvrig-faults-") as tmp:
        fifo = Path(tmp) / "fifo"
        os.mkfifo(fifo)
        deep = Path(tmp) / "deep.toml"
        deep.write_text("[zenoh]\na = " + "{b = " * 400 + "1" + "}" * 400 + "\n")
        cases = [
            ("sim", "paper", "--duration", "1", "--out", "/dev/full"),
            ("sim", "paper", "--duration", "1", "--out", str(fifo)),
            ("sim", "paper", "--duration", "1", "--out", str(Path(tmp) / ("n" * 300))),
            ("sysid", "compare", "--model", "paper", "--measured", "/dev/zero"),
            ("sysid", "import-log", "/dev/zero", "--out", str(Path(tmp) / "o.csv")),
            ("--zenoh-config", str(deep), "--connect", "tcp/127.0.0.1:1", "status"),
            ("report", ""),
        ]
        worst, bad = 0.0, []
        for args in cases:
            t0 = time.monotonic()
            try:
                r = subprocess.run([AUVRIG, *args], capture_output=True, text=True, timeout=20)
            except subprocess.TimeoutExpired:
                bad.append(f"{args[0]} {args[-1][:20]}: hung")
                continue
            took = time.monotonic() - t0
            worst = max(worst, took)
            lines = r.stderr.strip().splitlines()
            if r.returncode == 0 or len(lines) != 1 or "internal error" in r.stderr:
                bad.append(f"{' '.join(args)[:60]}: rc {r.returncode}, {len(lines)} lines")
    return _row("crafted paths and files", not bad and worst < 5.0,
                f"{len(cases) - len(bad)} of {len(cases)} refused in one line, the slowest "
                f"in {worst:.1f} s" + (f"; {'; '.join(bad)}" if bad else ""),
                worst_s=worst)


def keyless_timestamp_frame() -> dict:
    """A frame on the station's stream, signed with a guessed key and stamped 2^48-2, once
    from another port and once from the station's own: its next signed set applies."""
    import hashlib

    from pymavlink.dialects.v20 import common

    port, passphrase = _udp_port(), "faults-pass"
    config = f'[mavlink]\nurl = "udpout:127.0.0.1:{port}"\nsigning_passphrase = "{passphrase}"\n'
    with BenchDaemon(config=config, args=POOL) as d:
        sock, peer, mav = _gcs(port)
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            mav.signing.secret_key = hashlib.sha256(passphrase.encode()).digest()
            mav.signing.sign_outgoing, mav.signing.link_id = True, 1
            mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
            frames = []

            class Keep:
                def write(self, buf):
                    frames.append(bytes(buf))

            forged = common.MAVLink(Keep(), srcSystem=255, srcComponent=190)
            forged.signing.secret_key = hashlib.sha256(b"a guess").digest()
            forged.signing.sign_outgoing, forged.signing.link_id = True, 1
            forged.signing.timestamp = 2**48 - 2
            forged.param_set_send(1, 1, b"FIN_CTRL_K", 0.5, 9)
            attacker.sendto(frames[-1], peer)
            sock.sendto(frames[-1], peer)
            time.sleep(0.5)
            mav.param_set_send(1, 1, b"FIN_CTRL_K", 1.25, 9)
            deadline = time.monotonic() + 5
            while d.client.get("fin_ctrl.K") != 1.25 and time.monotonic() < deadline:
                time.sleep(0.1)
        finally:
            sock.close()
            attacker.close()
        value, counts = d.client.get("fin_ctrl.K"), d.client.status()["mavlink"]
    ok = value == 1.25 and counts["bad_signatures"] >= 1
    return _row("keyless far-ahead timestamp", ok, f"the station's signed set applied "
                f"(fin_ctrl.K = {value}); {counts['bad_signatures']} bad signatures ignored",
                bad_signatures=counts["bad_signatures"])


NESTED_AUTH = """[zenoh.transport.auth.usrpwd]
user = "auv"
password = "target-secret"
dictionary_file = "{users}"
"""


def nested_toml_auth() -> dict:
    """Credentials as nested tables: as binding as paths, for both checks."""
    with tempfile.TemporaryDirectory() as tmp:
        users = Path(tmp) / "users.txt"
        users.write_text("auv:target-secret\noperator:op-secret\n")
        cfg = Path(tmp) / "t.toml"
        cfg.write_text(NESTED_AUTH.format(users=users)
                       + f'[mavlink]\nurl = "udpout:127.0.0.1:{_udp_port()}"\n')
        r = subprocess.run([AUVRIG, "target", "serve", "--config", str(cfg), "--log-dir",
                            str(Path(tmp) / "logs")], capture_output=True, text=True,
                           timeout=60)
        refused_boot = (r.returncode == 1 and r.stderr.count("\n") == 1
                        and "signing_passphrase" in r.stderr)
        good = {"transport/auth/usrpwd/user": "operator",
                "transport/auth/usrpwd/password": "op-secret"}
        with BenchDaemon(config=NESTED_AUTH.format(users=users), args=POOL, zenoh=good) as d:
            got = 0
            with Target("auv1", d.endpoint, 1.5) as t:
                for call in (t.status, t.logs, lambda: t.set_params({"fin_ctrl.K": 0.5})):
                    try:
                        call()
                        got += 1
                    except Unreachable:
                        pass
            unchanged = d.client.get("fin_ctrl.K") == 2.0
    ok = refused_boot and got == 0 and unchanged
    return _row("nested-table Zenoh credentials", ok,
                f"unsigned MAVLink beside them refused at boot ({r.stderr.strip()[:60]}...); "
                f"{3 - got} of 3 requests without credentials got nothing")


def full_disk_at_boot() -> dict:
    """The log disk full before the first run: boot, say so, refuse a start, in one line."""
    no_shm = "[zenoh.transport.shared_memory]\nenabled = false\n"
    with BenchDaemon(config=no_shm, args=("--autostart", "paper-pool"),
                     fsize_limit=1000) as d:
        deadline = time.monotonic() + 20
        while "log_error" not in (st := d.client.status()) and time.monotonic() < deadline:
            time.sleep(0.1)
        r = subprocess.run([AUVRIG, "--connect", d.endpoint, "--timeout", "20", "start"],
                           capture_output=True, text=True, timeout=60)
        alive = d.proc.poll() is None and d.client.status()["state"] == "loaded"
    said = str(st.get("log_error"))
    ok = (alive and "log disk full" in said and r.returncode == 1
          and r.stderr.count("\n") == 1 and "log disk full" in r.stderr)
    return _row("full log disk at boot", ok, "booted and serving; status and start say "
                f"'log disk full' in one line each (start: exit {r.returncode})")


def hostile_target_replies() -> dict:
    """A peer holding a target's token and answering its keys with malformed replies: a
    reply of the wrong shape is an error (exit 1), a malformed row of a list is left out
    with a warning and the rest shown (exit 0; ``pull --all`` counts it skipped)."""
    row = HONEST["q/logs/list"]["runs"][0]
    cases = [(["logs", "list"], {"q/logs/list": {"runs": 5}}, 1),
             (["logs", "list"], {"q/logs/list": {"runs": [{**row, "size": "big"}, row]}}, 0),
             (["logs", "pull", "--all"], {"q/logs/list": {"runs": [{**row, "run": None}]}}, 1),
             (["param", "list"], {"q/params/list": {"params": [{"value": 1}]}}, 0),
             (["status"], {"q/status": {"state": 5}}, 1),
             (["scope", "list"], {"q/scopes/list": {"scopes": "x"}}, 1),
             (["stop"], {"q/stop": b"[1, 2]"}, 1)]
    bad, worst = [], 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for args, replies, rc in cases:
            with HostileTarget(replies) as h:
                s0 = time.monotonic()
                r = subprocess.run([AUVRIG, "--connect", h.endpoint, *args,
                                    *(["--out", tmp] if "pull" in args else [])],
                                   capture_output=True, text=True, timeout=60)
                worst = max(worst, time.monotonic() - s0)
            lines = r.stderr.strip().splitlines()
            said = all(ln.startswith(("auvrig: error: ", "auvrig: warning: ")) for ln in lines)
            if r.returncode != rc or not lines or not said or "malformed" not in r.stderr:
                bad.append(f"{' '.join(args)}: rc {r.returncode}, {r.stderr.strip()[:80]}")
    return _row("hostile target's replies", not bad,
                f"{len(cases) - len(bad)} of {len(cases)} commands said what is malformed "
                f"(an error, or a row left out with a warning), the slowest in {worst:.1f} s"
                + (f"; {'; '.join(bad)}" if bad else ""), worst_s=worst)


SCENARIOS = (host_killed_mid_watch, host_killed_mid_pull, daemon_killed_mid_run, full_log_disk,
             compass_garbage, compass_silence, unauthenticated_zenoh, unsigned_mavlink,
             wildcard_query, floods, crafted_paths, keyless_timestamp_frame, nested_toml_auth,
             full_disk_at_boot, hostile_target_replies)


def main(argv=None) -> int:
    args = parser(__doc__).parse_args(argv)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN) if hasattr(signal, "SIGXFSZ") else None
    rows, t0 = [], time.monotonic()
    for scenario in SCENARIOS:
        s0 = time.monotonic()
        try:
            row = scenario()
        except Exception as exc:  # noqa: BLE001 (a scenario that breaks is a failed row)
            row = _row(scenario.__name__.replace("_", " "), False,
                       f"{type(exc).__name__}: {exc}")
        row["seconds"] = round(time.monotonic() - s0, 1)
        rows.append(row)
        print(f"{row['fault']:30s} {row['result']:9s} {row['seconds']:5.1f} s  {row['detail']}",
              flush=True)
    total = time.monotonic() - t0
    failed = [r for r in rows if r["result"] != "survived"]
    print(f"{len(rows) - len(failed)}/{len(rows)} survived in {total:.0f} s")
    write_json({"rows": rows, "seconds": total}, args.json_out)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
