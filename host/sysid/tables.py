"""Reading numeric CSV tables for identification, with one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from auvrig.shared.errors import AuvrigError


def read_columns(path: str | Path, names, min_rows: int = 1,
                 optional=()) -> dict[str, np.ndarray]:
    """The named columns of a CSV with a header line, as float arrays (finite, checked).

    ``optional`` columns are returned too when the file has them.
    """
    try:
        with open(path, encoding="utf-8") as fh:
            header = [h.strip() for h in fh.readline().strip().split(",")]
            data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except OSError as exc:
        raise AuvrigError(f"cannot read {path}: {exc.strerror}") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise AuvrigError(f"{path}: not a numeric CSV ({exc})") from None
    for name in names:
        if name not in header:
            raise AuvrigError(f"{path}: no column '{name}' (columns: {', '.join(header)})")
    if data.size and data.shape[1] != len(header):
        raise AuvrigError(f"{path}: rows have {data.shape[1]} values, the header {len(header)}")
    if data.shape[0] < min_rows:
        raise AuvrigError(f"{path}: {data.shape[0]} rows; at least {min_rows} are needed")
    out = {n: data[:, header.index(n)] for n in (*names, *optional) if n in header}
    for n, col in out.items():
        if not np.isfinite(col).all():
            row = int(np.argmax(~np.isfinite(col))) + 2  # the header is row 1
            raise AuvrigError(f"{path}: NaN or inf in column '{n}' at row {row}")
    return out
