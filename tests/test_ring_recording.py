"""Recordings of runs on a ring: the ring view's geometry, speed colours and collision marker as they read back
from the .rrd (rerun's own reader), no leader anywhere, the parameters, and the blueprint's ring view. The ring
view in the real viewer is checked in tests/test_viewer.py."""

import dataclasses

import numpy as np
import pytest
from rerun.chunk import RrdReader
from rrd import chunks, static_column, temporal_column

from accplat import config, experiments, simulate
from accplat.recording import (ARC_POINTS, CIRCLE_POINTS, VIRIDIS_RGB, entity_label, read_properties,
                               read_series, ring_radius, ring_xy, run_entity, speed_colors, top_speed,
                               write_recording)

L, N, D = 230.0, 10, 5.0
COLLIDES, SAFE, OPEN = "ring, alpha=0.5, k=0.2 (collision)", "ring, alpha=2, k=1 (safe)", "open road"


def ring_experiment(alpha, k, dx=-5.0, duration=60.0):
    """A davis ring of N vehicles on L metres, vehicle 1 set back by -dx."""
    return config.resolve({"kind": "single", "road": {"kind": "ring", "length": L},
                           "model": {"law": "davis", "alpha": alpha, "k": k, "vehicles": N, "a_max": 1.0, "D": D},
                           "numerics": {"duration": duration}, "perturbation": {"vehicle": 1, "dx": dx}}, "ring")


@pytest.fixture(scope="module")
def rings(tmp_path_factory):
    """One recording: a ring that collides (vehicle 1 runs into vehicle N: across the ring's seam), one that does
    not, and an open-road run beside them; each run as `accplat run` records it (experiments.recorded_runs)."""
    runs = []
    for label, exp in ((COLLIDES, ring_experiment(0.5, 0.2)), (SAFE, ring_experiment(2.0, 1.0))):
        [run], _ = experiments.recorded_runs(exp, None)
        runs.append(dataclasses.replace(run, label=label))
    open_exp = config.resolve({"kind": "single", "numerics": {"duration": 20.0}}, "open")
    [run], _ = experiments.recorded_runs(open_exp, None)
    runs.append(dataclasses.replace(run, label=OPEN))
    exp = ring_experiment(0.5, 0.2)
    path = tmp_path_factory.mktemp("rrd") / "ring.rrd"
    write_recording(path, runs, name="ring-test", config=exp.to_dict(), config_hash="ringtest")
    return path, {r.label: r for r in runs}








def packed(rgb):
    """Rerun's Rgba32 (0xRRGGBBAA, opaque) of uint8 RGB."""
    rgb = np.asarray(rgb, dtype=np.int64)
    return (rgb[..., 0] << 24) | (rgb[..., 1] << 16) | (rgb[..., 2] << 8) | 255


def angle(xy):
    """The ring angle of view points, in [0, 2 pi): ring_xy draws theta as (R cos, -R sin)."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.mod(np.arctan2(-xy[..., 1], xy[..., 0]), 2 * np.pi)


def circular_gap(a, b):
    """|a - b| as angles (radians), in [0, pi]."""
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


def test_the_test_rings_are_what_they_claim(rings):
    _, runs = rings
    c = runs[COLLIDES].collision
    assert c is not None and runs[SAFE].collision is None and runs[OPEN].collision is None
    assert c.vehicle == 1  # vehicle 1 runs into vehicle N: the ring closes
    assert runs[COLLIDES].ring_length == runs[SAFE].ring_length == L and runs[OPEN].ring_length == 0
    for label in (COLLIDES, SAFE):
        x = runs[label].traj["x"]
        assert x.shape[1] == N and x.min() >= 0 and x.max() < L  # wrapped around the ring
        assert np.ptp(runs[label].traj["v"]) > 1.0  # speeds differ: the colours have something to show


def test_ring_parameters_have_no_leader(rings):
    path, runs = rings
    props = {r["label"]: r for r in read_properties(path)["runs"]}
    for label in (COLLIDES, SAFE):
        params = runs[label].params
        assert "leader" not in params and "v0" not in params  # davis has no v0 of its own; a ring no leader
        assert params["ring length [m]"] == L and params["vehicles on the ring"] == N
        assert props[label]["params"] == params
    assert runs[OPEN].params["leader"] == "square-wave" and "ring length [m]" not in runs[OPEN].params


def test_the_circuit_is_a_circle_of_the_rings_circumference(rings):
    path, runs = rings
    R = L / (2 * np.pi)
    for label in (COLLIDES, SAFE):
        [circle] = static_column(path, "/" + run_entity(label, "ring/circuit"), "LineStrips2D:strips")
        pts = np.array(circle)
        assert pts.shape == (CIRCLE_POINTS, 2)
        np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1]), R, rtol=1e-6)
        np.testing.assert_allclose(pts[0], pts[-1], atol=1e-4)  # closed
        assert np.sum(np.hypot(*np.diff(pts, axis=0).T)) == pytest.approx(L, rel=1e-4)  # circumference L


@pytest.mark.parametrize("label", [COLLIDES, SAFE])
def test_vehicle_boxes_sit_on_the_circle_at_their_angle(rings, label):
    path, runs = rings
    run = runs[label]
    entity = "/" + run_entity(label, "ring/vehicles")
    temporal_chunks = chunks(path, entity, is_static=False)
    assert len(temporal_chunks) == 1 and temporal_chunks[0].num_rows == run.traj["t"].size  # one send_columns call
    assert temporal_chunks[0].timeline_names == ["time"]
    times, strips = temporal_column(path, entity, "LineStrips2D:strips")
    np.testing.assert_allclose(times, run.traj["t"], atol=1e-9)
    arcs = np.array(strips, dtype=np.float64)
    T = run.traj["t"].size
    assert arcs.shape == (T, N, ARC_POINTS, 2)
    R, x = L / (2 * np.pi), run.traj["x"]
    # every point of every box lies on the circle ...
    np.testing.assert_allclose(np.hypot(arcs[..., 0], arcs[..., 1]), R, atol=1e-3)
    # ... the box's centre (its middle point) at angle 2 pi (x - D/2) / L, x its front: it spans [x - D, x]
    np.testing.assert_array_less(circular_gap(angle(arcs[:, :, ARC_POINTS // 2]), 2 * np.pi * (x - D / 2) / L), 1e-4)
    # ... the front end towards x, the rear towards x - D (the arc's ends lie the line's radius inside)
    [r] = set(static_column(path, entity, "LineStrips2D:radii"))
    np.testing.assert_array_less(circular_gap(angle(arcs[:, :, -1]), 2 * np.pi * (x - r) / L), 1e-4)
    np.testing.assert_array_less(circular_gap(angle(arcs[:, :, 0]), 2 * np.pi * (x - D + r) / L), 1e-4)
    # at some moment, by hand: vehicle n's centre at (R cos, -R sin) of its angle
    i = T // 2
    theta = 2 * np.pi * (x[i] - D / 2) / L
    np.testing.assert_allclose(arcs[i, :, ARC_POINTS // 2], np.column_stack([R * np.cos(theta), -R * np.sin(theta)]),
                               atol=1e-3)
    assert static_column(path, entity, "LineStrips2D:labels") == [str(n) for n in range(1, N + 1)]


@pytest.mark.parametrize("label", [COLLIDES, SAFE])
def test_vehicle_colours_follow_speed(rings, label):
    path, runs = rings
    run = runs[label]
    _, colors = temporal_column(path, "/" + run_entity(label, "ring/vehicles"), "LineStrips2D:colors")
    colors = np.array(colors, dtype=np.int64)
    v = run.traj["v"]
    assert np.array_equal(colors, packed(speed_colors(v, v.max())))
    # the scale runs from 0 to this run's top speed: the fastest sample is the scale's top (yellow)
    i, n = np.unravel_index(np.argmax(v), v.shape)
    assert colors[i, n] == packed(VIRIDIS_RGB[-1])
    # a slower vehicle is darker: the colour's luminance rises with speed across the run
    lum = lambda c: 0.2126 * ((c >> 24) & 255) + 0.7152 * ((c >> 16) & 255) + 0.0722 * ((c >> 8) & 255)  # noqa: E731
    order = np.argsort(v.ravel(), kind="stable")
    assert np.all(np.diff(lum(colors.ravel()[order])) >= -1.0)


def test_speed_scale_is_sequential_viridis():
    c = speed_colors(np.array([-1.0, 0.0, 5.0, 10.0, 20.0]), 10.0)
    assert tuple(c[0]) == tuple(c[1]) == VIRIDIS_RGB[0] and tuple(c[3]) == tuple(c[4]) == VIRIDIS_RGB[-1]  # clipped
    assert tuple(c[2]) == VIRIDIS_RGB[4]  # the middle
    fine = speed_colors(np.linspace(0, 10, 101), 10.0).astype(float)
    lum = fine @ [0.2126, 0.7152, 0.0722]
    assert np.all(np.diff(lum) > 0)  # luminance rises monotonically: a sequential scale
    assert top_speed({"v": np.zeros((3, 2))}) == 1.0  # everybody stopped: a scale still exists


def test_ring_xy_turns_anticlockwise_on_screen():
    R = ring_radius(L)
    np.testing.assert_allclose(ring_xy(0.0, L), [R, 0.0], atol=1e-12)
    np.testing.assert_allclose(ring_xy(L / 4, L), [0.0, -R], atol=1e-12)  # up on screen: Rerun's +y is down
    np.testing.assert_allclose(ring_xy(L / 2, L), [-R, 0.0], atol=1e-12)
    np.testing.assert_allclose(ring_xy(L + 3.0, L), ring_xy(3.0, L), atol=1e-12)


def test_collision_marker_exactly_when_the_ring_collides(rings):
    path, runs = rings
    c = runs[COLLIDES].collision
    run = runs[COLLIDES]
    times, pos = temporal_column(path, "/" + run_entity(COLLIDES, "ring/collision"), "Points2D:positions")
    assert list(times) == [pytest.approx(c.time)] and len(pos[0]) == 1
    i = int(np.searchsorted(run.traj["t"], c.time - 1e-9))
    np.testing.assert_allclose(pos[0][0], ring_xy(run.traj["x"][i, c.vehicle - 1], L), atol=1e-3)  # its front
    assert np.hypot(*pos[0][0]) == pytest.approx(L / (2 * np.pi), rel=1e-6)
    times, text = temporal_column(path, "/" + run_entity(COLLIDES, "events"), "TextLog:text")
    assert any(t == pytest.approx(c.time) and "vehicle 1" in s[0] for t, s in zip(times, text))
    assert chunks(path, "/" + run_entity(SAFE, "ring/collision")) == []
    assert chunks(path, "/" + run_entity(SAFE, "events")) == []


def test_no_leader_on_a_ring_and_no_ring_on_the_open_road(rings):
    path, runs = rings
    entities = {c.entity_path for c in RrdReader(path).store().stream()}
    for label in (COLLIDES, SAFE):
        base = "/" + run_entity(label, "")
        mine = {e for e in entities if e.startswith(base)}
        assert not any("leader" in e or "/road" in e for e in mine), sorted(mine)
        assert {base + "ring/vehicles", base + "ring/circuit", base + "velocity", base + "headway"} <= mine
        with pytest.raises(KeyError):
            read_series(path, run_entity(label, "leader_velocity"))
        t, v = read_series(path, run_entity(label, "velocity"))  # vehicle 1's speed is in here
        np.testing.assert_allclose(v, runs[label].traj["v"], rtol=0, atol=0)
        np.testing.assert_allclose(v[:, 0], runs[label].traj["v_lead"], rtol=0, atol=0)
        about = static_column(path, "/" + run_entity(label, "about"), "TextDocument:text")[0]
        assert "Ring view" in about and f"L = {L:g} m" in about and "leader (amber" not in about
    base = "/" + run_entity(OPEN, "")
    assert {base + "road/vehicles", base + "road/leader", base + "leader_velocity"} <= entities
    assert not any(e.startswith(base + "ring") for e in entities)


def test_blueprint_shows_the_ring_view_in_place_of_the_road_view(rings):
    path, runs = rings
    (bp,) = RrdReader(path).blueprints()
    views = []
    for c in RrdReader(path).stream(store=bp):
        batch = c.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            views.append((batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0],
                          batch.column("ViewBlueprint:space_origin").to_pylist()[0][0]))
    for label in (COLLIDES, SAFE):
        base = f"/runs/{entity_label(label)}"
        assert ("2D", f"{base}/ring") in views and not any(o == f"{base}/road" for _, o in views)
        assert sorted(k for k, o in views if o.startswith(base)) == ["2D", "TextDocument", "TextLog"] + [
            "TimeSeries"] * 3
    assert ("2D", f"/runs/{entity_label(OPEN)}/road") in views


def test_a_negative_ring_length_is_refused(tmp_path, rings):
    _, runs = rings
    with pytest.raises(ValueError, match="ring_length"):
        write_recording(tmp_path / "x.rrd", [dataclasses.replace(runs[SAFE], ring_length=-1.0)], name="n",
                        config={}, config_hash="h")
    assert list(tmp_path.iterdir()) == []


def test_the_ring_wave_example_is_a_growing_wave():
    """The docs' screenshot (accplat.viewer.RING_WAVE): string unstable, the perturbation grows into a wave."""
    from accplat import viewer

    exp = config.resolve(viewer.RING_WAVE, "ring-wave")
    _, a = simulate.leader(exp)
    tr = simulate.run_trajectory(simulate.platoon(exp), a, exp.numerics, every=100, D=exp.model.D)
    assert not tr["collided"] and tr["v"].shape[1] == 22
    spread = np.ptp(tr["v"], axis=1)
    assert spread[-1] > 3 * spread[60] and spread[-1] > 1.5 * spread[200]  # the speeds drift apart, ever faster
