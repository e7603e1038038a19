"""Errors a user sees: each carries one line that says what is wrong and where."""

#: characters of a value an error line quotes (a setting, a peer's reply, Zenoh's
#: complaint, which repeats it): a 50 MB value must not come back as a 50 MB line
QUOTE_CHARS = 200


def clip(text: str, limit: int = QUOTE_CHARS) -> str:
    """``text`` on one line, cut to ``limit`` characters (saying how long it was): for a
    value quoted in an error line."""
    text = " ".join(text.splitlines())
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text):,d} characters)"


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
