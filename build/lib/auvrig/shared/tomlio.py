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
