"""MAVLink log download: throughput of MAVProxy's own downloader from the target.

A target daemon on loopback runs ``paper-pool`` for ``--seconds`` (its MCAP run
log is the file downloaded), with its MAVLink endpoint on a free UDP port.
MAVProxy (``--master udpin:...``, headless, driven with pexpect) then runs
``log download 1`` ``--repeat`` times; each download's bytes are checked
against the target's file. Side by side, in the same invocation, the same
file is pulled over Zenoh (``Target.pull``), so the ratio is measured on one
machine under one load.

Figures: ``mavlink_kbyte_per_s`` (median, from the bytes and the wall time
between the request and MAVProxy's "Finished"), ``mavproxy_reported_kbyte_per_s``
(its own figure), ``retries`` (median re-requests of lost packets),
``zenoh_kbyte_per_s`` and ``ratio_zenoh_to_mavlink``.

Figures for the second and later ``--rates`` carry ``@RATE``: above what
MAVProxy reads, packets are lost and re-requested, and throughput falls.

    python benchmarks/mavlink_logs.py [--seconds 20] [--repeat 3] [--rates 150,300]
                                      [--json FILE|-]
"""

from __future__ import annotations

import hashlib
import shutil
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import pexpect

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _daemon import BenchDaemon  # noqa: E402
from _report import emit, parser  # noqa: E402

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main(argv=None) -> int:
    ap = parser(__doc__, repeat=3)
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the run logged")
    ap.add_argument("--rates", default="150,300",
                    help="the target's [mavlink] log_kbyte_per_s values to measure "
                         "(comma-separated; the first is the default)")
    a = ap.parse_args(argv)
    rates = [float(r) for r in a.rates.split(",")]
    fig = {}
    for rate in rates:
        for k, v in measure(a, rate).items():
            fig[k if rate == rates[0] else f"{k}@{rate:g}"] = v
    emit(fig, a.json_out)
    return 0


def measure(a, log_rate: float) -> dict:
    if not MAVPROXY.exists():
        raise SystemExit("MAVProxy is not installed (make test installs it)")
    port = _udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        config = (f'[target]\nautostart = "paper-pool"\n'
                  f'[mavlink]\nurl = "udpout:127.0.0.1:{port}"\n'
                  f'log_kbyte_per_s = {log_rate}\n')
        with BenchDaemon(config) as d:
            t = d.client
            time.sleep(a.seconds)
            t.stop()
            run = t.logs()[-1]
            target_file = Path(d.log_dir) / f"{run['run']}.mcap"
            size = target_file.stat().st_size
            mp = pexpect.spawn(str(MAVPROXY), [f"--master=udpin:127.0.0.1:{port}", "--nowait",
                                               "--cmd=set param_ftp 0"],
                               encoding="utf-8", timeout=120, cwd=str(tmp))
            try:
                mp.expect(r"Received \d+ parameters", timeout=60)
                mp.sendline("log list")
                mp.expect(r"Log 1\s+numLogs")
                rates, reported, retries, zen = [], [], [], []
                for i in range(a.repeat):
                    out = tmp / f"dl{i}.mcap"
                    t0 = time.perf_counter()
                    mp.sendline(f"log download 1 {out}")
                    mp.expect(r"Finished downloading \S+ \((\d+) bytes ([\d.]+) seconds, "
                              r"([\d.]+) kbyte/sec (\d+) retries\)")
                    wall = time.perf_counter() - t0
                    if _sha(out) != run["sha256"]:
                        raise SystemExit(f"download {i} differs from the target's file")
                    rates.append(size / 1000.0 / wall)
                    reported.append(float(mp.match.group(3)))
                    retries.append(int(mp.match.group(4)))
                    zdir = tmp / f"z{i}"
                    t0 = time.perf_counter()
                    t.pull(run["run"], zdir)
                    zen.append(size / 1000.0 / (time.perf_counter() - t0))
                    shutil.rmtree(zdir)
                mp.sendeof()
                mp.expect(pexpect.EOF, timeout=20)
            finally:
                mp.close(force=True)
    fig = {"log_kbyte_per_s_setting": log_rate, "log_bytes": size, "repeat": a.repeat,
           "mavlink_kbyte_per_s": statistics.median(rates),
           "mavproxy_reported_kbyte_per_s": statistics.median(reported),
           "retries": statistics.median(retries),
           "zenoh_kbyte_per_s": statistics.median(zen)}
    fig["ratio_zenoh_to_mavlink"] = fig["zenoh_kbyte_per_s"] / fig["mavlink_kbyte_per_s"]
    return fig


if __name__ == "__main__":
    sys.exit(main())
