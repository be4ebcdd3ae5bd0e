"""Every command through Typer's test runner, on small experiments; bad input exits 2 with one line."""

import json

import numpy as np

import pytest
from typer.testing import CliRunner

from accplat.cli import app

TINY = """title = "tiny"
caption = "a small boundary sweep"
kind = "collision_boundary"
[model]
vehicles = 3
[leader]
profile = "brake-to-stop"
v0 = 10.0
[numerics]
duration = 40.0
[sweep]
column = "alpha"
column_start = 1.5
column_stop = 2.5
column_num = 3
row = "k"
row_min = 0.0
row_max = 1.5
scan_step = 0.1
resolution = 0.025
"""


@pytest.fixture
def env(tmp_path, monkeypatch):
    exps = tmp_path / "experiments"
    exps.mkdir()
    (exps / "tiny.toml").write_text(TINY)
    monkeypatch.setenv("ACCPLAT_EXPERIMENTS", str(exps))
    results = tmp_path / "results"
    runner = CliRunner()

    def invoke(*args):
        return runner.invoke(app, ["--results-dir", str(results), *args])

    return invoke, results, exps


def files(root):
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file()) if root.exists() else []


def test_list(env):
    invoke, _, _ = env
    r = invoke("list")
    assert r.exit_code == 0 and "tiny" in r.output


def test_run_cache_hit_miss_and_force(env):
    invoke, results, _ = env
    r = invoke("run", "tiny")
    assert r.exit_code == 0, r.output
    assert "computed" in r.output
    tables = list((results / "tiny").glob("*.parquet"))
    assert len(tables) == 1
    mtime = tables[0].stat().st_mtime_ns
    r = invoke("run", "tiny")
    assert "cache hit" in r.output and "nothing was run" in r.output
    assert tables[0].stat().st_mtime_ns == mtime
    r = invoke("run", "tiny", "--force")
    assert "computed" in r.output and tables[0].stat().st_mtime_ns != mtime
    r = invoke("run", "tiny", "--set", "model.vehicles=2")
    assert "computed" in r.output
    assert len(list((results / "tiny").glob("*.parquet"))) == 2


def test_plot_needs_a_table_then_draws_from_it(env):
    invoke, results, _ = env
    r = invoke("plot", "tiny")
    assert r.exit_code == 2 and "run `accplat run tiny` first" in r.output
    invoke("run", "tiny")
    r = invoke("plot", "tiny")
    assert r.exit_code == 0 and (results / "figures" / "tiny.png").stat().st_size > 1000


def test_show_prints_provenance(env):
    invoke, results, _ = env
    invoke("run", "tiny")
    r = invoke("show", "tiny")
    assert r.exit_code == 0
    meta = json.loads(r.output)
    assert {"config", "hash", "package_version", "code_version", "git_commit", "timings"} <= set(meta)
    assert meta["config"]["model"]["vehicles"] == 3


def test_reproduce_runs_and_plots_everything(env):
    invoke, results, _ = env
    r = invoke("reproduce")
    assert r.exit_code == 0, r.output
    assert (results / "figures" / "tiny.png").is_file()
    r = invoke("reproduce")
    assert "cache hit" in r.output


def test_simulate_json():
    r = CliRunner().invoke(app, ["simulate", "--json", "--alpha", "0.5", "--k", "0.3", "--leader", "brake-to-stop",
                                 "--v0", "32", "--duration", "100", "--vehicles", "3"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["collided"] is True and out["collision_vehicle"] == 1 and out["collision_time"] > 0
    assert len(out["peak_abs_acceleration"]) == 3 and out["min_headway"] <= 0
    r = CliRunner().invoke(app, ["simulate", "--json", "--vehicles", "2", "--duration", "30"])
    assert json.loads(r.output)["collided"] is False


def test_simulate_table():
    r = CliRunner().invoke(app, ["simulate", "--vehicles", "2", "--duration", "30", "--tau", "0.3", "--td", "0.3",
                                 "--xi", "0.75"])
    assert r.exit_code == 0 and "no collision" in r.output


def test_stability_json():
    r = CliRunner().invoke(app, ["stability", "--json", "--alpha", "1", "--k", "0.4"])
    out = json.loads(r.output)
    assert out["string_stable"] is False and out["peak_gain"] > 1
    r = CliRunner().invoke(app, ["stability", "--json", "--tau", "0.3", "--td", "0.3", "--xi", "0.75"])
    assert json.loads(r.output)["string_stable"] is True


@pytest.mark.parametrize("args,field", [
    (["run", "nope"], "experiment 'nope'"),
    (["run", "../x"], "experiment name"),
    (["run", "tiny", "--set", "model.nope=1"], "model.nope"),
    (["run", "tiny", "--set", "model.h=0"], "model.h"),
    (["run", "tiny", "--set", "numerics.dt=-1"], "numerics.dt"),
    (["simulate", "--h", "0"], "model.h"),
    (["simulate", "--dt", "0"], "numerics.dt"),
    (["simulate", "--a-max", "-1"], "model.a_max"),
    (["simulate", "--td", "-0.1"], "model.td"),
    (["stability", "--h", "-1"], "model.h"),
    (["show", "missing.parquet"], "no such file"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(env, args, field):
    invoke, results, _ = env
    r = invoke(*args)
    assert r.exit_code == 2
    assert field in r.output
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:")
    assert "Traceback" not in r.output
    assert files(results) == []


def test_malformed_toml_is_a_clean_error(env):
    invoke, results, exps = env
    (exps / "broken.toml").write_text("kind = [")
    r = invoke("run", "broken")
    assert r.exit_code == 2 and "malformed TOML" in r.output and files(results) == []


def test_help_reads_like_documentation():
    r = CliRunner().invoke(app, ["--help"])
    assert r.exit_code == 0
    for cmd in ("list", "run", "plot", "reproduce", "show", "simulate", "stability"):
        assert cmd in r.output
    r = CliRunner().invoke(app, ["simulate", "--help"])
    assert "--alpha" in r.output and "--perturb-dx" in r.output


def test_run_writes_a_recording_and_reproduce_a_manifest(env):
    invoke, results, _ = env
    r = invoke("reproduce")
    assert r.exit_code == 0, r.output
    rrd = list((results / "tiny").glob("*.rrd"))
    assert len(rrd) == 1 and rrd[0].stat().st_size > 0
    manifest = json.loads((results / "manifest.json").read_text())
    [entry] = manifest["experiments"]
    import hashlib

    assert entry["name"] == "tiny"
    assert entry["table_sha256"] == hashlib.sha256(open(entry["table"], "rb").read()).hexdigest()
    assert entry["figure"].endswith("tiny.png") and entry["recording"] == str(rrd[0])
    rrd[0].unlink()  # a missing recording is rebuilt from the cached table, without a rerun
    r = invoke("run", "tiny")
    assert "cache hit" in r.output and rrd[0].is_file()
    r = invoke("view", "tiny")
    assert r.exit_code == 0 and str(rrd[0]) in r.output


def test_simulate_rrd_round_trip(tmp_path):
    from accplat import recording

    path = tmp_path / "one.rrd"
    r = CliRunner().invoke(app, ["--results-dir", str(tmp_path), "simulate", "--json", "--vehicles", "3",
                                 "--duration", "20", "--rrd", "one.rrd", "--rrd-every", "1"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    t, v = recording.read_series(path, "runs/run/velocity")
    assert v.shape == (2001, 3)
    np.testing.assert_allclose(v.min(axis=0), out["min_speed"])
    np.testing.assert_allclose(v.max(axis=0), out["max_speed"])
    assert recording.read_properties(path)["config"]["model"]["vehicles"] == 3
    for bad in (str(tmp_path / "x.txt"), "../escape.rrd", "/tmp/elsewhere.rrd"):
        r = CliRunner().invoke(app, ["--results-dir", str(tmp_path / "res"), "simulate", "--rrd", bad])
        assert r.exit_code == 2 and r.output.startswith("error:"), bad
    assert not (tmp_path / "escape.rrd").exists()


def test_work_limit_needs_yes(env):
    invoke, results, _ = env
    r = invoke("run", "tiny", "--set", "model.vehicles=100000", "--set", "numerics.duration=1000.0")
    assert r.exit_code == 2 and "--yes" in r.output and files(results) == []
    r = CliRunner().invoke(app, ["simulate", "--vehicles", "100000", "--duration", "100000"])
    assert r.exit_code == 2 and "--yes" in r.output


def test_an_edited_title_or_caption_reuses_the_table_and_the_figure_shows_it(env, monkeypatch):
    """Title and caption are presentation: not hashed, not checked against the stored table; the figure draws the
    experiment file's current ones."""
    from accplat.views import VIEWS

    invoke, results, _ = env
    assert invoke("run", "tiny").exit_code == 0
    r = invoke("run", "tiny", "--set", "title='retitled'", "--set", "caption='new words'")
    assert r.exit_code == 0 and "cache hit" in r.output and "recomputing" not in r.output
    seen = []
    real = VIEWS["collision_boundary"].draw
    monkeypatch.setattr(VIEWS["collision_boundary"], "draw", lambda exp, *a: seen.append(exp) or real(exp, *a))
    assert invoke("plot", "tiny", "--set", "title='retitled'").exit_code == 0
    assert seen[0].title == "retitled"


def test_the_console_script_flushes_and_keeps_the_exit_status(tmp_path):
    """`accplat` (cli.main) ends with os._exit after the command: what it printed into a pipe (block-buffered)
    arrives whole, and the exit status is the command's (0, or 2 for a user mistake, with its one line)."""
    import json
    import subprocess
    import sys

    def accplat(*args):
        return subprocess.run([sys.executable, "-m", "accplat", "--results-dir", str(tmp_path), *args],
                              capture_output=True, text=True, timeout=300)

    r = accplat("simulate", "--duration", "5", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["collided"] is False
    r = accplat("simulate", "--vehicles", "0")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == ["error: model.vehicles = 0 is out of range: allowed >= 1 and <= 100000"]
    r = accplat("list")
    assert r.returncode == 0 and r.stdout.rstrip().splitlines()[-1].startswith("shipped: ")
