import os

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
    assert meta_back == meta
    assert store.cached(path, "abc") and not store.cached(path, "other")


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


def test_code_version_covers_the_kernel_source():
    v = store.code_version()
    assert "kernel.py" in store.NUMERIC_MODULES and v.startswith("0.")
