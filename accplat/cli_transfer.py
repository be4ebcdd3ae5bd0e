"""`accplat transfer FILE`: model-free string stability from a measured trace, each leader/follower pair's empirical
speed transfer |G(f)| (accplat.transfer, docs/transfer.md). Registered in accplat.cli."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from . import transfer as tf


def transfer(
        file: Annotated[str, typer.Argument(help="A measured trace: a file or an ARED folder, in any format of "
                                                 "`accplat traces`, as a path or relative to the data directory.")],
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (docs/transfer.md has its "
                                                             "keys).")] = False,
        segment: Annotated[float, typer.Option(
            "--segment", metavar="SECONDS",
            help=f"Welch segment length [s] ({tf.SEGMENT_RANGE[0]:g} to {tf.SEGMENT_RANGE[1]:g}; the resolution is "
                 f"1/SECONDS Hz; a pair's stretch must hold {tf.MIN_SEGMENTS} half-overlapping segments).")]
        = tf.SEGMENT,
        fit: Annotated[Optional[Path], typer.Option(
            "--fit", metavar="FIT.json", help="A fit file of `accplat calibrate --json` for this trace: each fitted "
                                              "car's linearised |G| at its mean speed, beside the data's.")] = None,
        figure: Annotated[Optional[Path], typer.Option(
            "--figure", metavar="PATH.png", help="Where the figure goes (default: <results>/figures/transfer-<file "
                                                 "stem>.png).")] = None,
        trace_format: Annotated[str, typer.Option(
            "--format", help="The trace's format (default: detected): tidy, openacc, ared, ngsim_chain, ngsim.")] = "",
        circumference: Annotated[float, typer.Option(
            help="A ring trace's circumference [m] (0: the format's default).")] = 0.0,
        data_dir: Annotated[Optional[Path], typer.Option(
            "--data-dir", help="Where a FILE not found as given is looked for (default: $ACCPLAT_DATA, else the user "
                               "cache folder accplat/data).")] = None):
    """Each recorded leader/follower pair's speed transfer |G(f)| = |S_lf / S_ll| (Welch's H1), kept only where the
    coherence and the leader's excitation let the data say something, with its random error, and whether the
    follower amplifies the leader's speed oscillations (true, false, or undetermined), beside the amplitude and
    peak ratios of the speeds. Writes a figure with a panel per pair."""
    from . import data
    from . import traces as tr
    from .cli import STATE
    from .config import ConfigError

    start = time.perf_counter()
    tf.check_segment(segment)
    if figure is not None and figure.suffix.lower() != ".png":
        raise ConfigError(f"--figure {figure}: allowed a .png file")
    doc = tf.read_fit(fit) if fit is not None else None
    path = data.resolve(file, data_dir)
    trace = tr.read(path, tr.Options(format=trace_format, circumference=circumference))
    report = tf.analyse(trace, segment)
    if doc is not None:
        tf.model_gains(report, doc, trace, str(fit))
    report["fit"] = None if fit is None else str(fit)
    out = figure if figure is not None else STATE["results"] / "figures" / f"transfer-{_stem(path)}.png"
    from .transfer_plot import draw

    draw(report, out)
    report["figure"] = str(out)
    report["seconds"] = time.perf_counter() - start
    if as_json:
        typer.echo(json.dumps(report))
        return
    typer.echo(f"{report['trace']}: {report['format']}, {report['fs_hz']:g} Hz; Welch segments of "
               f"{report['segment_s']:g} s ({report['nperseg']} samples, resolution {1 / report['segment_s']:.3g} "
               f"Hz); H1 = S_lf/S_ll kept where 0 < f <= {tf.F_MAX:g} Hz, the coherence passes and the leader's "
               f"spectrum is >= {tf.LEADER_FLOOR:g} x its floor; amplifies: some kept |G| - {tf.Z:g} sigma > 1")
    for row in report["pairs"]:
        typer.echo("")
        typer.echo(f"vehicle {row['follower']} ({row['follower_label']}) behind {row['leader']} "
                   f"({row['leader_label']}): " + _words(row))
        if row.get("segments") is None:
            continue
        typer.echo(f"  {row['stretch'][0]:g} to {row['stretch'][1]:g} s, {row['segments']} segments "
                   f"({row['effective_segments']:.3g} effective), coherence threshold "
                   f"{row['coherence_threshold']:.3g}; amplitude ratio {row['amplitude_ratio']:.3g}, peak ratio "
                   f"{row['peak_ratio']:.3g}")
        if not row["kept_hz"]:
            typer.echo(f"  {row['why']}")
            continue
        model = row.get("model_gain")
        typer.echo(f"  {'f Hz':>7} {'|G|':>7} {'sigma':>7} {'coh':>5}" + (f" {'model':>7}" if model else ""))
        for k, f in enumerate(row["kept_hz"]):
            typer.echo(f"  {f:>7.3f} {row['gain'][k]:>7.3f} {row['gain_error'][k]:>7.3f} {row['coherence'][k]:>5.2f}"
                       + (f" {model[k]:>7.3f}" if model else ""))
    typer.echo("")
    typer.echo(f"transfer: figure -> {out} ({report['seconds']:.1f} s)")


def _words(row: dict) -> str:
    """A pair's verdict in words."""
    if row.get("segments") is None:
        return f"not estimated: {row['why']}"
    if row["band_hz"] is None:
        return "undetermined (nothing kept)"
    band = f"kept {row['band_hz'][0]:.3g}-{row['band_hz'][1]:.3g} Hz ({len(row['kept_hz'])} frequencies), " \
           f"max |G| {row['gain_max']:.3g}"
    said = {True: "AMPLIFIES (some kept |G| significantly above 1)",
            False: "attenuates (every kept |G| significantly below 1)"}.get(
        row["amplifies"], "undetermined (no kept |G| significantly above 1, not all significantly below)")
    return f"{said}; {band}"


def _stem(path: Path) -> str:
    """The trace's name without .gz and its suffix (an ARED folder: its name)."""
    name = path.name[:-3] if path.name.endswith(".gz") else path.name
    return Path(name).stem
