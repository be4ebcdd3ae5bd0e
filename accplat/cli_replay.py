"""`accplat replay FILE --fit FIT.json`: the measured platoon replayed in closed loop behind its recorded first
vehicle, each follower with its own fitted model, against the recording (accplat.replay, docs/replay.md).

accplat.cli registers the command (with its user_errors); this module imports nothing heavy at load time (the
replay, matplotlib and rerun are imported where the command runs), so `accplat --help` stays fast.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Optional

import typer


def _fmt(x, spec: str = ".3g") -> str:
    """A number of the table, '-' for none."""
    return "-" if x is None else format(x, spec)


def replay(
        file: Annotated[str, typer.Argument(help="The measured trace: a file or an ARED folder in any format of "
                                                 "`accplat traces`, as a path or relative to the data directory.")],
        fit: Annotated[Path, typer.Option("--fit", help="The fit file of this trace: what `accplat calibrate FILE "
                                                       "--follower all --json > FIT.json` writes.")],
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (docs/replay.md has its keys).")]
        = False,
        figure: Annotated[Optional[Path], typer.Option(
            "--figure", help="The figure (.png), inside the results directory (relative paths are taken from it); "
                             "default figures/replay-<file stem>.png there.")] = None,
        record: Annotated[Optional[Path], typer.Option(
            "--record", help="The Rerun recording (.rrd), inside the results directory; default beside the figure, "
                             "replay-<file stem>.rrd.")] = None,
        no_record: Annotated[bool, typer.Option("--no-record", help="Write no recording.")] = False,
        trace_format: Annotated[str, typer.Option("--format", help="The trace's format (default: detected from the "
                                                                  "file): tidy, openacc, ared, ngsim_chain, "
                                                                  "ngsim.")] = "",
        columns: Annotated[str, typer.Option(help="A tidy trace's column names where they differ: "
                                                  "time=Time,speed=Speed1,...")] = "",
        circumference: Annotated[float, typer.Option(help="A ring trace's circumference [m] (0: the format's "
                                                          "default, ARED 260 m).")] = 0.0,
        data_dir: Annotated[Optional[Path], typer.Option(
            "--data-dir", help="Where a FILE not found as given is looked for (default: $ACCPLAT_DATA, else the "
                               "user cache folder accplat/data).")] = None):
    """Replay a measured platoon: its first vehicle as recorded, every follower with its own fitted model from
    FIT.json, each following the simulated car ahead (closed loop: errors propagate), from the first sample where
    every car has a recorded speed and gap to the first vehicle's last sample, stopped at a collision.

    Prints per follower the RMSE of replayed minus recorded speed and gap (and the open loop's: each car alone
    behind the recorded car ahead), how the error grows along the platoon, and any collision; writes a figure of
    recorded against replayed speed and a Rerun recording with both platoons side by side in the road view.
    """
    from . import config, data, replay as rp, replay_plot, replay_recording
    from .cli import STATE, _confined, fail
    from .kinds.calibration import Sweep, read_options
    from . import traces

    if no_record and record is not None:
        fail("--record and --no-record: give one of them")
    path = data.resolve(file, data_dir)
    sweep = config.build_section(Sweep, "sweep", dict(format=trace_format, columns=columns,
                                                      circumference=circumference))
    trace = traces.read(path, read_options(sweep))
    fit_doc = rp.read_fit(fit)
    rep = rp.replay(trace, fit_doc, fit, file)
    stem = rp.default_stem(path)
    fig_path = _confined(figure, ".png") if figure is not None else STATE["results"] / "figures" / f"replay-{stem}.png"
    rrd_path = None if no_record else (_confined(record, ".rrd") if record is not None else
                                       fig_path.with_suffix(".rrd"))
    fit_sha = hashlib.sha256(Path(fit).read_bytes()).hexdigest()
    inputs = dict(trace=str(path), trace_sha256=trace.sha256, fit=str(fit), fit_sha256=fit_sha)
    key = hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:16]
    replay_plot.draw(rep, fig_path, key)
    if rrd_path is not None:
        replay_recording.write(rrd_path, rep, inputs, key)
    report = dict(rep.report, figure=str(fig_path), recording=None if rrd_path is None else str(rrd_path))
    if as_json:
        typer.echo(json.dumps(report))
        return
    r = report
    numbers = [v["number"] for v in r["vehicles"]]
    typer.echo(f"replay of {r['trace']} ({r['format']}): vehicles {', '.join(map(str, numbers))} behind recorded "
               f"vehicle {r['leader']['number']} ({r['leader']['label']}), closed loop, from t_start = "
               f"{r['t_start']:g} s (the first sample where every car has a recorded speed and gap) to "
               f"{r['t_end']:g} s, dt {r['dt']:g} s, {r['samples']} samples")
    typer.echo(f"  {'vehicle':>7} {'label':<16} {'law':<10} {'RMSE v':>8} {'max|e v|':>8} {'RMSE gap':>8} "
               f"{'max|e gap|':>10} {'open loop v':>11} {'gap':>7} {'fit gap':>7}")
    for v in r["vehicles"]:
        typer.echo(f"  {v['number']:>7} {v['label'][:16]:<16} {v['law']:<10} {_fmt(v['rmse_speed']):>8} "
                   f"{_fmt(v['max_abs_error_speed']):>8} {_fmt(v['rmse_gap']):>8} {_fmt(v['max_abs_error_gap']):>10} "
                   f"{_fmt(v['open_loop_rmse_speed']):>11} {_fmt(v['open_loop_rmse_gap']):>7} "
                   f"{_fmt(v['fit_rmse_gap']):>7}")
    typer.echo("  (RMSE v in m/s, gap in m; open loop: each car alone behind the recorded car ahead; fit gap: the "
               "fit's own RMSE from FIT.json)")
    for q, unit in (("rmse_speed", "m/s"), ("rmse_gap", "m")):
        g = r["growth"][q]
        if g["slope"] is not None:
            typer.echo(f"growth along the platoon, {q}: {g['slope']:+.3g} {unit} per car (least squares), last / "
                       f"first {_fmt(g['ratio_last_first'])}")
    c = r["collision"]
    typer.echo(f"COLLISION: vehicle {c['vehicle']} ({c['label']}) at t = {c['time']:.2f} s; the replay stops there "
               "and the scores cover the run before it" if c else "no collision")
    typer.echo(f"replay: figure -> {fig_path}")
    if rrd_path is not None:
        typer.echo(f"replay: recording -> {rrd_path}")
    typer.echo(f"replay: {r['seconds']:.3f} s (the runs and the scores)")
