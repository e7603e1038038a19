"""auvrig.target: the loop that runs a model (offline now; the real-time daemon builds on it)."""
