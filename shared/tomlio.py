"""Reading the project's small TOML files (configs, parameter dumps) with one-line errors."""

from __future__ import annotations

import math
import os
import stat
import tomllib
from pathlib import Path
from typing import Any

from .errors import AuvrigError

#: the largest settings file read (a target's config, a Zenoh config)
MAX_SETTINGS_BYTES = 4 << 20


def read_toml(path: str | Path, what: str = "file",
              max_bytes: int = MAX_SETTINGS_BYTES) -> dict[str, Any]:
    """Parse a TOML file (a regular file of at most ``max_bytes``); AuvrigError names the
    file and the fault in one line (missing, not a regular file, too large, not UTF-8,
    not TOML, nested too deeply, a number too long)."""
    data = read_bounded(path, what, max_bytes)
    return parse_toml_text(data, str(path), what, max_bytes)[1]


def path_exists(path: str | Path) -> bool:
    """Whether ``path`` names something; True for a name the system cannot look up (too
    long), so that reading it says why in one line."""
    try:
        return Path(path).exists()
    except OSError:
        return True
    except ValueError:  # an embedded NUL: nothing is named so
        return False


def read_bounded(path: str | Path, what: str, max_bytes: int,
                 error: type[AuvrigError] = AuvrigError) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes``; ``error`` (one line)
    for a missing, unreadable, oversized or non-regular file (a folder, a FIFO,
    ``/dev/zero``: none is opened for long or read without end)."""
    try:  # O_NONBLOCK: a FIFO opens at once (then is refused) instead of waiting for a writer
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from None
    except ValueError as exc:  # an embedded NUL
        raise error(f"cannot read {what} {path!r}: {exc}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise error(f"{path}: {what} is not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise error(f"{path}: {what} larger than {max_bytes} bytes")
    return data


def parse_toml_text(text: str | bytes, source: str, what: str, max_bytes: int,
                    error: type[AuvrigError] = AuvrigError) -> tuple[str, dict[str, Any]]:
    """Decode (UTF-8) and parse a TOML document of at most ``max_bytes``.

    Returns the text and the document; ``error`` (one line: source, what, fault)
    for an oversized, non-UTF-8, malformed or absurdly nested file.
    """
    size = len(text) if isinstance(text, bytes) else len(text.encode("utf-8", "replace"))
    if size > max_bytes:
        raise error(f"{source}: {what} larger than {max_bytes} bytes")
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise error(f"{source}: {what} is not UTF-8 text") from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {exc}") from None
    except ValueError as exc:  # an integer of more digits than Python converts (4300)
        raise error(f"{source}: {what} holds a number too long to read "
                    f"({str(exc).split(':')[0][:100]})") from None
    except RecursionError:
        raise error(f"{source}: {what} is nested too deeply") from None


class TomlChecker:
    """Checks the tables of one TOML document: known keys, types, bounds.

    Every fault is ``error`` with one line: the source, the line the offending
    key stands on (found by ``needle``, the text to look for, only when there is
    a fault), where in the document, and what is wrong. Used by every reader of
    the project's TOML files (models, campaigns, target configs, driver and
    channel tables), so they all answer alike.
    """

    def __init__(self, source: str, text: str = "", error: type[AuvrigError] = AuvrigError):
        self.source, self.text, self.error = source, text, error

    def line_of(self, needle: str) -> int | None:
        """The first line holding ``needle`` (1-based), or None."""
        pos = self.text.find(needle) if needle and self.text else -1
        return None if pos < 0 else self.text.count("\n", 0, pos) + 1

    def err(self, where: str, msg: str, needle: str | None = None) -> AuvrigError:
        line = self.line_of(needle) if needle else None
        loc = f"{self.source}:{line}" if line else self.source
        body = f"{where}: {msg}" if where else msg
        return self.error(f"{loc}: {body}" if loc else body)

    def table(self, value: Any, where: str, allowed=None, needle: str | None = None) -> dict:
        """``value`` if it is a table whose keys are all in ``allowed`` (None: any)."""
        if not isinstance(value, dict):
            raise self.err(where, "must be a table", needle)
        if allowed is None:  # any keys (a table passed on as it is, such as [zenoh])
            return value
        unknown = sorted(set(value) - set(allowed))
        if unknown:
            raise self.err(where, f"unknown key '{unknown[0]}' (expected "
                           f"{', '.join(sorted(allowed))})", unknown[0])
        return value

    def tables(self, value: Any, where: str, needle: str | None = None) -> list[dict]:
        """``value`` if it is an array of tables."""
        if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
            raise self.err(where, "must be an array of tables", needle)
        return value

    def number(self, value: Any, where: str, needle: str | None = None, *,
               positive: bool = False, integer: bool = False, lo: float | None = None,
               hi: float | None = None):
        """``value`` if it is a finite number (a whole one with ``integer``) in bounds."""
        if isinstance(value, bool) or not isinstance(value, int | float) or (
                integer and not isinstance(value, int)):
            kind = "an integer" if integer else "a number"
            raise self.err(where, f"expected {kind}, got {value!r}", needle)
        if not math.isfinite(value):
            raise self.err(where, f"must be finite, got {value!r}", needle)
        if positive and value <= 0:
            raise self.err(where, f"must be positive, got {value:g}", needle)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            low = f"{lo:g}" if lo is not None else "above 0" if positive else "-inf"
            span = f"{low} to {'inf' if hi is None else f'{hi:g}'}"
            raise self.err(where, f"{value:g} is out of range ({span})", needle)
        return value

    def string(self, value: Any, where: str, needle: str | None = None,
               choices: tuple[str, ...] = ()) -> str:
        """``value`` if it is a non-empty string (one of ``choices``, when given)."""
        if not isinstance(value, str) or not value:
            raise self.err(where, f"expected a non-empty string, got {value!r}", needle)
        if choices and value not in choices:
            raise self.err(where, f"{value!r} is not one of {', '.join(choices)}", needle)
        return value

    def strings(self, value: Any, where: str, needle: str | None = None) -> list[str]:
        """``value`` if it is a list of strings."""
        if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
            raise self.err(where, "must be a list of strings", needle)
        return value

    def params(self, value: Any, where: str, schema, needle: str | None = None
               ) -> dict[str, Any]:
        """A table checked against ``schema`` (:class:`~auvrig.shared.params.ParamSpec`
        s): known keys only, each value by its spec (type, bounds, choices), defaults
        for the keys left out."""
        from .errors import ParamError

        known = {s.name: s for s in schema}
        table = self.table(value, where, known, needle)
        out = {}
        for name, spec in known.items():
            try:
                out[name] = spec.validate(table.get(name, spec.default))
            except ParamError as exc:
                allowed = (f" (allowed {spec.describe_bounds()})" if spec.type in ("float", "int")
                           and (spec.min is not None or spec.max is not None) else "")
                raise self.err(where, f"{exc}{allowed}",
                               name if name in table else needle) from None
        return out
