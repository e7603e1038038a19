"""auvrig.shared: the common language of target and host.

Model files and their schema, the block library, parameters, the MCAP run-log
format. Nothing here imports auvrig.target, auvrig.drivers or auvrig.host.
"""

__version__ = "0.1.0"
