"""The command line's one output layer: human text, tables (drawn by rich) and ``--json``.

Every command that produces a result takes ``--json FILE`` (``-``: standard
output). With ``--json -`` standard output carries the JSON alone, so the
human text goes to standard error (:meth:`Output.say`) or is left out
(:meth:`Output.show`, :meth:`Output.table`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from typing import Any

import click


def emit_json(dest: str | None, data: Any) -> None:
    """Write ``data`` as JSON to ``dest`` (a path, or ``-`` for standard output)."""
    if dest is None:
        return
    text = json.dumps(data, indent=2, default=_json_default) + "\n"
    if dest == "-":
        click.echo(text, nl=False)
    else:  # a regular file only, never through a link (a FIFO or device is refused)
        from auvrig.shared.safefile import write_regular

        write_regular(dest, text.encode())


def _json_default(o):
    try:
        return float(o)
    except (TypeError, ValueError):
        return str(o)


json_option = click.option("--json", "json_out", metavar="FILE",
                           help="Write machine-readable results to FILE ('-': stdout).")



class Output:
    """Where a command's output goes, given its ``--json`` destination."""

    def __init__(self, json_dest: str | None):
        self.json_dest = json_dest
        if json_dest not in (None, "-"):  # refused now, before the command does its work
            from pathlib import Path

            from auvrig.shared.errors import AuvrigError
            from auvrig.shared.safefile import check_regular_or_absent

            check_regular_or_absent(json_dest)
            if not Path(json_dest).parent.is_dir():
                raise AuvrigError(f"cannot write {json_dest}: no such folder")

    @property
    def json_on_stdout(self) -> bool:
        return self.json_dest == "-"

    def say(self, text: str) -> None:
        """A line a person reads: standard output, or standard error when that carries JSON."""
        click.echo(text, err=self.json_on_stdout)

    def show(self, text: str) -> None:
        """Human detail that is left out when standard output carries JSON."""
        if not self.json_on_stdout:
            click.echo(text)

    def table(self, rows: Sequence[Sequence[Any]], header: Sequence[str] | None = None,
              right: Sequence[int] = ()) -> None:
        """Aligned columns, drawn by rich (``right``: the indices aligned right); left out
        under JSON. On a terminal the last column (free text) wraps at its width; into a
        pipe or a file every row stays one line, for grep and scripts."""
        if self.json_on_stdout or (not rows and not header):
            return
        import io
        import shutil
        import sys

        from rich.console import Console
        from rich.table import Table
        from rich.text import Text

        cells = [[_cell(v) for v in r] for r in rows]
        n = max([len(r) for r in cells] + [len(header or ())])
        t = Table(box=None, show_edge=False, pad_edge=False, padding=(0, 2, 0, 0),
                  show_header=bool(header), header_style="")
        for i in range(n):
            t.add_column(header[i] if header and i < len(header) else "",
                         justify="right" if i in right else "left", no_wrap=i < n - 1,
                         overflow="fold")
        for r in cells:
            t.add_row(*(Text(c) for c in r), *([""] * (n - len(r))))
        tty = sys.stdout.isatty()
        buf = io.StringIO()
        Console(file=buf, width=shutil.get_terminal_size().columns if tty else 100_000,
                color_system=None, highlight=False, emoji=False).print(t)
        for line in buf.getvalue().splitlines():
            click.echo(line.rstrip())

    def json(self, data: Any) -> None:
        emit_json(self.json_dest, data)

    def result(self, data: Any, summary: str | None = None) -> None:
        """A command's result: its one-line summary for a person, then its JSON."""
        if summary is not None:
            self.say(summary)
        self.json(data)


def plain(doc: str) -> str:
    """reStructuredText as a person reads it on a terminal: ``code`` and :role:`~a.b.C`
    become code and C."""
    doc = re.sub(r":[a-z]+:`~?([^`<]*?)(?: <[^`]*>)?`",
                 lambda m: m.group(1).rsplit(".", 1)[-1] if "." in m.group(1) else m.group(1),
                 doc)
    return re.sub(r"``([^`]*)``", r"\1", doc)


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)

