"""Rerun recordings: what goes in comes back out (via rerun's own reader), small files, atomic writes."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from rerun.chunk import RrdReader
from rrd import chunks, static_column, temporal_column

from accplat import config, simulate, store
from accplat.recording import (QUANTITIES, Run, acceleration_colors, entity_label, kernel_collision,
                               read_properties, read_series, run_entity, saturation_events, write_recording)

SAFE, UNSAFE = "alpha=2.00,k=0.830 (safe)", "alpha=0.50,k=0.300, braking leader (collision)"


def experiment(duration=20.0, leader=None, **model):
    return config.resolve({"kind": "single", "model": {"model": "simple", **model}, "leader": leader or {},
                           "numerics": {"duration": duration}}, "t")


def trajectory(exp, every=1):
    _, a_lead = simulate.leader(exp)
    return simulate.run_trajectory(simulate.platoon(exp), a_lead, exp.numerics, every=every, D=exp.model.D)


def Run_(label, traj, collision=None, **kw):
    """A Run with this module's parameters (a_max = 1, D = 5, as in `experiment`)."""
    return Run(label, traj, {"alpha": 2.0}, collision, a_max=1.0, D=5.0, **kw)


@pytest.fixture(scope="module")
def two_runs():
    exp_a, exp_b = experiment(alpha=2.0, k=0.83), experiment(
        50.0, {"profile": "brake-to-stop", "v0": 32.0}, alpha=0.5, k=0.3)
    tr_b = trajectory(exp_b, every=2)
    return exp_a, [Run_(SAFE, trajectory(exp_a)), Run_(UNSAFE, tr_b, kernel_collision(tr_b), saturation=True)]


@pytest.fixture(scope="module")
def recording(tmp_path_factory, two_runs):
    exp, runs = two_runs
    cfg, h = exp.to_dict(), config.config_hash(exp, store.code_version(exp.kind))
    path = tmp_path_factory.mktemp("rrd") / "fig" / f"{h}.rrd"
    out = write_recording(path, runs, name="fig-test", config=cfg, config_hash=h,
                          map_points=dict(x=[1.0, 2.0, 3.0], y=[0.2, 0.4, 0.6], verdict=[True, False, True],
                                          x_label="alpha", y_label="k"))
    assert out == path
    return path, runs, cfg, h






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
    # per run: road (2D), parameters, events, three plots; the map and its key
    assert sorted(kinds) == sorted(["2D", "2D"] + ["2D", "TextDocument", "TextLog"] * len(runs)
                                   + ["TimeSeries"] * (3 * len(runs)))
    assert {"/map", "/map_key"} <= set(origins)
    assert {f"/runs/{entity_label(r.label)}" for r in runs} <= set(origins)
    assert {f"/runs/{entity_label(r.label)}/road" for r in runs} <= set(origins)


def test_ten_vehicles_300_s_make_a_small_file(tmp_path):
    exp = experiment(duration=300.0, alpha=2.0, k=0.83)
    assert exp.model.vehicles == 10 and exp.numerics.dt == 0.01
    sizes = {}
    for every in (1, 10):  # every step (30001 rows), and every 10th (0.1 s, 3001 rows)
        tr = trajectory(exp, every=every)
        path = write_recording(tmp_path / f"every{every}.rrd", [Run_(SAFE, tr)], name="size", config=exp.to_dict(),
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
        write_recording(target, [Run_("x", tr)], name="n", config={}, config_hash="h")
    with pytest.raises(ValueError, match="both map to"):
        write_recording(target, [Run_("a b", runs[0].traj), Run_("a,b", runs[0].traj)], name="n", config={},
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




def test_road_view_boxes_move_with_the_platoon_coloured_by_acceleration(recording):
    path, runs, _, _ = recording
    for run in runs:
        entity = "/" + run_entity(run.label, "road/vehicles")
        temporal = chunks(path, entity, is_static=False)
        assert len(temporal) == 1 and temporal[0].num_rows == run.traj["t"].size  # one send_columns call
        times, centers = temporal_column(path, entity, "Boxes2D:centers")
        n = run.traj["x"].shape[1]
        front = run.traj["x"] - run.traj["x_lead"][:, None]  # relative to the leader's front
        np.testing.assert_allclose(np.array(centers)[:, :, 0], front - 2.5, atol=1e-3)  # float32, box centre
        _, colors = temporal_column(path, entity, "Boxes2D:colors")
        rgb = acceleration_colors(run.traj["a"], 1.0)
        packed = (rgb[..., 0].astype(np.int64) << 24) | (rgb[..., 1].astype(np.int64) << 16) | \
                 (rgb[..., 2].astype(np.int64) << 8) | 255
        assert np.array_equal(np.array(colors, dtype=np.int64), packed)
        assert static_column(path, entity, "Boxes2D:labels") == [str(i) for i in range(1, n + 1)]
        assert static_column(path, "/" + run_entity(run.label, "road/leader"), "Boxes2D:labels") == ["leader"]


def test_acceleration_scale_is_diverging_and_saturates():
    c = acceleration_colors(np.array([-5.0, -1.0, 0.0, 1.0, 5.0]), 1.0)
    assert (c[0] == c[1]).all() and (c[3] == c[4]).all()  # saturates at +-a_max
    assert c[1][0] > c[1][2] and c[3][2] > c[3][0]  # red when braking, blue when accelerating
    assert (c[2] > 240).all()  # near-white at rest
    half = acceleration_colors(np.array([-0.5, 0.5]), 1.0)
    assert c[1][2] < half[0][2] < c[2][2]  # linear in between


def test_collision_is_a_log_entry_and_a_marker_at_its_time(recording):
    path, runs, _, _ = recording
    safe, unsafe = runs
    c = unsafe.collision
    assert c is not None and safe.collision is None
    assert unsafe.traj["H"][np.searchsorted(unsafe.traj["t"], c.time), c.vehicle - 1] <= 0
    times, text = temporal_column(path, "/" + run_entity(UNSAFE, "events"), "TextLog:text")
    assert any(t == pytest.approx(c.time) and f"vehicle {c.vehicle}" in s[0] for t, s in zip(times, text))
    times, pos = temporal_column(path, "/" + run_entity(UNSAFE, "road/collision"), "Points2D:positions")
    assert times == [pytest.approx(c.time)] and len(pos[0]) == 1
    assert chunks(path, "/" + run_entity(SAFE, "road/collision")) == []
    props = read_properties(path)["runs"]
    assert props[0]["collision"] is None
    assert props[1]["collision"] == {"time": c.time, "vehicle": c.vehicle, "headway": c.headway}
    assert props[1]["params"] == {"alpha": 2.0}


def test_saturation_moments_only_where_asked(recording):
    path, runs, _, _ = recording
    safe, unsafe = runs
    events = saturation_events(unsafe.traj, 1.0)
    assert events and all(abs(a) >= 1.0 - 1e-9 for _, _, a in events)
    t, v = read_series(path, run_entity(UNSAFE, "saturation"))
    np.testing.assert_allclose(t, [e[0] for e in events], atol=1e-9)
    np.testing.assert_allclose(v[:, 0], [e[2] for e in events])
    with pytest.raises(KeyError):
        read_series(path, run_entity(SAFE, "saturation"))  # saturation=False: nothing logged


def test_the_recorded_collision_is_the_kernels():
    """The collision a recording marks is the kernel's (every step, not the recorded samples), with its depth."""
    exp = config.resolve({"kind": "single", "model": {"alpha": 0.5, "k": 0.3, "vehicles": 3},
                          "leader": {"profile": "brake-to-stop", "v0": 32.0}, "numerics": {"duration": 100.0}}, "c")
    _, a_lead = simulate.leader(exp)
    p = simulate.platoon(exp)
    tr = simulate.run_trajectory(p, a_lead, exp.numerics, every=50)
    batch = simulate.run_batch([p], a_lead, exp.numerics)
    c = kernel_collision(tr)
    assert c.time == batch["collision_time"][0] and c.vehicle == batch["collision_vehicle"][0]
    assert c.headway == batch["min_headway"][0, c.vehicle - 1] <= 0
    assert kernel_collision(simulate.run_trajectory(simulate.platoon(config.resolve({"kind": "single"}, "s")),
                                                    0 * a_lead, exp.numerics, every=50)) is None

def test_map_points_carry_parameters_and_verdict_and_a_key(recording):
    path, _, _, _ = recording
    labels = static_column(path, "/map", "Points2D:labels")
    assert labels[0] == "alpha=1, k=0.2: collision" and labels[1] == "alpha=2, k=0.4: no collision"
    assert static_column(path, "/map", "Points2D:class_ids") == [1, 0, 1]
    assert static_column(path, "/map", "verdict") == ["collision", "no collision", "collision"]
    np.testing.assert_allclose(static_column(path, "/map", "alpha"), [1.0, 2.0, 3.0])
    assert static_column(path, "/map_key", "Points2D:labels") == ["no collision", "collision"]


def test_plots_span_the_whole_run_and_headway_has_its_zero_line(recording):
    path, runs, _, _ = recording
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    ranges = []
    for c in reader.stream(store=bp):
        batch = c.to_record_batch()
        for name in batch.schema.names:
            if name.endswith("VisibleTimeRanges:ranges") or name.endswith("TimeAxis:view_range"):
                ranges.append((name, batch.column(name).to_pylist()[0]))
    assert sum(n.endswith("VisibleTimeRanges:ranges") for n, _ in ranges) == 3 * len(runs)
    assert sum(n.endswith("TimeAxis:view_range") for n, _ in ranges) == 3 * len(runs)
    for run in runs:
        t, zero = read_series(path, run_entity(run.label, "headway_zero"))
        assert list(t) == [run.traj["t"][0], run.traj["t"][-1]] and not zero.any()


def test_a_recording_of_long_platoons_is_recorded_coarser_and_stays_small(tmp_path):
    """ext02-like (100-vehicle platoons): recorded at a coarser step, the file stays under 20 MB."""
    from accplat import experiments, store

    exp = experiments.load_experiment("ext02", ["numerics.duration=200.0", "sweep.column_num=1",
                                                "sweep.family_values=[100]"])
    result = experiments.run(exp, tmp_path)
    runs, _ = experiments.recorded_runs(exp, store.read_table(result.path)[0])
    rows = sum(r.traj["v"].size for r in runs)  # vehicle-rows recorded
    step = runs[0].traj["t"][1] - runs[0].traj["t"][0]
    assert sum(r.traj["v"].shape[1] for r in runs) >= 100 and step > 10 * exp.numerics.dt  # coarser than usual
    assert rows <= experiments.RECORDED_VEHICLE_ROWS + sum(r.traj["v"].shape[1] for r in runs)
    assert result.recording.stat().st_size < 20e6
