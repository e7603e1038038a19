"""auvrig.drivers: role interfaces and back-ends (simulated PC104 DAQ, compass, altimeter)."""
