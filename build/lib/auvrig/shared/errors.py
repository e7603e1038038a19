"""Errors a user sees: each carries one line that says what is wrong and where."""


class AuvrigError(Exception):
    """Base of every error meant for a user; ``str(err)`` is a single line."""

    def __init__(self, message: str):
        # Folded to one line so a CLI can print it as it is.
        super().__init__(" ".join(str(message).split()))


class ModelError(AuvrigError):
    """A model file (or preset) is malformed or inconsistent."""


class ParamError(AuvrigError):
    """A parameter name, type or value is not acceptable."""


class LogError(AuvrigError):
    """A run log cannot be written or read."""
