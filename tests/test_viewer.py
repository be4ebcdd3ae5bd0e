"""Recordings as a person sees them: rendered by the real Rerun viewer (headless, software Vulkan), with
assertions on the pictures. Skipped, with the reason, where the viewer or its Vulkan driver is missing
(`.ci/run` installs them); with CI=true a missing viewer or driver fails every test instead."""

import io
import os

import numpy as np
import pytest
from typer.testing import CliRunner

from accplat import experiments, recording, viewer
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
    """One viewer; three recordings: a boundary sweep, a colliding and a non-colliding perturbation."""
    results = tmp_path_factory.mktemp("results")
    cases = {"boundary": ("fig02", BOUNDARY), "perturbation": ("fig09", COLLIDING), "recovers": ("fig09", [])}
    out = {}
    with viewer.Viewer() as v:
        for case, (name, overrides) in cases.items():
            res = experiments.run(experiments.load_experiment(name, overrides), results)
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
