"""Recordings as a person sees them: rendered by the real Rerun viewer (headless, software Vulkan), with
assertions on the pictures. Skipped, with the reason, where the viewer or its Vulkan driver is missing
(`.ci/run` installs them); with CI=true a missing viewer or driver fails every test instead."""

import io
import os

import numpy as np
import pytest
from typer.testing import CliRunner

from accplat import config, experiments, recording, viewer
from accplat.cli import app

REASON = viewer.unavailable()


@pytest.fixture(scope="module", autouse=True)
def _viewer_available():
    """Skip where the headless viewer cannot run, but fail in CI (CI=true), which installs it."""
    if REASON is not None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true and the headless Rerun viewer is unavailable: {REASON}", pytrace=False)
        pytest.skip(f"headless Rerun viewer unavailable: {REASON}")

BOUNDARY = ["sweep.column_start=1.0", "sweep.column_stop=2.0", "sweep.column_num=2"]  # fig02, two columns
COLLIDING = ["perturbation.dv=5.0"]  # fig09 with v_1 = 25 m/s, above its critical 24.58 m/s
# A ring (no leader) where vehicle 1, set back 5 m, ends up running into vehicle 10 at t = 42.83 s; and the docs'
# stop-and-go wave (viewer.RING_WAVE: ovm, 22 vehicles on 230 m), which does not collide.
RING_COLLIDES = {"kind": "single", "road": {"kind": "ring", "length": 230.0},
                 "model": {"law": "davis", "alpha": 0.5, "k": 0.2, "vehicles": 10, "a_max": 1.0, "D": 5.0},
                 "numerics": {"duration": 60.0}, "perturbation": {"vehicle": 1, "dx": -5.0}}
RINGS = ["ring_collides", "ring_wave"]


def pixels(png: bytes) -> np.ndarray:
    """RGB array (H, W, 3) of a PNG."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def coloured(img: np.ndarray) -> np.ndarray:
    """Pixels with a clear hue (data: series lines, vehicle boxes): not the gray/black/white of the UI."""
    return (img.max(axis=2) - img.min(axis=2)) > 60


def magenta(img: np.ndarray) -> np.ndarray:
    """Pixels of the collision marker's colour (recording.MARKER_RGB, 255, 0, 255), antialiasing allowed."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 180) & (b > 180) & (g < 90)


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    """One viewer; five recordings: a boundary sweep, a colliding and a non-colliding perturbation, and two rings
    (one colliding, one not)."""
    results = tmp_path_factory.mktemp("results")
    cases = {"boundary": ("fig02", BOUNDARY), "perturbation": ("fig09", COLLIDING), "recovers": ("fig09", []),
             "ring_collides": RING_COLLIDES, "ring_wave": viewer.RING_WAVE}
    out = {}
    with viewer.Viewer() as v:
        for case, spec in cases.items():
            exp = config.resolve(spec, case) if isinstance(spec, dict) else experiments.load_experiment(*spec)
            res = experiments.run(exp, results)
            props = recording.read_properties(res.recording)
            out[case] = (res.recording, props, v.capture(res.recording, viewer.default_time(res.recording)))
    return out


def road_and_plots(cap, props):
    """The first tab's road view and its three plots, as pixel arrays."""
    base = "/" + props["runs"][0]["entity"]
    [road] = [pixels(png) for origin, kind, _, png in cap.views if origin == f"{base}/road"]
    plots = [pixels(png) for origin, kind, _, png in cap.views if kind == "TimeSeries" and origin == base]
    return road, plots


@pytest.mark.parametrize("case", ["boundary", "perturbation"])
def test_road_view_and_plots_are_drawn_with_data_and_the_collision_is_marked(shots, case):
    rrd, props, cap = shots[case]
    first = props["runs"][0]
    assert first["collision"] is not None, "the first tab of both cases is a colliding run"
    assert cap.time == pytest.approx(first["collision"]["time"] + 0.5)
    road, plots = road_and_plots(cap, props)
    assert len(plots) == 3
    n = props["config"]["model"]["vehicles"]
    # the boxes: at least n vehicles' worth of coloured pixels (a box is >= 3 x 3 px at these extents)
    assert (coloured(road) & ~magenta(road)).sum() > 9 * n
    assert magenta(road).sum() > 50  # the collision marker (and its label)
    for img in plots:
        data = coloured(img)
        assert data.sum() > 2000  # series drawn, not a blank plot
        cols = data.any(axis=0)
        # the whole run is on the axis: data across most of the plot's width, up to its right edge
        assert cols.mean() > 0.6 and np.flatnonzero(cols).max() > 0.9 * img.shape[1]
    whole = pixels(cap.png)
    assert whole.shape == (1000, 1600, 3)


def test_a_run_without_collision_has_no_marker(shots):
    rrd, props, cap = shots["recovers"]
    assert props["runs"][0]["collision"] is None
    assert cap.time == pytest.approx(props["runs"][0]["end_time"])
    road, plots = road_and_plots(cap, props)
    assert coloured(road).sum() > 9 * props["config"]["model"]["vehicles"]
    assert magenta(road).sum() == 0
    # Fig. 9 is about vehicles 1 and 2 reaching a_max: those moments are in the event log and plotted
    t, a = recording.read_series(rrd, props["runs"][0]["entity"] + "/saturation")
    assert t.size >= 2 and np.all(np.abs(a) >= 1 - 1e-9)
    assert any(magenta(img).sum() > 10 for img in plots)  # the saturation crosses on the acceleration plot


def test_view_screenshot_command(shots, tmp_path):
    rrd, props, cap = shots["boundary"]
    out = tmp_path / "x.png"
    r = CliRunner().invoke(app, ["view", str(rrd), "--screenshot", str(out), "--time", "100"])
    assert r.exit_code == 0, r.output
    assert "screenshot ->" in r.output and "t = 100 s" in r.output
    img = pixels(out.read_bytes())
    assert img.shape == (1000, 1600, 3) and coloured(img).sum() > 5000
    assert [p.name for p in tmp_path.iterdir()] == ["x.png"]  # no temp file left


@pytest.mark.parametrize("args,message", [
    (["--screenshot", "x.jpg"], "must end in .png"),
    (["--screenshot", "nodir/x.png"], "does not exist"),
    (["--screenshot", "x.png", "--time", "-1"], "--time = -1"),
    (["--time", "3"], "--time: only with --screenshot"),
])
def test_view_screenshot_bad_input_is_one_line(shots, tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    rrd, _, _ = shots["boundary"]
    r = CliRunner().invoke(app, ["view", str(rrd), *args])
    assert r.exit_code == 2 and message in r.output and "Traceback" not in r.output
    assert list(tmp_path.iterdir()) == []


def ring_view(cap, props):
    """The first tab's ring view and its three plots, as pixel arrays; no road view on a ring."""
    base = "/" + props["runs"][0]["entity"]
    assert not any(origin == f"{base}/road" for origin, *_ in cap.views)
    [ring] = [pixels(png) for origin, kind, _, png in cap.views if origin == f"{base}/ring" and kind == "2D"]
    plots = [pixels(png) for origin, kind, _, png in cap.views if kind == "TimeSeries" and origin == base]
    return ring, plots


@pytest.mark.parametrize("case", RINGS)
def test_ring_view_shows_the_circuit_and_vehicles_coloured_by_speed_at_their_places(shots, case):
    rrd, props, cap = shots[case]
    first = props["runs"][0]
    ring, plots = ring_view(cap, props)
    assert len(plots) == 3 and all(coloured(img).sum() > 2000 for img in plots)
    length = props["config"]["road"]["length"]
    n, D = props["config"]["model"]["vehicles"], props["config"]["model"]["D"]
    h, w, _ = ring.shape
    # the view frames [-extent, extent] on both axes, centred, keeping the aspect ratio; +y is down on screen
    scale = min(h, w) / 2 / recording.ring_extent(length)
    R = recording.ring_radius(length) * scale  # in pixels
    yy, xx = np.mgrid[:h, :w]
    dist = np.hypot(xx - w / 2, yy - h / 2)
    gray = (np.abs(ring - np.array(recording.RING_RGB)).max(axis=2) < 12)  # the circuit's colour
    assert gray.sum() > 2 * np.pi * R  # a drawn circle, not a few pixels ...
    assert np.median(dist[gray]) == pytest.approx(R, rel=0.03)  # ... of radius L / 2 pi
    data = coloured(ring) & ~magenta(ring) & (dist > 0.75 * R)  # vehicles (the speed key is in the middle)
    assert data.sum() > 9 * n and np.mean(np.abs(dist[data] - R) < 0.12 * R) > 0.9  # on the circle
    # each vehicle's colour, where its box is, is its speed on the scale (labels cover part of a box)
    t, x = recording.read_series(rrd, first["entity"] + "/position")
    _, v = recording.read_series(rrd, first["entity"] + "/velocity")
    i = int(np.searchsorted(t, cap.time + 1e-6)) - 1  # the row the viewer shows at the cursor
    expected = recording.speed_colors(v[i], v.max()).astype(np.int16)
    matched = 0
    for k in range(n):
        for offset in np.linspace(0.2, 0.8, 7) * D:
            px, py = np.rint(np.array([w / 2, h / 2]) + recording.ring_xy(x[i, k] - offset, length) * scale).astype(int)
            if np.abs(ring[py, px] - expected[k]).max() <= 3:
                matched += 1
                break
    collides = first["collision"] is not None
    assert collides == (case == "ring_collides")
    assert matched >= (n - 2 if collides else n)  # colliding boxes overlap: one covers part of another
    if collides:
        c = first["collision"]
        j = int(np.searchsorted(t, c["time"] - 1e-9))
        mx, my = np.array([w / 2, h / 2]) + recording.ring_xy(x[j, c["vehicle"] - 1], length) * scale
        near = magenta(ring) & (np.hypot(xx - mx, yy - my) < 15)
        assert near.sum() > 50  # the marker, at the colliding vehicle's front
    else:
        assert magenta(ring).sum() == 0
