"""import-log on real ArduSub logs (tests/data/real-logs, MIT licence, NOTICE.md beside
them) and on the log generations and faults real files have: older DataFlash field
names, outputs that were not logged, checksum failures, windows, foreign files."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from flightlogs import DataFlashWriter, write_logs

from auvrig.host.sysid.importlog import import_log
from auvrig.shared.errors import AuvrigError
from conftest import ROOT, run_cli

REAL = ROOT / "tests" / "data" / "real-logs"


def test_positions_the_estimator_never_had_are_not_measurements():
    found = import_log(REAL / "small.BIN")
    assert "x_m" not in found.columns and "y_m" not in found.columns
    assert "constant-position" in found.report.positions
    assert found.report.firmware.startswith("ArduSub V4.1")
    # A BlueROV2 steers with thrusters: channel 2 is a motor, and the warning says so.
    assert any("servo 2 (--fin-channel) is Motor2" in w for w in found.report.warnings)


def test_the_tlog_keeps_its_positions_on_the_autopilots_clock():
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    found = import_log(REAL / "small.tlog")
    cols = found.columns
    assert "x_m" in cols and np.isfinite(cols["x_m"]).mean() > 0.99
    # The autopilot's own clock: time_boot_ms of its ATTITUDE messages, not arrival times.
    conn = mavutil.mavlogfile(str(REAL / "small.tlog"), robust_parsing=True)
    boot, arrival = [], []
    while (m := conn.recv_match(type="ATTITUDE", blocking=False)) is not None:
        boot.append(m.time_boot_ms / 1000.0)
        arrival.append(m._timestamp)
    boot, arrival = np.array(boot), np.array(arrival)
    t = cols["t_s"]
    # The rows are the ATTITUDE samples, spaced as the autopilot stamped them.
    dt = np.diff(t[:200])
    k = next(k for k in range(60) if np.allclose(dt, np.diff(boot[k:k + 201])[:199], atol=1e-6))
    assert not np.allclose(dt, np.diff(arrival[k:k + 201])[:199], atol=1e-3)
    # ... which is not the ground station's: the two differ by far more than a tick.
    skew = (arrival - arrival[0]) - (boot - boot[0])
    assert skew.max() - skew.min() > 0.3
    # Armed for about 16 s of its 263 s.
    armed = import_log(REAL / "small.tlog", armed_only=True)
    assert 14.0 < armed.report.span_s < 18.0 and "armed only" in armed.report.window
    window = import_log(REAL / "small.tlog", start_s=10.0, end_s=40.0)
    assert 29.5 < window.report.span_s <= 30.0


def test_the_command_line_is_quiet_and_ends_with_one_summary(tmp_path):
    out = tmp_path / "bin.csv"
    r = run_cli("sysid", "import-log", str(REAL / "small.BIN"), "--out", str(out),
                "--json", "-")
    assert r.returncode == 0, r.stderr
    assert len(r.stderr.strip().splitlines()) <= 6, r.stderr
    doc = json.loads(r.stdout)
    assert "x_m" not in doc["columns"] and "constant-position" in doc["report"]["positions"]
    # A log with 3 kB of damage in the middle: the reader's complaints are counted, not shown.
    blob = (REAL / "small.tlog").read_bytes()
    damaged = tmp_path / "damaged.tlog"
    damaged.write_bytes(blob[:400_000] + os.urandom(3000) + blob[400_000:])
    r = run_cli("sysid", "import-log", str(damaged), "--out", str(tmp_path / "d.csv"))
    assert r.returncode == 0, r.stderr
    lines = (r.stderr + r.stdout).strip().splitlines()
    assert len(lines) <= 8, lines


def test_a_file_that_is_no_log_gets_one_line_naming_what_it_is(tmp_path):
    cases = {"figure.bin": b"\x89PNG\r\n\x1a\n" + bytes(100), "notes.tlog": b"hello there\n",
             "random.bin": os.urandom(5000), "empty.tlog": b"",
             # a MAVLink magic byte where a .tlog has its first frame, after a time that is
             # none (random data has it 1 time in 128: it had been read as a .tlog)
             "magic.bin": b"\xff" * 8 + b"\xfe" + os.urandom(5000)}
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(AuvrigError, match="not an ArduPilot DataFlash log or MAVLink"):
            import_log(p)
        r = run_cli("sysid", "import-log", str(p))
        assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "a PNG image" in run_cli("sysid", "import-log", str(tmp_path / "figure.bin")).stderr
    # Named by its contents, not its suffix: a DataFlash log called .tlog still reads.
    renamed = tmp_path / "really-dataflash.tlog"
    renamed.write_bytes((REAL / "small.BIN").read_bytes())
    assert import_log(renamed).report.format == "DataFlash log"


OLD = {  # a 2015-style DataFlash log: TimeMS, Ch<n>, the first EKF's EKF1/EKF4
    "ATT": (129, "IccccCCCC", "TimeMS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
    "RCOU": (130, "IHHHHHHHH", "TimeMS," + ",".join(f"Ch{i}" for i in range(1, 9))),
    "EKF1": (131, "IccCffffffccc", "TimeMS,Roll,Pitch,Yaw,VN,VE,VD,PN,PE,PD,GX,GY,GZ"),
    "EKF4": (132, "IcccccccccbbH", "TimeMS,SV,SP,SH,SMX,SMY,SMZ,SVT,OFN,EFE,FS,TS,SS"),
}


def test_an_older_dataflash_generation_reads_the_same(tmp_path):
    path = tmp_path / "2015.bin"
    w = DataFlashWriter(path, OLD)
    for k in range(300):
        ms, yaw = 1000 + 50 * k, (10.0 + 0.2 * k) % 360
        w.write("ATT", ms, 0, 0, 0, 0, int(yaw * 100), int(yaw * 100), 0, 0)
        w.write("RCOU", ms, 1600, 1550, *([1500] * 6))
        w.write("EKF1", ms, 0, 0, int(yaw * 100), 0.5, 0.1, 0.0, 0.05 * k, 0.01 * k, 0.0,
                0, 0, 0)
        w.write("EKF4", ms, *([0] * 9), 0, 0, 0x00FF & ~0x80)
    w.close()
    found = import_log(path)
    cols = found.columns
    assert cols["t_s"].size == 300 and cols["t_s"][-1] == pytest.approx(14.95)
    np.testing.assert_allclose(cols["thruster_v"], 2.5)  # (1600 - 1500) / 400 * 10 V
    np.testing.assert_allclose(cols["x_m"], 0.05 * np.arange(300), atol=1e-6)
    assert "EKF1" in found.report.positions and "every row" in found.report.positions


def _flight(tmp_path, **kw):
    n = 200
    t = np.arange(n) * 0.1
    paths = {"tlog": tmp_path / "f.tlog", "bin": tmp_path / "f.bin"}
    write_logs(t, np.full(n, 2.0), np.zeros(n), np.linspace(0, 1, n), np.zeros(n),
               np.linspace(0, 5, n), np.zeros(n), np.full(n, 0.5), np.zeros(n),
               np.full(n, 10.0), tlog=paths["tlog"], binlog=paths["bin"], **kw)
    return paths


def test_pwm_that_is_no_command_is_masked_and_counted(tmp_path):
    from flightlogs import PwmMap

    class Unlogged(PwmMap):  # the thruster output reads 0 for the first 10 s (100 samples)
        calls = 0

        def volts_to_pwm(self, v):
            Unlogged.calls += 1
            return 0 if Unlogged.calls <= 100 else super().volts_to_pwm(v)

    paths = _flight(tmp_path, pwm=Unlogged())
    found = import_log(paths["tlog"])
    assert found.report.masked and sum(found.report.masked.values()) == 100
    assert found.report.rows in (99, 100)  # the 10 s with a thruster command
    assert "PWM 0" in next(iter(found.report.masked))
    assert np.all(np.abs(found.columns["thruster_v"]) <= 10.0)  # no -131 V, no -131 deg


def test_checksum_failures_are_counted_per_type_and_can_be_read(tmp_path):
    paths = _flight(tmp_path)
    data = bytearray(paths["tlog"].read_bytes())
    # Break the checksum of every third DISTANCE_SENSOR (MAVLink 2 id 132).
    pos, broken, seen = 0, 0, 0
    while (pos := data.find(b"\xfd", pos)) >= 0:
        if pos + 10 < len(data) and int.from_bytes(data[pos + 7:pos + 10], "little") == 132:
            seen += 1
            if seen % 3 == 0:
                length = data[pos + 1]
                data[pos + 10 + length] ^= 0xFF
                broken += 1
        pos += 1
    bad = tmp_path / "bad-crc.tlog"
    bad.write_bytes(bytes(data))
    found = import_log(bad)
    assert found.report.bad_crc == {"DISTANCE_SENSOR": broken} and broken > 30
    anyway = import_log(bad, accept_bad_crc=True)
    assert anyway.report.bad_crc_read and "range_m" in anyway.columns


def test_the_real_logs_carry_their_notice():
    assert "MIT License" in (REAL / "NOTICE.md").read_text()


def test_the_disarmed_bluerov2_log_decides_nothing_and_names_nothing(tmp_path):
    """Its inputs are PWM jitter of a disarmed vehicle, with no positions: discover says
    `insufficient`, names what is missing, and claims no effect."""
    csv = tmp_path / "small.csv"
    r = run_cli("sysid", "import-log", str(REAL / "small.BIN"), "--out", str(csv))
    assert r.returncode == 0, r.stderr
    r = run_cli("sysid", "discover", "--model", "paper", "--measured", str(csv), "--json", "-")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["verdict"] == "insufficient" and rep["effects"] == [], rep["summary"]
    assert "the thrust is never on" in rep["summary"]
    assert "no positions" in rep["summary"]
    assert len(rep["undecided"]) == 10  # every effect of the library, each with why
    assert all(u["needs"] for u in rep["undecided"])


def test_discover_says_when_the_run_is_not_the_model_s_vehicle(tmp_path):
    """The sidecar import-log writes travels with the CSV: discover still answers, and says
    first that a BlueROV2 (six motors, its "fin" a motor) is not the paper's vehicle; a run
    with no sidecar, or of the model's own kind of vehicle, gets no such words."""
    from auvrig.host.sysid.discover import discover
    from auvrig.host.sysid.importlog import write_measured_csv
    from auvrig.host.sysid.measured import load_measured
    from auvrig.shared.model import load_model

    found = import_log(REAL / "small.BIN")
    run = load_measured(write_measured_csv(found.columns, tmp_path / "bin.csv",
                                           found.metadata))
    rep = discover(load_model("paper"), run).report
    assert rep["summary"].startswith("not the vehicle the model describes:"), rep["summary"]
    assert "Motor2: a motor, not a fin" in rep["summary"]
    assert any("motors; the model has one thruster" in d for d in rep["vehicle"]["differences"])
    assert rep["verdict"] in ("unexplained", "partial", "effects", "insufficient", "none")
    # The same columns without the sidecar: nothing is known, nothing said.
    run.metadata = {}
    rep = discover(load_model("paper"), run).report
    assert rep["vehicle"] == {"differences": [], "known": False}
    assert not rep["summary"].startswith("not the vehicle")


def test_the_vehicle_check_on_sidecars_of_other_vehicles():
    from auvrig.host.sysid.vehicle import differences

    ours = {"vehicle_kind": "submarine", "vehicle": "submarine",
            "outputs": {"fin_deg": {"servo": 2, "function": 21, "function_name": "Rudder",
                                    "role": "control surface"}},
            "servo_functions": {"1": 33, "2": 21}}
    assert differences(ours) == [] and differences({}) == []
    quad = {"vehicle_kind": "multicopter", "vehicle": "quadrotor", "firmware": "APM:Copter V3.3",
            "outputs": {"fin_deg": {"servo": 2, "function": 34, "function_name": "Motor2",
                                    "role": "motor"}},
            "servo_functions": {"1": 33, "2": 34, "3": 35, "4": 36}}
    said = differences(quad)
    assert said[0] == "the run is from a quadrotor (APM:Copter V3.3), not an underwater vehicle"
    assert "a motor, not a fin" in said[1] and "4 motors" in said[2]


OLD_COPTER = {
    "ATT": (129, "IccccCCCC", "TimeMS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
    "RCOU": (130, "IHHHHHHHH", "TimeMS," + ",".join(f"Ch{i}" for i in range(1, 9))),
    "MSG": (134, "Z", "Message"),
    "EV": (135, "B", "Id"),  # ArduCopter 3.3's event: an id, no time field
}


def test_a_2015_arducopter_log_is_said_to_be_a_quadrotor_with_its_arming_kept(tmp_path):
    """A DataFlash log as APM:Copter V3.3 wrote it: its banner, frame QUAD, EV arming
    events with no time of their own, quad motor PWM (one way), the thruster output
    first logged 5 s in."""
    from auvrig.host.sysid.vehicle import differences

    path = tmp_path / "2015.bin"
    w = DataFlashWriter(path, OLD_COPTER)
    w.write("MSG", b"APM:Copter V3.3 (d6053245)")
    w.write("MSG", b"Frame: QUAD")
    for k in range(600):
        ms, yaw = 1000 + 50 * k, (10.0 + 0.2 * k) % 360
        if k in (200, 500):
            w.write("EV", 10 if k == 200 else 11)  # armed at 10 s, disarmed at 25 s
        w.write("ATT", ms, 0, 0, 0, 0, int(yaw * 100), int(yaw * 100), 0, 0)
        pwm = 1500 if 200 <= k < 500 else 1116  # a quad's idle, and half throttle
        if k >= 100:
            w.write("RCOU", ms, pwm, pwm, pwm, pwm, 0, 0, 0, 0)
    w.close()
    found = import_log(path)
    rep = found.report
    assert rep.vehicle_kind == "multicopter" and "QUAD" in (rep.frame or "")
    assert any("not a submarine" in w for w in rep.warnings), rep.warnings
    assert any("one way only" in w for w in rep.warnings), rep.warnings
    # A motor idling at 1116 us is a small forward thrust, not -9.6 V of reverse.
    v = found.columns["thruster_v"]
    assert v.min() >= 0.0 and v.max() == pytest.approx(5.0)
    # The rows before the thruster's first record are left out, and said.
    assert rep.window != "the whole log" and "5.0 s" in rep.window
    # Its arming events, though they carry no time, give the armed span.
    armed = import_log(path, armed_only=True)
    assert "armed only: 15.0 s" in armed.report.window
    assert armed.columns["t_s"][-1] == pytest.approx(14.95)
    # discover will say so first (the sidecar travels with the CSV).
    assert differences(found.metadata)[0].startswith("the run is from a quadrotor")


@pytest.mark.parametrize("k", range(6))
def test_a_damaged_real_log_gives_one_line_or_a_summary_that_counts_every_complaint(
        tmp_path, k):
    # Random bytes of the real DataFlash log overwritten (seeded draws): pymavlink's
    # compiled indexer writes its complaints past Python's sys.stderr; they are all
    # captured and counted in the summary, and nothing but the verdict reaches the
    # terminal (one error line, or none).
    import random

    rng = random.Random(2026 * 1000 + k)
    data = bytearray((REAL / "small.BIN").read_bytes())
    for _ in range(rng.choice([30, 100, 300, 1000])):
        data[rng.randrange(len(data))] = rng.randrange(256)
    log = tmp_path / "damaged.BIN"
    log.write_bytes(bytes(data))
    r = run_cli("sysid", "import-log", str(log), "--out", str(tmp_path / "out.csv"))
    lines = r.stderr.strip().splitlines()
    if r.returncode == 0:
        assert lines == [], r.stderr[-1000:]
    else:
        assert r.returncode == 1 and len(lines) == 1 and "internal error" not in lines[0], \
            r.stderr[-1000:]
