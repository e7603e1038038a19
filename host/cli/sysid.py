"""``auvrig sysid``: the paper's identification methods, compare, discover, import-log."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from auvrig.shared.errors import AuvrigError
from auvrig.shared.safefile import write_regular

from .output import Output, json_option
from .root import cli, parse_assignments


@cli.group()
def sysid():
    """System identification: the paper's methods."""


@sysid.command("damping")
@click.option("--table", "table", required=True, metavar="FILE.csv",
              help="Steady speeds and the forces that held them: columns speed, force (SI).")
@click.option("--axis", type=click.Choice(["surge", "sway", "yaw"]), default="surge",
              show_default=True)
@click.option("--plot", metavar="FIG.png", help="Also draw the points and both fits.")
@json_option
def sysid_damping(table, axis, plot, json_out):
    """Per-point X_uu = tau/u^2 (the paper's Table 1) and quadratic / linear+quadratic fits."""
    ui = Output(json_out)
    from ..sysid.damping import AXES, identify_damping
    from ..sysid.tables import read_columns

    cols = read_columns(table, ["speed", "force"], min_rows=3)
    r = identify_damping(cols["speed"], cols["force"], axis)
    lin, quad = AXES[axis]
    if not ui.json_on_stdout:
        for p in r["points"]:
            c = "-" if p[quad] is None else f"{p[quad]:.3f}"
            click.echo(f"  speed {p['speed']:7.3f}  force {p['force']:8.3f}  {quad} {c}")
        q, lq = r["quadratic"], r["linear_quadratic"]
        click.echo(f"grand average {quad} {r['grand_average'][quad]:.3f} (as the paper's table)")
        click.echo(f"quadratic:        {quad} = {q[quad]:.4f}  95% [{q[quad + '_ci95'][0]:.4f}, "
                   f"{q[quad + '_ci95'][1]:.4f}]")
        click.echo(f"linear+quadratic: {lin} = {lq[lin]:.4f} [{lq[lin + '_ci95'][0]:.4f}, "
                   f"{lq[lin + '_ci95'][1]:.4f}], {quad} = {lq[quad]:.4f} "
                   f"[{lq[quad + '_ci95'][0]:.4f}, {lq[quad + '_ci95'][1]:.4f}]")
        click.echo(f"the data support: {r['supported']} (F test p = {r['f_test_p']:.3g})")
    if plot:
        from ..figures import damping_figure

        r["figure"] = str(damping_figure(cols["speed"], cols["force"], r, plot))
    ui.json(r)


@sysid.command("thruster")
@click.option("--table", metavar="FILE.csv", help="Thrust tests: columns voltage, thrust.")
@click.option("--speed", "speed_file", metavar="FILE.csv",
              help="Propeller record: t_s, voltage and speed_rps (or counts with --cpr).")
@click.option("--cpr", type=int, default=24, show_default=True,
              help="Encoder counts per revolution (when the record has counts).")
@json_option
def sysid_thruster(table, speed_file, cpr, json_out):
    """Thrust per volt (eq. 7a, correlation factor) and the propeller's FOPDT speed model."""
    ui = Output(json_out)
    from ..sysid.tables import read_columns
    from ..sysid.thruster import fit_fopdt, fit_thrust, speed_from_counts

    if not table and not speed_file:
        raise AuvrigError("give --table (thrust tests), --speed (a speed record) or both")
    out = {}
    if table:
        cols = read_columns(table, ["voltage", "thrust"], min_rows=3)
        out["thrust"] = r = fit_thrust(cols["voltage"], cols["thrust"])
        click.echo(f"f_T = {r['f_T']:.3f} N/V, 95% [{r['f_T_ci95'][0]:.3f}, "
                   f"{r['f_T_ci95'][1]:.3f}], correlation {r['correlation']:.3f}",
                   err=ui.json_on_stdout)
    if speed_file:
        cols = read_columns(speed_file, ["t_s", "voltage"], min_rows=20,
                            optional=("speed_rps", "counts"))
        if "speed_rps" in cols:
            speed = cols["speed_rps"]
        elif "counts" in cols:
            speed = speed_from_counts(cols["t_s"], cols["counts"], cpr)
        else:
            raise AuvrigError(f"{speed_file}: needs a 'speed_rps' or a 'counts' column")
        out["speed"] = r = fit_fopdt(cols["t_s"], cols["voltage"], speed)
        ui.say(f"propeller: gain {r['gain']:.4f} rev/s/V, time constant "
                   f"{r['time_constant_s']:.3f} s, dead time {r['delay_s']:.2f} s, "
                   f"fit {r['fit_percent']:.1f} %")
    ui.json(out)


def _model_and_run(help_model: str):
    """``--model`` and ``--measured``, as ``compare`` and ``discover`` take them."""
    def wrap(fn):
        fn = click.option("--measured", "measured", required=True, metavar="RUN",
                          help="Measured run: the CSV of docs/model.md, or one of the "
                               "project's run logs (.mcap).")(fn)
        return click.option("--model", "model_ref", required=True, metavar="MODEL",
                            help=help_model)(fn)
    return wrap


@sysid.command("compare")
@_model_and_run("Model file or preset with thruster_v and fin_deg inputs (e.g. paper).")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="Override a model parameter for the comparison.")
@click.option("--plot", metavar="FIG.png", help="Overlay of measured and simulated.")
@click.option("--inputs", "inputs", type=click.Choice(["hold", "linear"]), default="hold",
              show_default=True, help="Replay the measured inputs held from sample to "
              "sample, or interpolated (as `sysid discover` does).")
@json_option
def sysid_compare(model_ref, measured, sets, plot, inputs, json_out):
    """Replay a measured run's inputs through MODEL; report the gap channel by channel."""
    ui = Output(json_out)
    from auvrig.shared.model import load_model

    from ..sysid.compare import compare
    from ..sysid.measured import load_measured

    spec = load_model(model_ref)
    spec = spec.with_params(parse_assignments(spec, sets))
    run = load_measured(measured)
    found = compare(spec, run, inputs=inputs)
    r, sim = found.report, found.simulated
    if not ui.json_on_stdout:
        for name, c in r["channels"].items():
            fit = "-" if c["fit_percent"] is None else f"{c['fit_percent']:.1f} %"
            p_white = r["residuals"][name]["p_white"]
            # Ljung-Box: a small p says the residual is not white noise, i.e. the
            # model misses something that has a pattern in time.
            white = "like noise" if p_white >= 0.05 else "patterned (not noise)"
            click.echo(f"{name:12s} rms {c['rms']:8.3f} {c['units']:5s} fit {fit:>8s}  "
                       f"max {c['max_abs']:.3f} at {c['t_at_max_s']:.1f} s  "
                       f"residual {white}, p = {p_white:.2g}")
            d = c.get("drift")
            if d:
                click.echo(f"  drifting: {d['rate_per_s']:+.3g} {c['units']}/s from "
                           f"{d['from_s']:.1f} s ({100 * d['explains']:.0f} % of the error)"
                           + (f", following {d['follows']}" if d["follows"] else ""))
            for inp, xc in r["residuals"][name]["xcorr"].items():
                if xc["at_edge"] and xc["max_abs"] >= 0.3:
                    click.echo(f"  follows {inp} at a lag of {xc['lag_s']:+.2f} s, the edge "
                               f"of the +-{xc['searched_s']:.2f} s searched: it may be longer")
        click.echo(f"position rms {_metres(r['position_rms_m'])}, heading rms "
                   f"{r['heading_rms_deg']:.2f} deg; gap score {r['score']:.3f} (RMS of "
                   "position in m and heading in tens of degrees, per sample; 0 is a "
                   "perfect match)")
        for w in r["windows"][:3]:
            click.echo(f"  {100 * w['share']:4.0f} % of the gap in {w['t0_s']:.1f}-"
                       f"{w['t1_s']:.1f} s ({w['regime']})")
        per_time = {k: v for k, v in r["gap_per_time_by_regime"].items() if v is not None}
        if per_time:
            click.echo("  gap per share of time: " + ", ".join(
                f"{k} {v:.2g}x" for k, v in sorted(per_time.items(), key=lambda kv: -kv[1])))
    if plot:
        from ..figures import compare_figure

        r["figure"] = str(compare_figure(
            run, sim, plot, title=f"{spec.name} against {Path(run.source).name}: gap score "
                                  f"{r['score']:.3g} (position rms "
                                  f"{_metres(r['position_rms_m'])}, heading rms "
                                  f"{r['heading_rms_deg']:.2f} deg)"))
    ui.json(r)


@sysid.command("discover")
@_model_and_run("The model to improve (a file or a preset, e.g. paper).")
@click.option("--effects", "effects", metavar="A,B,...",
              help="Only these candidates (default: the whole library).")
@click.option("--write-model", "write_model", metavar="NEW.toml",
              help="Write the model with the effects added and their fitted values.")
@click.option("--report", "report_dir", metavar="DIR",
              help="Write figures: measured, before and after; residuals before and after.")
@json_option
def sysid_discover(model_ref, measured, effects, write_model, report_dir, json_out):
    """Find the physical effect MODEL is missing to explain RUN (or say none)."""
    ui = Output(json_out)
    from auvrig.shared.model import load_model

    from ..sysid.discover import EFFECTS, Settings, discover
    from ..sysid.measured import load_measured

    spec = load_model(model_ref)
    run = load_measured(measured)
    st = Settings()
    if effects:
        st.effects = tuple(e.strip() for e in effects.split(",") if e.strip())
        bad = [e for e in st.effects if e not in EFFECTS]
        if bad:
            raise AuvrigError(f"--effects: unknown effect '{bad[0]}' "
                              f"(known: {', '.join(EFFECTS)})")
    quiet = ui.json_on_stdout
    found = discover(spec, run, st, progress=None if quiet else
                     (lambda msg: click.echo(msg, err=True)))
    r = found.report
    if write_model:
        names = ", ".join(e["name"] for e in r["effects"]) or "none"
        text = spec.text_with(r["model_values"], f"{spec.name} with effects found by auvrig "
                              f"sysid discover on {run.source}: {names}")
        write_regular(write_model, text.encode())
        r["model_file"] = str(write_model)
    if report_dir:
        from ..figures import compare_figure, residuals_figure

        d = Path(report_dir)
        d.mkdir(parents=True, exist_ok=True)
        sims = {"before": found.before.simulated, "after": found.after.simulated}
        named = ", ".join(e["name"] for e in r["effects"]) or "nothing named"
        title = (f"{spec.name} on {Path(run.source).name}, before and after ({named}): "
                 f"{r['verdict']}, gap {r['gap_before']['score']:.3g} -> "
                 f"{r['gap_after']['score']:.3g}")
        r["figures"] = [str(compare_figure(run, sims, d / "overlay.png", title=title)),
                        str(residuals_figure(run, sims, d / "residuals.png",
                                             windows=r["residual"]["windows"]
                                             if r["residual"]["unexplained"] else (),
                                             title=title))]
    if not quiet:
        click.echo(r["summary"])  # the verdict in words first
        for e in r["effects"]:
            vals = ", ".join(f"{p['name']} = {p['value']:.4g}"
                             + (f" [{p['interval'][0]:.3g}, {p['interval'][1]:.3g}]"
                                if p["interval"] else
                                " (on its search bound)" if p.get("at_bound") else
                                " (zero: absent)" if p["name"] in e.get("zero_parts", ())
                                else " (not determined by this run)")
                             for p in e["detail"])
            alias = f"; cannot be told from {', '.join(e['aliases'])}" if e["aliases"] \
                else ""
            click.echo(f"effect {e['name']}: {vals}{alias}")
        b, a = r["gap_before"], r["gap_after"]
        click.echo(f"gap before: heading {b['heading_rms_deg']:.2f} deg, position "
                   f"{_metres(b['position_rms_m'])}, score {b['score']:.3f}; after: heading "
                   f"{a['heading_rms_deg']:.2f} deg, position {_metres(a['position_rms_m'])}, "
                   f"score {a['score']:.3f} ({100 * r['gap_shrink']:.0f} % smaller; each "
                   "model from its fitted start"
                   + (", the steps timed)" if r.get("gap_steps_timed") else ")"))
    ui.json(r)


def _metres(v: float | None) -> str:
    return "not measured" if v is None else f"{v:.3f} m"


def _mapping_options(options):
    """``(flag, type, default, help)`` options, in order, with their defaults shown."""
    def wrap(fn):
        for flag, kind, default, text in reversed(options):
            fn = click.option(flag, type=kind, default=default, show_default=True,
                              help=text)(fn)
        return fn
    return wrap


@sysid.command("import-log")
@click.argument("log_file", metavar="FILE")
@click.option("--out", "out", metavar="RUN.csv",
              help="Measured-run CSV to write (default: FILE's name with -measured.csv).")
@_mapping_options((("--thruster-channel", int, 1, "Servo output of the thruster."),
                   ("--fin-channel", int, 2, "Servo output of the fin."),
                   ("--center-us", float, 1500.0, "PWM of 0 V and 0 deg."),
                   ("--half-range-us", float, 400.0, "PWM from the centre to full scale."),
                   ("--thruster-full-v", float, 10.0, "Thruster voltage at full-scale PWM."),
                   ("--fin-full-deg", float, 35.0, "Fin angle at full-scale PWM.")))
@click.option("--start", "start_s", type=float, metavar="S",
              help="From this time (s on the log's clock from its first heading sample).")
@click.option("--end", "end_s", type=float, metavar="S", help="Up to this time (s).")
@click.option("--armed-only", is_flag=True,
              help="Only while the vehicle is armed (the longest armed span).")
@click.option("--accept-bad-crc", is_flag=True,
              help="Read frames that fail their checksum too (some ground stations write "
                   "them wrongly); counted either way.")
@json_option
def sysid_import_log(log_file, out, thruster_channel, fin_channel, center_us, half_range_us,
                     thruster_full_v, fin_full_deg, start_s, end_s, armed_only, accept_bad_crc,
                     json_out):
    """Turn an ArduPilot DataFlash log (.bin) or telemetry log (.tlog) into a measured-run
    CSV (docs/model.md's format) for `sysid compare`; ends with one summary: rows, span,
    positions, what was masked and why."""
    ui = Output(json_out)
    from auvrig.shared.mavmap import PwmMap

    from ..sysid.importlog import LogMapping, import_log, write_measured_csv
    from ..sysid.measured import metadata_path

    try:
        pwm = PwmMap(center_us, half_range_us, thruster_full_v, fin_full_deg)
    except ValueError as exc:
        raise AuvrigError(str(exc).replace("_", "-")) from None
    mapping = LogMapping(thruster_channel, fin_channel, pwm)
    bar = None
    if not ui.json_on_stdout and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=100, unit="%", desc=Path(log_file).name[:24], leave=False)

    def progress(fraction):
        if bar is not None:
            bar.update(round(100 * fraction) - bar.n)

    try:
        found = import_log(log_file, mapping, start_s=start_s, end_s=end_s,
                           armed_only=armed_only, accept_bad_crc=accept_bad_crc,
                           progress=progress)
    finally:
        if bar is not None:
            bar.close()
    cols, report = found.columns, found.report
    out = Path(out) if out else Path(log_file).with_name(Path(log_file).stem + "-measured.csv")
    write_measured_csv(cols, out, found.metadata)
    for line in report.lines():
        ui.say(line)
    ui.say(f"wrote {out} and {metadata_path(out).name} (what the log says of its vehicle)")
    t = cols["t_s"]
    ui.json({"measured": str(out), "metadata_file": str(metadata_path(out)),
             "samples": int(t.size), "duration_s": float(t[-1]),
             "columns": list(cols), "report": report.as_dict(), "metadata": found.metadata,
             "mapping": {"thruster_channel": thruster_channel, "fin_channel": fin_channel,
                         "center_us": center_us, "half_range_us": half_range_us,
                         "thruster_full_v": thruster_full_v, "fin_full_deg": fin_full_deg}})


@sysid.command("added-mass")
@click.option("--length", "length_m", type=float, required=True, help="Hull length (m).")
@click.option("--diameter", "diameter_m", type=float, required=True, help="Hull diameter (m).")
@click.option("--rho", "rho", type=float, default=1000.0, show_default=True,
              help="Water density (kg/m^3).")
@json_option
def sysid_added_mass(length_m, diameter_m, rho, json_out):
    """Slender-body strip-theory added mass of a cylinder-like hull (Fossen)."""
    ui = Output(json_out)
    from ..sysid.added_mass import added_mass

    r = added_mass(length_m, diameter_m, rho)
    if not ui.json_on_stdout:
        for k in ("X_udot", "Y_vdot", "N_rdot"):
            click.echo(f"{k:7s} = {r[k]:9.3f} {r['units'][k]:7s} ({r['methods'][k]})")
    ui.json(r)


@sysid.command("synth")
@click.argument("kind", type=click.Choice(["damping", "thruster", "propeller", "run", "spin"]))
@click.option("--out", "out", metavar="FILE.csv", required=True, help="The CSV to write.")
@click.option("--axis", type=click.Choice(["surge", "sway", "yaw"]), default="surge",
              show_default=True, help="damping: which axis's tow tests.")
@click.option("--effect", default=None, metavar="NAME",
              help="run: an effect of the library hidden in it (sysid discover finds it).")
@click.option("--seed", type=click.IntRange(0, 2**31), default=0, show_default=True,
              help="Seed of the sensor noise.")
@json_option
def sysid_synth(kind, out, axis, effect, seed, json_out):
    """Example data of the reference model (docs/model.md) in the shape each command reads:
    damping (speed, force), thruster (voltage, thrust), propeller (t_s, voltage,
    speed_rps), run (the measured-run CSV), spin (heading_deg, reference_deg)."""
    import numpy as np

    from ..sysid import examples
    from ..sysid.effects import EFFECTS

    ui = Output(json_out)
    if effect is not None and effect not in EFFECTS:
        raise AuvrigError("--effect goes with 'run' and names an effect of the library "
                          f"({', '.join(EFFECTS)})")
    if effect is not None and kind != "run":
        raise AuvrigError("--effect goes with 'run' only")
    maker = {"damping": lambda: examples.damping(axis, seed),
             "run": lambda: examples.run(seed, effect)}.get(
        kind, lambda: getattr(examples, kind)(seed))
    cols, what = maker()
    names = list(cols)
    table = np.column_stack([np.asarray(cols[n], float) for n in names])
    lines = [",".join(names)] + [",".join(f"{v:.6g}" for v in row) for row in table]
    write_regular(out, ("\n".join(lines) + "\n").encode())
    ui.result({"kind": kind, "out": out, "rows": int(table.shape[0]), "columns": names,
               "what": what}, f"wrote {out}: {table.shape[0]} rows of {', '.join(names)} "
               f"({what})")
