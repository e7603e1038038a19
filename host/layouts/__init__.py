"""Foxglove layouts shipped with auvrig (exported JSON; ``auvrig foxglove --layout FILE``)."""
