"""The serial compass end to end through a real pseudo-terminal."""

from __future__ import annotations

import time

import numpy as np
import pytest

from auvrig.drivers.base import DriverError
from auvrig.drivers.calibration import CompassCalibration, fit_calibration
from auvrig.drivers.compass import SerialCompass
from auvrig.drivers.sim_compass_device import SimulatedCompassDevice, format_heading
from auvrig.shared.errors import ParamError

RATE_DPS = 30.0  # the virtual vehicle turns at 30 deg/s


@pytest.mark.realtime  # the lag of bytes on a real pseudo-terminal, against the clock
@pytest.mark.parametrize("baud", [9600, 19200])
@pytest.mark.parametrize("sentence", ["HDT", "plain"])
def test_reported_heading_lags_by_at_most_a_sentence_period_plus_transmission(baud, sentence):
    t0 = time.monotonic()
    truth = lambda: (RATE_DPS * (time.monotonic() - t0)) % 360.0  # noqa: E731
    rate_hz = 10.0
    dev = SimulatedCompassDevice(truth, rate_hz=rate_hz, baud=baud, sentence=sentence)
    drv = SerialCompass("compass", {"port": dev.port, "baud": baud})
    with drv:
        drv.start()
        dev.start()
        lags, arrivals, seen = [], [], None
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            before = time.monotonic()
            r = drv.read()
            now_deg = truth()
            # A stall of this thread between the read and the clock would count as lag
            # the driver never had: such a sample measures the test, not the driver.
            if r.valid and time.monotonic() - before < 0.002:
                lag_deg = (now_deg - r.value) % 360.0
                lags.append(lag_deg / RATE_DPS)
                if r.count != seen:  # the first look at a new sentence: its arrival lag
                    arrivals.append(lag_deg / RATE_DPS)
                    seen = r.count
            time.sleep(0.002)
        dev.unplug()
    lags = np.array(lags)
    sentence_bytes = len(format_heading(sentence, 123.4))
    bound = 1.0 / rate_hz + sentence_bytes * 10.0 / baud
    assert len(lags) > 500 and drv.read().count >= 25
    # Quantised to 0.1 deg (3 ms at 30 deg/s) and thread wake-ups: 10 ms of slack.
    assert lags.max() <= bound + 0.010, (lags.max(), bound)
    # The bytes really took their time: a sentence arrives at least its transmission time
    # after the heading it carries. Judged on the median arrival, as one arrival can look
    # early by up to the 0.1 deg rounding (3.3 ms at 30 deg/s), or after the device
    # caught up on a stalled wake-up.
    tx_s = sentence_bytes * 10.0 / baud
    assert len(arrivals) >= 20 and np.median(arrivals) >= 0.5 * tx_s, (np.median(arrivals),
                                                                       tx_s)


def test_unplugging_makes_the_reading_go_stale():
    dev = SimulatedCompassDevice(lambda: 42.0, rate_hz=20.0, baud=19200).start()
    drv = SerialCompass("compass", {"port": dev.port, "baud": 19200})
    with drv:
        drv.start()
        time.sleep(0.5)
        assert not drv.read().stale(0.2) and drv.read().value == pytest.approx(42.0)
        dev.unplug()
        time.sleep(0.5)
        r = drv.read()
        assert r.stale(0.2) and r.age_s > 0.3


def test_bad_config_and_missing_port_are_one_line_errors(tmp_path):
    with pytest.raises(ParamError, match="baud 1234"):
        SerialCompass("c", {"port": "/dev/null", "baud": 1234})
    with pytest.raises(ParamError, match="unknown config key 'speed'"):
        SerialCompass("c", {"speed": 9600})
    with pytest.raises(DriverError, match="cannot open"):
        SerialCompass("c", {"port": str(tmp_path / "no-such-tty")}).open()


def test_calibration_fit_recovers_offset_and_hard_iron_terms(tmp_path):
    rng = np.random.default_rng(1)
    true = np.linspace(0, 720, 400)  # two slow turns
    truth = CompassCalibration({"a0": 3.0, "a1": 2.0, "b1": -1.5, "a2": 0.5, "b2": 0.2})
    # raw = true + e(raw): solve by fixed point (e is small and smooth).
    raw = true.copy()
    for _ in range(20):
        raw = true + truth.error_deg(raw)
    raw = raw + rng.normal(0, 0.1, raw.size)
    fit = fit_calibration(raw % 360, true % 360)
    for k, v in truth.coef.items():
        assert fit.coef[k] == pytest.approx(v, abs=0.05)
    path = fit.save(tmp_path / "cal.toml")
    loaded = CompassCalibration.load(path)
    corrected = np.array([loaded.correct(r) for r in raw % 360])
    err = (corrected - true % 360 + 180) % 360 - 180
    assert np.abs(err).max() < 0.6
    with pytest.raises(Exception, match="full circle"):
        fit_calibration(np.linspace(0, 90, 50), np.linspace(0, 90, 50))


def test_compass_calibrate_command(tmp_path):
    from conftest import run_cli

    true = np.linspace(0, 360, 200, endpoint=False)
    raw = (true + 4.0 + 2.5 * np.sin(np.radians(true))) % 360
    csv = tmp_path / "spin.csv"
    csv.write_text("t_s,heading_deg,reference_deg\n" + "".join(
        f"{i * 0.5},{r:.3f},{t:.3f}\n" for i, (r, t) in enumerate(zip(raw, true, strict=True))))
    out = tmp_path / "cal.toml"
    r = run_cli("compass", "calibrate", str(csv), "--out", str(out), "--json", "-")
    assert r.returncode == 0, r.stderr
    import json

    data = json.loads(r.stdout)
    assert data["a0"] == pytest.approx(4.0, abs=0.1) and data["rms_deg"] < 0.2
    drv = SerialCompass("c", {"port": "/dev/null", "calibration": str(out)})
    assert drv.calibration.correct(float(raw[50])) == pytest.approx(true[50], abs=0.3)
    bad = tmp_path / "bad.csv"
    bad.write_text("heading_deg\n1\n2\n")
    r = run_cli("compass", "calibrate", str(bad))
    assert r.returncode == 1 and "no column 'reference_deg'" in r.stderr


@pytest.mark.hardware
def test_a_real_compass_on_a_serial_port():
    """Set AUVRIG_COMPASS_PORT (and AUVRIG_COMPASS_BAUD) to the compass's port."""
    import os

    port = os.environ.get("AUVRIG_COMPASS_PORT")
    if not port:
        pytest.skip("AUVRIG_COMPASS_PORT is not set")
    drv = SerialCompass("compass", {"port": port,
                                    "baud": int(os.environ.get("AUVRIG_COMPASS_BAUD", "9600"))})
    with drv:
        drv.start()
        time.sleep(3.0)
        r = drv.read()
    assert r.valid and r.count >= 2 and 0.0 <= r.value < 360.0
