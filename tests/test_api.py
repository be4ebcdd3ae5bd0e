"""The Python API (accplat.api): run, load, simulate, stability, their one-line errors, the cheap package import,
and the example notebook, executed as a reader would run it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import accplat
from accplat import api
from accplat.config import ConfigError

REPO = Path(__file__).resolve().parent.parent
NOTEBOOK = REPO / "examples" / "explore.ipynb"
SMALL = dict(sweep__alpha_num=5, numerics__duration=40.0)  # a fig03 variant of a fraction of a second


def one_line(excinfo) -> str:
    """The error's message, checked to be one line, as the CLI prints it."""
    text = str(excinfo.value)
    assert text and "\n" not in text
    assert excinfo.value.__cause__ is None and excinfo.value.__suppress_context__
    return text


def test_run_then_cache_hit_then_load(results_dir):
    first = accplat.run("fig03", results_dir=results_dir, record=False, **SMALL)
    assert isinstance(first, accplat.Result) and not first.cache_hit
    assert list(first.table["alpha"]) == pytest.approx([0.1, 1.075, 2.05, 3.025, 4.0])
    assert first.path == results_dir / "fig03" / f"{first.hash}.parquet" and first.path.is_file()
    assert first.meta["hash"] == first.hash and first.meta["config"]["sweep"]["alpha_num"] == 5
    assert first.recording is None
    again = accplat.run("fig03", results_dir=results_dir, **SMALL)
    assert again.cache_hit and again.hash == first.hash and again.table.equals(first.table)
    assert again.recording is not None and again.recording.is_file()  # written on the hit, as the CLI does
    loaded = accplat.load("fig03", results_dir=results_dir, **SMALL)
    assert loaded.cache_hit and loaded.hash == first.hash and loaded.table.equals(first.table)
    assert "fig03" in repr(loaded) and "5 rows" in repr(loaded)


def test_override_convention_matches_set(results_dir):
    from accplat import experiments

    via_api = experiments.key(experiments.load_experiment("fig03", api.set_options(
        dict(model__a_max=2, leader__profile="brake-to-stop", title="t", **SMALL))))
    via_set = experiments.key(experiments.load_experiment("fig03", [
        "model.a_max=2", "leader.profile=brake-to-stop", "title=t", "sweep.alpha_num=5", "numerics.duration=40.0"]))
    assert via_api == via_set
    assert api.dotted({"model.vehicles": 20}) == {"model__vehicles": 20}
    assert api.set_options({"vehicles": [{"index": 2, "tau": 0.5}], "numerics__speed_floor": False}) == [
        'vehicles=[{index = 2, tau = 0.5}]', "numerics.speed_floor=false"]


def test_load_of_a_config_not_stored_is_a_one_line_error(results_dir):
    with pytest.raises(ConfigError) as e:
        accplat.load("fig03", results_dir=results_dir, sweep__alpha_num=2)
    assert "no stored table for fig03" in one_line(e) and "missing" in str(e.value)


@pytest.mark.parametrize("call, words", [
    (lambda d: accplat.run("fig03", results_dir=d, model__vehicles=0), "model.vehicles = 0 is out of range"),
    (lambda d: accplat.run("no-such", results_dir=d), "experiment 'no-such': unknown"),
    (lambda d: accplat.run("fig03", results_dir=d, vehicle=3), "an override is section__key=value"),
    (lambda d: accplat.run("fig03", results_dir=d, model__nope=1), "model.nope: unknown key"),
    (lambda d: api.simulate(alpha=-1.0), "model.alpha = -1.0 is out of range"),
    (lambda d: api.simulate(law="idm", alpha=1.0), "law 'idm' has no parameter alpha"),
    (lambda d: api.simulate(every=0), "every = 0"),
    (lambda d: api.stability(alpha=0.5, h=0.0), "model.h = 0.0 is out of range"),
    (lambda d: api.stability(law="idm", alpha=0.5), "law 'idm' has no parameter alpha"),
])
def test_bad_parameters_raise_one_line_config_errors(results_dir, call, words):
    with pytest.raises(ConfigError) as e:
        call(results_dir)
    assert words in one_line(e)


def test_results_dir_that_is_a_file_is_refused(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError) as e:
        accplat.run("fig03", results_dir=tmp_path / "file" / "sub")
    assert "is not a directory" in one_line(e)


def test_simulate_matches_the_cli_and_is_tidy(tmp_path):
    traj = api.simulate(alpha=0.5, k=0.5, vehicles=4, duration=60.0, every=10)
    cli = subprocess.run([sys.executable, "-m", "accplat", "simulate", "--alpha", "0.5", "--k", "0.5",
                          "--vehicles", "4", "--duration", "60", "--json"],
                         capture_output=True, text=True, cwd=tmp_path, check=True)
    assert traj.summary() == json.loads(cli.stdout)
    on = api.simulate(alpha=0.5, k=0.5, vehicles=4, duration=60.0, every=10, after_collision=True)
    cli_on = subprocess.run([sys.executable, "-m", "accplat", "simulate", "--alpha", "0.5", "--k", "0.5",
                             "--vehicles", "4", "--duration", "60", "--json", "--after-collision"],
                            capture_output=True, text=True, cwd=tmp_path, check=True)
    assert on.summary() == json.loads(cli_on.stdout) and not on.stopped_at_collision
    assert traj.stopped_at_collision and traj.min_headway > on.min_headway  # the crash's aftermath left out
    t = on.table
    assert list(t.columns) == ["time", "vehicle", "position", "speed", "acceleration", "headway"]
    assert len(t) == (6000 // 10 + 1) * 5 and sorted(t.vehicle.unique()) == [0, 1, 2, 3, 4]
    assert traj.table.time.max() == pytest.approx(traj.collision_time)
    lead, first = t[t.vehicle == 0], t[t.vehicle == 1]  # the run on to the end
    assert lead.headway.isna().all() and lead.position.iloc[0] == 0.0
    assert first.position.to_numpy() == pytest.approx(lead.position.to_numpy() - first.headway.to_numpy() - 5.0)
    assert traj.collided and traj.collision_vehicle == 1 and 40 < traj.collision_time < 41
    assert traj.min_headway == traj.per_vehicle["min_headway"].min() and traj.hash and traj.config["kind"] == "single"


def test_simulate_routes_keywords_like_the_cli():
    traj = api.simulate(law="idm", T=1.2, tau=0.2, dt=0.02, duration=20.0, vehicles=2, leader="steady",
                        perturb_dx=1.0, per_vehicle=[{"index": 2, "td": 0.1}])
    cfg = traj.config
    assert cfg["model"]["law"] == "idm" and cfg["model"]["T"] == 1.2 and cfg["model"]["model"] == "general"
    assert cfg["numerics"]["dt"] == 0.02 and cfg["leader"]["profile"] == "steady"
    assert cfg["perturbation"]["dx"] == 1.0 and cfg["vehicles"] == [{"from": 2, "to": 2, "td": 0.1}]


def test_stability_matches_the_cli(tmp_path):
    out = api.stability(alpha=0.5, k=0.5, h=1.0, tau=0.1)
    cli = subprocess.run([sys.executable, "-m", "accplat", "stability", "--alpha", "0.5", "--k", "0.5",
                          "--tau", "0.1", "--json"], capture_output=True, text=True, cwd=tmp_path, check=True)
    assert out == json.loads(cli.stdout)
    idm = api.stability(law="idm", T=1.2, v=20.0)
    assert set(idm) == {"string_stable", "internally_stable", "low_frequency_stable", "peak_gain",
                        "peak_frequency", "unstable_roots"} and isinstance(idm["peak_gain"], float)


def _env(results: Path) -> dict:
    """The environment of a subprocess or kernel: this venv's python first on PATH, results in `results`."""
    env = {k: v for k, v in os.environ.items() if k not in ("ACCPLAT_EXPERIMENTS", "MPLBACKEND")}
    return dict(env, ACCPLAT_RESULTS=str(results), PATH=f"{Path(sys.executable).parent}{os.pathsep}{env['PATH']}")


def test_import_is_cheap_and_run_works_from_a_temp_dir(tmp_path):
    code = ("import sys, accplat; heavy = [m for m in ('numba', 'matplotlib') if m in sys.modules]; "
            "assert not heavy, heavy; accplat.Result; assert 'numba' not in sys.modules; "
            "print(accplat.run('fig03').table.head())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env=_env(tmp_path / "res"))
    assert out.returncode == 0, out.stderr
    assert "alpha" in out.stdout and list((tmp_path / "res" / "fig03").glob("*.parquet"))


def test_committed_notebook_has_no_outputs():
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code)


def test_notebook_runs(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    for key, value in _env(tmp_path / "res").items():
        monkeypatch.setenv(key, value)
    for key in ("ACCPLAT_EXPERIMENTS", "MPLBACKEND"):
        monkeypatch.delenv(key, raising=False)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {})]
    assert len(images) == 2  # both plots shown inline, after run() loaded the figures' module
