"""``auvrig compass``: compass tools."""

from __future__ import annotations

import click

from .output import Output, json_option
from .root import cli


@cli.group()
def compass():
    """Compass tools."""


@compass.command("calibrate")
@click.argument("spin")
@click.option("--raw", "raw_col", default="heading_deg", show_default=True,
              help="Column (CSV) or signal (MCAP) of the compass's raw heading, deg.")
@click.option("--reference", "ref_col", default="reference_deg", show_default=True,
              help="Column or signal of the true heading during the spin, deg.")
@click.option("--out", "out", default="compass-calibration.toml", show_default=True)
@json_option
def compass_calibrate(spin, raw_col, ref_col, out, json_out):
    """Fit the heading error (offset, hard- and soft-iron terms) to a slow full-circle SPIN.

    SPIN is a CSV with a header line or a run log (MCAP); the table written to
    --out is what the serial-compass driver's 'calibration' setting takes.
    """
    ui = Output(json_out)
    from auvrig.drivers.calibration import fit_calibration

    raw, ref = _two_columns(spin, raw_col, ref_col)
    cal = fit_calibration(raw, ref)
    path = cal.save(out)
    ui.say(f"wrote {path}: " + ", ".join(f"{k} {v:+.3f}" for k, v in cal.coef.items())
               + f" deg; residual rms {cal.rms_deg:.3f} deg")
    ui.json({"calibration": str(path), **cal.coef, "rms_deg": cal.rms_deg,
                         "samples": len(raw)})


def _two_columns(path, a, b):
    if str(path).endswith(".mcap"):
        from auvrig.shared.runlog import read_run

        log = read_run(path)
        return log.signal(a), log.signal(b)
    from ..sysid.tables import read_columns

    cols = read_columns(path, [a, b])
    return cols[a], cols[b]
