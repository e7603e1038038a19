"""auvrig.host: the client API, the CLI, the Foxglove bridge, sysid and campaigns."""
