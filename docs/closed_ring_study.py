"""The closed Arizona ring from fitted human drivers (docs/closed-ring.md): ARED experiment A's 20 drivers fitted
with idm, ovm and linear_acc, each car on its own behind its recorded leader (per driver) and one set for the
platoon (shared), put back on the closed 260 m ring from the recorded state at 60 s, with and without acceleration
noise, against the recording over the same 356 s. Writes the fit files and the numbers to RESULTS/closed_ring/
and prints the table of docs/closed-ring.md. Needs the ared_ring_expA dataset (ACCPLAT_DATA, or accplat data
fetch ared_ring_expA); the fits are stored under RESULTS (default results/) and found there again.

    .venv/bin/python docs/closed_ring_study.py [RESULTS_DIR]
"""

import json
import sys
import time
from pathlib import Path

from accplat import closed_ring as cr
from accplat import data, ring_fits, traces

LAWS = ("idm", "ovm", "linear_acc")
# Acceleration noise [m/s^1.5] (noise.sigma_a, a Wiener process on each driver's acceleration; Treiber and Kesting's
# IDM with noise): 0.1, the value ext12 and ext13 take, and 0.3, three times it, where a human's acceleration
# residuals reach (docs/closed-ring.md, "Noise").
NOISE = (0.0, 0.1, 0.3)
SEED = 0


def fit_file(path: Path, out: Path, law: str, share: str) -> Path:
    """FIT.json of one law and sharing under `out`, built once: a stored fit file is read back as it is, whatever
    the code version (which keys the calibrations stored under `out`'s parent)."""
    target = out / f"fit_{law}_{share}.json"
    if not target.exists():
        doc = ring_fits.build_fits(path, law, share, out.parent, progress=lambda law, share, n, got: print(
            f"  fitted {law} {share}: " + (f"{len(got.report['cars'])} cars" if "cars" in got.report else
                                           f"rmse_gap {got.report['rmse_gap']:.3f} m")
            + f", {got.report['seconds']:.0f} s{' (stored)' if got.cache_hit else ''}", file=sys.stderr, flush=True))
        cr.write_json(target, doc)
    return target


def fit_files(path: Path, out: Path) -> dict:
    """FIT.json per law and sharing (`fit_file`)."""
    return {(law, share): fit_file(path, out, law, share) for law in LAWS for share in cr.SHARINGS}


def fmt(value, se=None, digits=2) -> str:
    """A table cell: the value (± its standard error), or '-'."""
    if value is None:
        return "-"
    return f"{value:.{digits}f}" + ("" if se is None else f" ± {se:.{digits}f}")


def main(results: Path) -> None:
    path = data.resolve("ared_ring_expA")
    out = results / "closed_ring"
    out.mkdir(parents=True, exist_ok=True)
    trace = traces.read(path)
    files = fit_files(path, out)
    rows, start = [], time.perf_counter()
    for (law, share), fit in files.items():
        models, num, _ = cr.read_fits(fit, trace)
        for sigma in NOISE:
            got = cr.closed_ring(trace, models, num, sigma_a=sigma, seed=SEED)
            got["fit"] = str(fit)
            rows.append(got)
    cr.write_json(out / "study.json", dict(rows=rows, seconds=time.perf_counter() - start))
    rec = rows[0]["recording"]
    print(f"start {rows[0]['start']:g} s, duration {rows[0]['duration']:g} s; recording: mean speed "
          f"{rec['mean_speed']:.3f} m/s, speed std {rec['speed_std']:.3f} m/s (per car "
          f"{rec['speed_std_vehicle_min']:.2f} to {rec['speed_std_vehicle_max']:.2f}), wave speed "
          f"{rec['wave_speed_kmh']:.2f} km/h, period {rec['period_s']:.1f} s")
    print()
    print("| law | sharing | sigma_a m/s^1.5 | mean speed m/s | speed std m/s | std, 2nd half m/s | per-car std m/s | "
          "wave speed km/h | period s | collisions |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    print(f"| recording | | | {fmt(rec['mean_speed'])} | {fmt(rec['speed_std'])} | "
          f"{fmt(rec['speed_std_second_half'])} | "
          f"{rec['speed_std_vehicle_min']:.2f}–{rec['speed_std_vehicle_max']:.2f} | "
          f"{fmt(rec['wave_speed_kmh'], None, 1)} | {fmt(rec['period_s'], None, 1)} | |")
    for r in rows:
        ring, se = r["closed_ring"], r["closed_ring_se"] or {}
        per_car = "-" if ring["speed_std_vehicle_min"] is None else \
            f"{ring['speed_std_vehicle_min']:.2f}–{ring['speed_std_vehicle_max']:.2f}"
        print(f"| {r['law']} | {r['sharing'].replace('_', '-')} | {r['noise']['sigma_a']:g} | "
              f"{fmt(ring['mean_speed'], se.get('mean_speed'))} | {fmt(ring['speed_std'], se.get('speed_std'))} | "
              f"{fmt(ring['speed_std_second_half'], se.get('speed_std_second_half'))} | "
              f"{per_car} | {fmt(ring['wave_speed_kmh'], se.get('wave_speed_kmh'), 1)} | "
              f"{fmt(ring['period_s'], se.get('period_s'), 1)} | {r['collisions']} of {r['noise']['members']} |")
    print()
    for (law, share), fit in files.items():
        doc = json.loads(fit.read_text())
        cars = doc["cars"] if share == "per_driver" else doc["cars"][:1]
        print(f"{law} {share}: " + "; ".join(
            f"car {c['number']}: " + ", ".join(f"{k} {v:.3g}" for k, v in c["parameters"].items())
            + f" (rmse_gap {c['rmse_gap']:.2f} m)" for c in cars))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results"))
