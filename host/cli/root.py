"""The ``auvrig`` root command: global options, the target they name, and ``main``.

Errors are one line on standard error and a non-zero exit, never a traceback
(set ``AUVRIG_DEBUG=1`` to see one).
"""

from __future__ import annotations

import functools
import os
import sys
from typing import Any

import click

from auvrig.shared import __version__
from auvrig.shared.errors import AuvrigError, clip

from .durations import Seconds

EXIT_ERROR = 1
EXIT_USAGE = 2


def assignment_texts(items: tuple[str, ...], what: str = "--set") -> dict[str, str]:
    """``NAME=VALUE`` strings as ``{NAME: VALUE text}``, for a model not at hand yet (a
    campaign's, a log's): each NAME is checked once that model is."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise AuvrigError(f"{what} {item!r}: expected NAME=VALUE")
        out[name.strip()] = text
    return out


def parse_assignments(spec, items: tuple[str, ...], what: str = "--set") -> dict[str, Any]:
    """``NAME=VALUE`` strings to checked values, by the model's parameter table;
    ``--scale`` items to factors (NAME may be a glob)."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise AuvrigError(f"{what} {item!r}: expected NAME=VALUE")
        name = name.strip()
        if what == "--scale":
            try:
                out[name] = float(text)
            except ValueError:
                raise AuvrigError(f"--scale {item!r}: factor must be a number") from None
            continue
        out[name] = spec.parameters.parse_text(name, text)
    return out


class Group(click.Group):
    """A command group whose listing gives each command's first sentence whole, wrapped
    onto more lines when it is long, never cut short with '...'."""

    group_class = type  # subgroups are Groups too

    def format_commands(self, ctx, formatter) -> None:
        rows = []
        for name in self.list_commands(ctx):
            cmd = self.get_command(ctx, name)
            if cmd is not None and not cmd.hidden:
                rows.append((name, cmd.get_short_help_str(limit=1_000)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=Group, invoke_without_command=True,
             context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="auvrig")
@click.option("--target", "target_name", default=lambda: os.environ.get("AUVRIG_TARGET", "auv1"),
              show_default="auv1 or $AUVRIG_TARGET", help="Target name.")
@click.option("--connect", "endpoint",
              default=lambda: os.environ.get("AUVRIG_CONNECT", "tcp/127.0.0.1:7447"),
              show_default="tcp/127.0.0.1:7447 or $AUVRIG_CONNECT",
              help="Zenoh endpoint of the target (or of a router).")
@click.option("--timeout", "timeout_s", type=Seconds(0.1, 3600.0), default=5.0,
              show_default=True, help="Seconds to wait for the target (0.1 to 3600).")
@click.option("--zenoh-config", "zenoh_file", metavar="FILE",
              default=lambda: os.environ.get("AUVRIG_ZENOH_CONFIG"),
              show_default="$AUVRIG_ZENOH_CONFIG",
              help="TOML file whose [zenoh] table sets Zenoh options by their JSON5 paths, "
                   "as the target's config does: credentials, TLS certificates.")
@click.pass_context
def cli(ctx, target_name, endpoint, timeout_s, zenoh_file):
    """auvrig: rapid control prototyping for small marine robotic vehicles."""
    if ctx.invoked_subcommand is None:  # `auvrig` alone: what it can do, not an error
        click.echo(ctx.get_help())
        ctx.exit(0)
    ctx.obj = {"target": target_name, "connect": endpoint, "timeout": timeout_s,
               "zenoh_file": zenoh_file}


def zenoh_settings(ctx) -> dict[str, Any]:
    """The host's Zenoh settings from ``--zenoh-config`` (read when first needed)."""
    from auvrig.shared.tomlio import TomlChecker, read_toml

    o = ctx.find_root().obj
    path = o.get("zenoh_file")
    if not path:
        return {}
    doc = read_toml(path, "Zenoh config")
    chk = TomlChecker(str(path), "", AuvrigError)
    chk.table(doc, "Zenoh config", {"zenoh"})
    return dict(chk.table(doc.get("zenoh", {}), "[zenoh]"))


def target_command(group, name: str | None = None, **kw):
    """Declare a command of ``group`` that talks to the target: it takes ``--json`` and
    is called as ``fn(target, ui, **its own arguments)`` with the target named by the
    global options open (a :class:`~auvrig.host.client.Target`) and its
    :class:`~.output.Output`."""
    from .output import Output, json_option

    def wrap(fn):
        @functools.wraps(fn)
        def run(ctx, json_out, **args):
            with target_client(ctx) as t:
                return fn(t, Output(json_out), **args)

        return group.command(name, **kw)(json_option(click.pass_context(run)))

    return wrap


def target_client(ctx, name: str | None = None, endpoint: str | None = None):
    """A client of the target the global options name (``name``/``endpoint``: a
    command's own options instead)."""
    from ..client import Target

    o = ctx.find_root().obj
    return Target(name or o["target"], endpoint or o["connect"], o["timeout"],
                  zenoh=zenoh_settings(ctx),
                  on_malformed=lambda line: click.echo(f"auvrig: warning: {line}", err=True))


def main(argv: list[str] | None = None) -> int:
    """Console entry point: one-line errors, exit 1 on failure, 2 on bad usage."""
    try:
        rv = cli.main(args=argv, prog_name="auvrig", standalone_mode=False)
        # Without standalone mode click returns ctx.exit()'s code instead of raising.
        return rv if isinstance(rv, int) else 0
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("auvrig: interrupted", err=True)
        return 130
    except click.ClickException as exc:
        click.echo(f"auvrig: error: {exc.format_message()}", err=True)
        return EXIT_USAGE
    except AuvrigError as exc:
        click.echo(f"auvrig: error: {exc}", err=True)
        return EXIT_ERROR
    except KeyboardInterrupt:
        click.echo("auvrig: interrupted", err=True)
        return 130
    except OSError as exc:  # a path the OS refused (too long, a file where a folder goes)
        where = f"{clip(str(exc.filename), 120)}: " if exc.filename else ""
        click.echo(f"auvrig: error: {where}{exc.strerror or exc}", err=True)
        return EXIT_ERROR
    except Exception as exc:  # a bug: still one line, the trace on request
        if os.environ.get("AUVRIG_DEBUG"):
            raise
        click.echo(f"auvrig: internal error: {type(exc).__name__}: {exc} "
                   "(AUVRIG_DEBUG=1 shows the traceback)", err=True)
        return EXIT_ERROR


def console() -> None:
    """The ``auvrig`` console script."""
    sys.exit(main())


if __name__ == "__main__":
    console()
