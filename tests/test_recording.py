"""Rerun recordings: what goes in comes back out (via rerun's own reader), small files, atomic writes."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from accplat import config, simulate, store
from accplat.recording import (QUANTITIES, Run, entity_label, read_properties, read_series, run_entity,
                               write_recording)

RrdReader = pytest.importorskip("rerun.chunk").RrdReader

SAFE, UNSAFE = "alpha=2.00,k=0.830 (safe)", "alpha=2.00,k=0.300 (collision?)"


def experiment(duration=20.0, **model):
    return config.resolve({"kind": "single", "model": {"model": "simple", **model},
                           "numerics": {"duration": duration}}, "t")


def trajectory(exp, every=1):
    _, a_lead = simulate.leader(exp)
    return simulate.run_trajectory(simulate.platoon(exp), a_lead, exp.numerics, every=every, D=exp.model.D)


@pytest.fixture(scope="module")
def two_runs():
    exp_a, exp_b = experiment(alpha=2.0, k=0.83), experiment(alpha=2.0, k=0.3)
    return exp_a, [Run(SAFE, trajectory(exp_a)), Run(UNSAFE, trajectory(exp_b, every=2))]


@pytest.fixture(scope="module")
def recording(tmp_path_factory, two_runs):
    exp, runs = two_runs
    cfg, h = exp.to_dict(), config.config_hash(exp, store.code_version())
    path = tmp_path_factory.mktemp("rrd") / "fig" / f"{h}.rrd"
    out = write_recording(path, runs, name="fig-test", config=cfg, config_hash=h,
                          map_points=dict(x=[1.0, 2.0, 3.0], y=[0.2, 0.4, 0.6], verdict=[True, False, True],
                                          x_label="alpha", y_label="k"))
    assert out == path
    return path, runs, cfg, h


def chunks(path, entity, **flt):
    return [c for c in RrdReader(path).store().stream().filter(content=entity, **flt) if c.entity_path == entity]


def static_column(path, entity, component):
    for c in chunks(path, entity, is_static=True):
        batch = c.to_record_batch()
        if component in batch.schema.names:
            return batch.column(component).to_pylist()[0]
    raise KeyError(component)


def test_series_read_back_equal_the_trajectory(recording):
    path, runs, _, _ = recording
    for run in runs:
        for quantity, key, _ in QUANTITIES:
            t, values = read_series(path, run_entity(run.label, quantity))
            np.testing.assert_allclose(t, run.traj["t"], rtol=0, atol=1e-9)  # stored as integer ns
            assert values.shape == run.traj[key].shape
            np.testing.assert_allclose(values, run.traj[key], rtol=0, atol=0)  # float64 end to end
        t, v_lead = read_series(path, run_entity(run.label, "leader_velocity"))
        np.testing.assert_allclose(t, run.traj["t"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(v_lead[:, 0], run.traj["v_lead"], rtol=0, atol=0)
    # the two runs really are different data at different resolutions, not one series read twice
    assert runs[0].traj["t"].size != runs[1].traj["t"].size
    assert not np.allclose(read_series(path, run_entity(SAFE, "headway"))[1][-1],
                           read_series(path, run_entity(UNSAFE, "headway"))[1][-1])


def test_entity_paths_and_series_names(recording):
    path, runs, _, _ = recording
    assert entity_label(SAFE) == "alpha_2.00_k_0.830_safe"
    assert run_entity(SAFE, "velocity") == "runs/alpha_2.00_k_0.830_safe/velocity"
    n = runs[0].traj["v"].shape[1]
    for run in runs:
        for quantity, _, _ in QUANTITIES:
            entity = "/" + run_entity(run.label, quantity)
            assert static_column(path, entity, "SeriesLines:names") == [f"vehicle {i}" for i in range(1, n + 1)]
            temporal = chunks(path, entity, is_static=False)
            # one send_columns call: one chunk holding every row, on the "time" timeline only (a per-step
            # rr.log loop would add log_tick / log_time and many rows batched differently)
            assert len(temporal) == 1
            assert temporal[0].num_rows == run.traj["t"].size
            assert temporal[0].timeline_names == ["time"]
        assert static_column(path, "/" + run_entity(run.label, "leader_velocity"), "SeriesLines:names") == ["leader"]


def test_config_and_hash_are_recording_properties(recording):
    path, runs, cfg, h = recording
    props = read_properties(path)
    assert props["config"] == cfg
    assert props["config"] == json.loads(json.dumps(cfg, sort_keys=True))
    assert props["config_hash"] == h
    assert props["recording_id"] == h
    assert props["application_id"] == "accplat"
    assert props["name"] == "fig-test"
    assert [r["label"] for r in props["runs"]] == [SAFE, UNSAFE]
    assert [r["entity"] for r in props["runs"]] == [f"runs/{entity_label(SAFE)}", f"runs/{entity_label(UNSAFE)}"]
    # the viewer's recording name too
    assert static_column(path, "/__properties", "RecordingInfo:name") == ["fig-test"]


def test_map_points_coloured_by_verdict(recording):
    path, _, _, _ = recording
    np.testing.assert_allclose(static_column(path, "/map", "Points2D:positions"), [[1.0, 0.2], [2.0, 0.4], [3.0, 0.6]])
    colors = static_column(path, "/map", "Points2D:colors")
    assert colors[0] == colors[2] != colors[1]  # collision, none, collision
    assert static_column(path, "/map", "x_label") == ["alpha"]
    assert static_column(path, "/map", "y_label") == ["k"]


def test_default_blueprint_is_in_the_file(recording):
    path, runs, _, _ = recording
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    assert bp.application_id == "accplat"
    kinds, origins = [], []
    for c in reader.stream(store=bp):
        batch = c.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            kinds += batch.column("ViewBlueprint:class_identifier").to_pylist()[0]
            origins += batch.column("ViewBlueprint:space_origin").to_pylist()[0]
    assert sorted(kinds) == ["2D"] + ["TimeSeries"] * (3 * len(runs))
    assert "/map" in origins
    assert {f"/runs/{entity_label(r.label)}" for r in runs} <= set(origins)


def test_ten_vehicles_300_s_make_a_small_file(tmp_path):
    exp = experiment(duration=300.0, alpha=2.0, k=0.83)
    assert exp.model.vehicles == 10 and exp.numerics.dt == 0.01
    sizes = {}
    for every in (1, 10):  # every step (30001 rows), and every 10th (0.1 s, 3001 rows)
        tr = trajectory(exp, every=every)
        path = write_recording(tmp_path / f"every{every}.rrd", [Run(SAFE, tr)], name="size", config=exp.to_dict(),
                               config_hash="size")
        sizes[every] = path.stat().st_size / 1e6
        np.testing.assert_array_equal(read_series(path, run_entity(SAFE, "velocity"))[1], tr["v"])
    print(f"\n10 vehicles x 300 s: {sizes[1]:.2f} MB at every=1 (dt = 0.01 s), {sizes[10]:.2f} MB at every=10")
    raw = 30001 * (4 * 10 + 1) * 8 / 1e6  # float64 payload at every=1: 4 (T, 10) quantities + leader
    assert sizes[1] < 1.5 * raw  # ~9.8 MB of numbers; the container adds little
    assert sizes[10] < 1.5  # the one to ship with a figure


def test_failed_write_leaves_no_file(tmp_path, recording, monkeypatch):
    import rerun as rr

    _, runs, cfg, h = recording
    calls = []
    real = rr.RecordingStream.send_columns

    def failing(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:  # part-way through: the temp file exists and holds some chunks
            raise RuntimeError("disk on fire")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "send_columns", failing)
    target = tmp_path / "out" / "x.rrd"
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_recording(target, runs, name="n", config=cfg, config_hash=h)
    assert len(calls) == 3
    assert not target.exists()
    assert list(target.parent.iterdir()) == []  # the temp file went too

    # an existing good recording is left untouched by a failed rewrite
    monkeypatch.setattr(rr.RecordingStream, "send_columns", real)
    write_recording(target, runs[:1], name="good", config=cfg, config_hash=h)
    before = target.read_bytes()
    calls.clear()
    monkeypatch.setattr(rr.RecordingStream, "send_columns", failing)
    with pytest.raises(RuntimeError):
        write_recording(target, runs, name="bad", config=cfg, config_hash=h)
    assert target.read_bytes() == before
    assert read_properties(target)["name"] == "good"
    assert [p.name for p in target.parent.iterdir()] == ["x.rrd"]


def test_bad_input_fails_before_any_file(tmp_path, two_runs):
    _, runs = two_runs
    target = tmp_path / "bad.rrd"
    tr = dict(runs[0].traj, a=runs[0].traj["a"][:-1])
    with pytest.raises(ValueError, match="shape"):
        write_recording(target, [Run("x", tr)], name="n", config={}, config_hash="h")
    with pytest.raises(ValueError, match="both map to"):
        write_recording(target, [Run("a b", runs[0].traj), Run("a,b", runs[0].traj)], name="n", config={},
                        config_hash="h")
    with pytest.raises(ValueError, match="map_points"):
        write_recording(target, runs[:1], name="n", config={}, config_hash="h",
                        map_points=dict(x=[1.0], y=[1.0, 2.0], verdict=[True]))
    assert not tmp_path.joinpath("bad.rrd").exists() and list(tmp_path.iterdir()) == []


def test_importing_accplat_does_not_import_rerun():
    code = ("import sys, accplat, accplat.store, accplat.recording; "
            "assert 'rerun' not in sys.modules, 'rerun imported at import time'")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    assert time.perf_counter() - t0 < 30
