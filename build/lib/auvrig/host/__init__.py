"""auvrig.host: the CLI, reports, and (later) the client API, sysid and campaigns."""
