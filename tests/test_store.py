import os
from pathlib import Path

import pandas as pd
import pytest

from accplat import store


def test_metadata_round_trip(tmp_path):
    path = tmp_path / "x" / "abc.parquet"
    table = pd.DataFrame({"alpha": [0.1, 0.2], "collided": [True, False]})
    meta = {"hash": "abc", "config": {"model": {"alpha": 1.0}}, "timings": {"wall_s": 1.5}}
    store.write_table(path, table, meta)
    back, meta_back = store.read_table(path)
    pd.testing.assert_frame_equal(back, table)
    assert {k: v for k, v in meta_back.items() if k != "data_sha256"} == meta
    assert meta_back["data_sha256"] == store.data_sha256(table)
    assert store.cached(path, "abc") and not store.cached(path, "other")
    assert store.cached(path, "abc", meta["config"])
    assert store.check_cached(path, "abc", {"model": {"alpha": 2.0}}) == "stored config does not match its hash"


def test_failed_write_leaves_nothing(tmp_path):
    path = tmp_path / "t.parquet"

    def boom(tmp):
        tmp.write_bytes(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        store.atomic_write_bytes(path, boom)
    assert os.listdir(tmp_path) == []


def test_truncated_table_is_not_a_cache_hit(tmp_path):
    path = tmp_path / "abc.parquet"
    store.write_table(path, pd.DataFrame({"a": range(1000)}), {"hash": "abc"})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    assert not store.cached(path, "abc")


def test_stale_temp_from_a_dead_writer_is_removed_but_a_live_one_is_kept(tmp_path):
    import fcntl

    stale = tmp_path / ".t.parquet.abc.tmp"
    stale.write_bytes(b"half")
    live = tmp_path / ".t.parquet.def.tmp"
    live.write_bytes(b"busy")
    fd = os.open(live, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        removed = store.clean_stale_temps(tmp_path)
    finally:
        os.close(fd)
    assert removed == [stale] and live.exists() and not stale.exists()


def test_tampered_data_is_not_a_cache_hit(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = tmp_path / "abc.parquet"
    store.write_table(path, pd.DataFrame({"a": [1.0, 2.0]}), {"hash": "abc"})
    arrow = pq.read_table(path)
    forged = pa.table({"a": [1.0, 3.0]}).replace_schema_metadata(arrow.schema.metadata)
    pq.write_table(forged, path)
    assert store.check_cached(path, "abc") == "data does not match its stored checksum"


def test_a_warm_reproduce_reads_each_table_once(tmp_path, monkeypatch):
    """The run, the figure and the manifest share one handle on the stored table (experiments.Stored): a
    reproduce whose every table is a cache hit reads each table once, for its check."""
    from collections import Counter

    from typer.testing import CliRunner

    from accplat import store
    from accplat.cli import app

    exps = tmp_path / "experiments"
    exps.mkdir()
    source = (Path(__file__).resolve().parents[1] / "experiments" / "fig03.toml").read_text()
    (exps / "fig03.toml").write_text(source.replace("alpha_num = 40", "alpha_num = 5"))
    env = {"ACCPLAT_EXPERIMENTS": str(exps)}
    args = ["--results-dir", str(tmp_path / "results"), "reproduce"]
    assert CliRunner().invoke(app, args, env=env).exit_code == 0
    reads = Counter()
    real = store.read_table
    monkeypatch.setattr(store, "read_table", lambda path: reads.update([path.name]) or real(path))
    r = CliRunner().invoke(app, args, env=env)
    assert r.exit_code == 0 and "cache hit" in r.output
    assert list(reads.values()) == [1], reads
