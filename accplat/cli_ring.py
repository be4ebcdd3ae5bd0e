"""`accplat closed-ring FOLDER --fit FIT.json`: the recorded ring's drivers, fitted one by one, put back on the
closed ring from the recorded state, against the recording (accplat.closed_ring, docs/closed-ring.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer


def _number(value) -> str:
    """A reading for people: three decimals, or 'none'."""
    return "none" if value is None else f"{value:.3f}"


def _se(value) -> str:
    """' ± se' where there is one."""
    return "" if value is None else f" ± {value:.3f}"


def closed_ring(
        folder: Annotated[str, typer.Argument(help="A recorded ring: an ARED folder, as a path or relative to the "
                                                   "data directory (docs/data.md).")],
        fit: Annotated[Path, typer.Option("--fit", help="The fit file (FIT.json: one fitted model per car, as "
                                                        "`accplat calibrate TRACE --follower all --json` writes).")],
        start: Annotated[Optional[float], typer.Option(
            help="The recording's second the closed ring starts from, at its recorded positions and speeds "
                 "(default 60 s: after the drivers' start-up, docs/closed-ring.md).")] = None,
        duration: Annotated[Optional[float], typer.Option(
            help="Seconds to run and compare (default: the rest of the record).")] = None,
        noise: Annotated[float, typer.Option(
            help="Acceleration noise sigma_a [m/s^1.5] on every driver (noise.sigma_a, a Wiener process; 0: "
                 "none).")] = 0.0,
        seed: Annotated[int, typer.Option(help="The noise's seed (noise.seed).")] = 0,
        members: Annotated[int, typer.Option(help="Ensemble members with noise (common random numbers).")] = 10,
        circumference: Annotated[float, typer.Option(
            help="The ring's circumference [m] (0: the format's, 260 m for ARED).")] = 0.0,
        data_dir: Annotated[Optional[Path], typer.Option(
            "--data-dir", help="The data directory (default: $ACCPLAT_DATA, else the user cache folder).")] = None,
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (docs/closed-ring.md).")] = False):
    """Put the fitted drivers of a recorded ring back on the closed ring, from the recorded gaps and speeds at
    --start, and compare the run's mean speed, speed standard deviation and wave speed with the recording's over
    the same window."""
    from . import closed_ring as cr
    from . import data
    from . import traces as tr

    path = data.resolve(folder, data_dir)
    trace = tr.read(path, tr.Options(circumference=circumference))
    models, num, _ = cr.read_fits(fit, trace)
    out = cr.closed_ring(trace, models, num, start, duration, noise, seed, members)
    out["fit"] = str(fit)
    if as_json:
        typer.echo(json.dumps(out, indent=1))
        return
    typer.echo(f"{out['trace']}: {out['vehicles']} vehicles on {out['circumference']:g} m, {out['law']} "
               f"({out['sharing'].replace('_', '-')}), from t = {out['start']:g} s for {out['duration']:g} s")
    nz = out["noise"]
    typer.echo("  noise: none" if not nz["sigma_a"] else
               f"  noise: sigma_a = {nz['sigma_a']:g} m/s^1.5, seed {nz['seed']}, {nz['members']} members "
               "(mean ± standard error)")
    rec, ring, se = out["recording"], out["closed_ring"], out["closed_ring_se"] or {}
    typer.echo(f"  {'':<22} {'recording':>10} {'closed ring':>20}")
    for key, label in (("mean_speed", "mean speed m/s"), ("speed_std", "speed std m/s"),
                       ("wave_speed_kmh", "wave speed km/h")):
        typer.echo(f"  {label:<22} {_number(rec[key]):>10} {_number(ring[key]) + _se(se.get(key)):>20}")
    typer.echo(f"  collisions: {out['collisions']} of {nz['members']} run(s)")
