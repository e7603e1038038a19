"""``sim-compass``: the serial compass driver reading a simulated device on a pty.

The device (:class:`~auvrig.drivers.sim_compass_device.SimulatedCompassDevice`)
samples a signal of the virtual vehicle (its compass block's heading) and
writes sentences at the baud rate; the driver is the real
:class:`~auvrig.drivers.compass.SerialCompass` on the pty's slave path, so the
bytes cross a real serial line discipline.
"""

from __future__ import annotations

from auvrig.shared.params import P

from .compass import LINE_CONFIG, SerialCompass
from .sim_compass_device import SimulatedCompassDevice


class SimCompass(SerialCompass):
    type_name = "sim-compass"
    role = "compass"
    summary = "serial compass driver on a pty fed by a simulated device (virtual vehicle)"
    needs_vehicle = True
    config_schema = (
        P("signal", "heading_deg", "", "vehicle signal the device measures (deg)"),
        P("rate_hz", 20.0, "Hz", "sentences per second", min=0.1, max=100.0),
        P("sentence", "HDT", "", "what the device prints", choices=("HDT", "HDG", "plain")),
        *LINE_CONFIG,
    )

    def __init__(self, name, config=None, **kw):
        super().__init__(name, config, **kw)
        self.device: SimulatedCompassDevice | None = None

    def open(self) -> None:
        signal = self.config["signal"]
        self.vehicle.get(signal)
        self.device = SimulatedCompassDevice(lambda: float(self.vehicle.get(signal)),
                                             self.config["rate_hz"], self.config["baud"],
                                             self.config["sentence"])
        self.config = {**self.config, "port": self.device.port}
        super().open()

    def start(self) -> None:
        super().start()
        self.device.start()

    def unplug(self) -> None:
        """Pull the simulated cable (tests of the failsafe)."""
        if self.device is not None:
            self.device.unplug()

    def close(self) -> None:
        super().close()
        if self.device is not None:
            self.device.close()
