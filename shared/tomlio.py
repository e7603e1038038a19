"""Reading the project's small TOML files (configs, parameter dumps) with one-line errors."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from .errors import AuvrigError


def read_toml(path: str | Path, what: str = "file") -> dict[str, Any]:
    """Parse a TOML file; AuvrigError names the file and the fault in one line."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise AuvrigError(f"cannot read {what} {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise AuvrigError(f"{path}: {what} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise AuvrigError(f"{path}: not valid TOML: {exc}") from None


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
    except RecursionError:
        raise error(f"{source}: {what} is nested too deeply") from None
