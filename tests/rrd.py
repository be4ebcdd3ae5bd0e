"""Reading a written .rrd back in tests, with rerun's own reader: its chunks of one entity, a static component's
value, and a temporal component's rows by time."""

import numpy as np
from rerun.chunk import RrdReader


def chunks(path, entity, **flt):
    return [c for c in RrdReader(path).store().stream().filter(content=entity, **flt) if c.entity_path == entity]


def static_column(path, entity, component):
    for c in chunks(path, entity, is_static=True):
        batch = c.to_record_batch()
        if component in batch.schema.names:
            return batch.column(component).to_pylist()[0]
    raise KeyError(component)


def temporal_column(path, entity, component):
    """(times [s], per-row values) of a temporal component, all chunks, sorted by time."""
    rows = []
    for c in chunks(path, entity, is_static=False):
        batch = c.to_record_batch()
        if component in batch.schema.names:
            times = batch.column("time").to_numpy(zero_copy_only=False).astype("timedelta64[ns]").astype(np.int64)
            rows += list(zip(times / 1e9, batch.column(component).to_pylist()))
    rows.sort(key=lambda r: r[0])
    return [r[0] for r in rows], [r[1] for r in rows]
