"""Reading numeric CSV tables for identification, with one-line errors."""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import numpy as np

from auvrig.shared.errors import AuvrigError
from auvrig.shared.safefile import open_regular

#: the largest CSV table read (bytes): hours of a 100 Hz log are a few hundred MB
MAX_TABLE_BYTES = 1 << 30


def read_columns(path: str | Path, names, min_rows: int = 1,
                 optional=(), may_be_empty=()) -> dict[str, np.ndarray]:
    """The named columns of a CSV with a header line, as float arrays (finite, checked).

    ``optional`` columns are returned too when the file has them; in the columns
    ``may_be_empty`` an empty cell is a missing value (NaN), anywhere else an error.
    """
    try:  # a regular file of bounded size only: never a device (/dev/zero), FIFO or link
        with open_regular(path, "rb") as raw:
            size = os.fstat(raw.fileno()).st_size
            if size > MAX_TABLE_BYTES:
                raise AuvrigError(f"{path}: {size} bytes is more than a table of measured "
                                  f"runs may hold ({MAX_TABLE_BYTES} bytes)")
            with io.TextIOWrapper(raw, encoding="utf-8", newline="") as fh:
                # the csv module: quoted cells (a header of "t_s","heading_deg") and
                # CRLF lines as spreadsheets write them; each row with its line number
                reader = csv.reader(fh, strict=True)
                header = [h.strip() for h in next(reader, [])]
                rows = [(reader.line_num, cells) for cells in reader
                        if any(c.strip() for c in cells)]
    except OSError as exc:
        raise AuvrigError(f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise AuvrigError(f"{path}: not a numeric CSV ({exc})") from None
    except csv.Error as exc:
        raise AuvrigError(f"{path}: not a CSV table ({exc})") from None
    empty_ok = {header.index(n) for n in may_be_empty if n in header}
    data = np.empty((len(rows), len(header)))
    for r, (line, cells) in enumerate(rows):
        if len(cells) != len(header):
            raise AuvrigError(f"{path}: row {line} has {len(cells)} values, the header "
                              f"{len(header)}")
        for c, cell in enumerate(cells):
            cell = cell.strip()
            try:
                data[r, c] = math.nan if (not cell and c in empty_ok) else float(cell)
            except ValueError:
                raise AuvrigError(f"{path}: row {line}, column '{header[c]}': "
                                  f"{cell[:20]!r} is not a number") from None
    for name in names:
        if name not in header:
            raise AuvrigError(f"{path}: no column '{name}' (columns: {', '.join(header)})")
    if data.shape[0] < min_rows:
        raise AuvrigError(f"{path}: {data.shape[0]} rows; at least {min_rows} are needed")
    out = {n: data[:, header.index(n)] for n in (*names, *optional) if n in header}
    for n, col in out.items():
        bad = ~np.isfinite(col) & ~(np.isnan(col) if n in may_be_empty else False)
        if bad.any():
            line = rows[int(np.argmax(bad))][0]
            raise AuvrigError(f"{path}: NaN or inf in column '{n}' at row {line}")
    return out
