"""auvrig.target: the target service, its runs and loop, and its transports (Zenoh, MAVLink)."""
