import json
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


def _fig03_folder(tmp_path):
    """An experiments folder with a small Fig. 3 in it, and the CLI arguments of a reproduce into tmp_path."""
    exps = tmp_path / "experiments"
    exps.mkdir()
    source = (Path(__file__).resolve().parents[1] / "experiments" / "fig03.toml").read_text()
    (exps / "fig03.toml").write_text(source.replace("alpha_num = 40", "alpha_num = 5"))
    return {"ACCPLAT_EXPERIMENTS": str(exps)}, ["--results-dir", str(tmp_path / "results"), "reproduce"]


def test_a_noop_reproduce_reads_draws_and_records_nothing(tmp_path, monkeypatch):
    """A reproduce whose every table, figure and recording is current reads no table (the stamps say they are
    the files verified or written here), draws no figure and writes no recording; --force redoes all three."""
    from collections import Counter

    from typer.testing import CliRunner

    from accplat import experiments, store
    from accplat.cli import app

    env, args = _fig03_folder(tmp_path)
    assert CliRunner().invoke(app, args, env=env).exit_code == 0
    calls = Counter()
    for module, name in ((store, "read_table"), (experiments, "write_recording"), (store, "write_table")):
        real = getattr(module, name)
        monkeypatch.setattr(module, name, lambda *a, _real=real, _name=name, **k: calls.update([_name]) or
                            _real(*a, **k))
    figure = tmp_path / "results" / "figures" / "fig03.png"
    before = figure.stat().st_mtime_ns
    r = CliRunner().invoke(app, args, env=env)
    assert r.exit_code == 0 and "cache hit" in r.output and "figure current" in r.output, r.output
    assert "recording current" in r.output and not calls, calls
    assert figure.stat().st_mtime_ns == before
    r = CliRunner().invoke(app, [*args, "--force"], env=env)
    assert r.exit_code == 0 and "figure -> " in r.output and "recording -> " in r.output
    assert calls["write_table"] == 1 and calls["write_recording"] == 1
    assert figure.stat().st_mtime_ns != before


def test_editing_one_view_redraws_that_kinds_figures_only(tmp_path, monkeypatch):
    """A figure's key holds its view's source: a changed view (here a copy of the package with one view edited)
    redraws the figures of its kind and no other, and rewrites their recordings; the tables stay cache hits."""
    import shutil

    from typer.testing import CliRunner

    from accplat import store
    from accplat.cli import app

    env, args = _fig03_folder(tmp_path)
    exps = Path(env["ACCPLAT_EXPERIMENTS"])
    fig09 = (Path(__file__).resolve().parents[1] / "experiments" / "fig09.toml").read_text()
    (exps / "fig09.toml").write_text(fig09)
    assert CliRunner().invoke(app, args, env=env).exit_code == 0
    copy = tmp_path / "package"
    shutil.copytree(store.PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    view = copy / "views" / "brake_closed_form.py"  # fig03's kind; fig09 is a perturbation
    view.write_text(view.read_text() + "\n# restyled\n")
    monkeypatch.setattr(store, "PACKAGE_DIR", copy)
    r = CliRunner().invoke(app, args, env=env)
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert "fig03: figure -> " in r.output and "fig09: figure current" in r.output, r.output
    assert any(line.startswith("fig03: recording -> ") for line in lines)
    assert any(line.startswith("fig09: recording current") for line in lines)
    assert "computed in" not in r.output


def test_a_verdict_is_reused_until_claims_or_the_table_change(tmp_path, monkeypatch):
    """The manifest's claim is computed once per table and claims.py source (kept in the table's stamp): a no-op
    reproduce judges nothing again, an edited claims.py (a copy of the package with it changed) judges again."""
    import shutil
    from collections import Counter

    from typer.testing import CliRunner

    from accplat import claims, store
    from accplat.cli import app

    env, args = _fig03_folder(tmp_path)
    assert CliRunner().invoke(app, args, env=env).exit_code == 0
    manifest = tmp_path / "results" / "manifest.json"
    first = manifest.read_text()
    calls = Counter()
    real = claims.verdict
    monkeypatch.setattr(claims, "verdict", lambda name, *a: calls.update([name]) or real(name, *a))
    assert CliRunner().invoke(app, args, env=env).exit_code == 0
    assert not calls
    assert json.loads(manifest.read_text()) == json.loads(first)  # the same entries, the verdict from the stamp
    copy = tmp_path / "package"
    shutil.copytree(store.PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "claims.py").write_text((copy / "claims.py").read_text() + "\n# edited\n")
    monkeypatch.setattr(store, "PACKAGE_DIR", copy)
    assert CliRunner().invoke(app, args, env=env).exit_code == 0
    assert calls == Counter(fig03=1)
