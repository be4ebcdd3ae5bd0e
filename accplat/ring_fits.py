"""The fits a closed ring is built from (docs/closed-ring.md): orchestration around `accplat.api.calibrate`, kept
out of accplat.closed_ring, whose source keys the tables that use it (the API is not a numeric module)."""

from __future__ import annotations

from .config import ConfigError


def build_fits(path, law: str, share: str, results_dir, progress=None) -> dict:
    """FIT.json's document for the ring trace at `path`, no recordings, the fits stored (and found again) under
    `results_dir`: `share` 'per_driver', every car fitted with `law` (FITS) on its own behind its recorded leader
    (`accplat.api.calibrate(follower="all")`, whose report is the document); 'shared', one set for the whole platoon
    behind the recorded first car (follower 0), given to every car (`car_entry`). progress(law, share, n, result)
    after each fit (n: the car, 0 for the platoon's)."""
    import time

    from . import api, traces
    from .closed_ring import FIT_DT, FIT_SEARCH, FITS, SHARINGS, car_entry, fits_document

    if share not in SHARINGS:
        raise ConfigError(f"sharing = {share!r}: allowed {', '.join(SHARINGS)}")
    names, bounds = FITS[law]
    trace = traces.read(path)
    start = time.perf_counter()
    settings = dict(law=law, fit=names, bounds=bounds, record=False, results_dir=results_dir, dt=FIT_DT,
                    **FIT_SEARCH)
    if share == "per_driver":
        got = api.calibrate(str(path), follower="all", **settings)
        if progress is not None:
            progress(law, share, 0, got)
        return dict(got.report, trace=trace.path)
    shared = api.calibrate(str(path), follower=0, **settings)
    if progress is not None:
        progress(law, share, 0, shared)
    cars = []
    for c, v in enumerate(trace.vehicles):
        ahead = trace.ahead_index(c)
        leader = None if ahead is None else trace.vehicles[ahead].number
        cars.append(car_entry(shared, v.number, v.label, leader))
    return fits_document(trace, cars, [law], time.perf_counter() - start)
