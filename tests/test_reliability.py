"""Reliability: random bad input never crashes, interrupted and concurrent runs never leave a partial or
wrong table, and the same config always gives the same data."""

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from accplat import config, experiments, store
from accplat.cli import app
from accplat.config import ConfigError

ACCPLAT = str(Path(sys.executable).with_name("accplat"))

SLOW = """title = "slow"
caption = "a sweep whose bisection and final runs take seconds after its first progress report"
kind = "collision_boundary"
[model]
vehicles = 10
[leader]
profile = "brake-to-stop"
v0 = 32.0
[numerics]
duration = 600.0
[sweep]
column_start = 0.2
column_stop = 4.0
column_num = 160
row_min = 0.0
row_max = 2.0
scan_step = 0.25
resolution = 0.002
"""


@pytest.fixture
def exps(tmp_path):
    d = tmp_path / "experiments"
    d.mkdir()
    (d / "slow.toml").write_text(SLOW)
    (d / "quick.toml").write_text(SLOW.replace("column_num = 160", "column_num = 4")
                                  .replace("duration = 600.0", "duration = 60.0")
                                  .replace("scan_step = 0.25", "scan_step = 0.1")
                                  .replace("resolution = 0.002", "resolution = 0.005")
                                  .replace("vehicles = 10", "vehicles = 3"))
    return d


def cli(exps, results, *args, **kw):
    env = dict(os.environ, ACCPLAT_EXPERIMENTS=str(exps))
    return subprocess.Popen([ACCPLAT, "--results-dir", str(results), *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def finals(results, name):
    return sorted((results / name).glob("*.parquet")) if (results / name).exists() else []


def started_sweep(p):
    """Read the run's `--progress lines` reports until one says the sweep is under way but not finished (runs
    done, more to come); return the lines read. The scan before the first report includes numba's compile where
    the cache is cold, so the signal lands in the sweep, not in the compiler."""
    lines = []
    for line in p.stderr:
        lines.append(line)
        report = re.fullmatch(r"slow: (\d+)/(\d+) runs", line.strip())
        if report and 0 < int(report[1]) < int(report[2]):
            return lines
    raise AssertionError(f"the run ended without reporting a sweep in progress: {lines}, {p.communicate()}")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_killed_run_leaves_no_table_and_the_next_run_succeeds(exps, tmp_path, sig):
    results = tmp_path / "results"
    p = cli(exps, results, "--progress", "lines", "run", "slow")
    started_sweep(p)
    # After the first report come the bisection steps and the long final runs: seconds of kernel work, against
    # the microseconds between reading that line and the signal arriving.
    assert p.poll() is None, "the slow sweep finished before it could be signalled: make SLOW bigger"
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    assert p.returncode != 0
    if sig == signal.SIGINT:
        assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("error: interrupted")
    assert finals(results, "slow") == []
    p = cli(exps, results, "run", "slow")
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    [table] = finals(results, "slow")
    assert store.cached(table, table.stem)
    assert not list((results / "slow").glob(".*.tmp"))


@pytest.mark.slow
def test_two_processes_on_the_same_config_both_succeed_and_leave_one_table(exps, tmp_path):
    results = tmp_path / "results"
    procs = [cli(exps, results, "run", "quick") for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    [table] = finals(results, "quick")
    assert store.cached(table, table.stem)
    assert not list((results / "quick").glob(".*.tmp"))


def test_corrupt_or_mismatched_cached_table_is_recomputed(exps, tmp_path):
    results = tmp_path / "results"
    runner = CliRunner()
    env = {"ACCPLAT_EXPERIMENTS": str(exps)}
    assert runner.invoke(app, ["--results-dir", str(results), "run", "quick"], env=env).exit_code == 0
    [table] = finals(results, "quick")
    good = table.read_bytes()
    table.write_bytes(good[: len(good) // 2])  # truncated
    r = runner.invoke(app, ["--results-dir", str(results), "run", "quick"], env=env)
    assert r.exit_code == 0 and "unreadable" in r.output and "computed" in r.output
    assert store.cached(table, table.stem)
    # a table whose stored config does not belong to its hash
    df, meta = store.read_table(table)
    meta["config"]["model"]["alpha"] = 9.0
    store.write_table(table, df, meta)
    r = runner.invoke(app, ["--results-dir", str(results), "run", "quick"], env=env)
    assert "does not match" in r.output and "computed" in r.output


def data_hash(exps, results, threads):
    env = dict(os.environ, ACCPLAT_EXPERIMENTS=str(exps), NUMBA_NUM_THREADS=str(threads))
    subprocess.run([ACCPLAT, "--results-dir", str(results), "run", "quick", "--force"], env=env, check=True,
                   capture_output=True)
    show = subprocess.run([ACCPLAT, "--results-dir", str(results), "show", "quick"], env=env, check=True,
                          capture_output=True, text=True)
    return json.loads(show.stdout)["data_sha256"]


@pytest.mark.slow
def test_same_config_same_data_across_processes_and_thread_counts(exps, tmp_path):
    first = data_hash(exps, tmp_path / "a", 1)
    assert first == data_hash(exps, tmp_path / "b", 2) == data_hash(exps, tmp_path / "a", 2)


def test_a_tables_key_covers_the_code_its_numbers_depend_on(tmp_path, monkeypatch):
    """fig04's key (a collision_boundary table) changes with the kernel, a law or its own kind, and not when a kind
    is added or another kind is edited; views are never hashed."""
    for name in store.NUMERIC_MODULES:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes((store.PACKAGE_DIR / name).read_bytes())
    assert not any(name.startswith("views/") for name in store.NUMERIC_MODULES)
    monkeypatch.setattr(store, "PACKAGE_DIR", tmp_path)
    kind = experiments.load_experiment("fig04").kind
    assert kind == "collision_boundary"
    before = store.code_version(kind)
    (tmp_path / "kinds" / "unrelated_new_kind.py").write_text("# a new kind\n")
    (tmp_path / "kinds" / "acc_share.py").write_text((tmp_path / "kinds" / "acc_share.py").read_text() + "\n# edited\n")
    assert store.code_version(kind) == before
    assert {"kinds/collision_boundary.py", "kinds/common.py"} <= set(store.kind_modules("boundary_family"))
    family = store.code_version("boundary_family")
    for edited in ("kernel.py", "laws/ovm.py", "kinds/common.py", "kinds/collision_boundary.py"):
        (tmp_path / edited).write_text((tmp_path / edited).read_text() + "\n# edited\n")
        assert store.code_version(kind) != before, edited
        assert store.code_version("boundary_family") != family, edited  # it imports collision_boundary
        before, family = store.code_version(kind), store.code_version("boundary_family")


def test_a_kind_only_module_keys_only_the_kinds_that_import_it(tmp_path, monkeypatch):
    """accplat/calibrate.py (store.KIND_NUMERIC) is in the calibration kind's key and in no other kind's."""
    for name in store.NUMERIC_MODULES:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes((store.PACKAGE_DIR / name).read_bytes())
    monkeypatch.setattr(store, "PACKAGE_DIR", tmp_path)
    before = {kind: store.code_version(kind) for kind in ("calibration", "ring", "collision_boundary")}
    (tmp_path / "calibrate.py").write_text((tmp_path / "calibrate.py").read_text() + "\n# edited\n")
    after = {kind: store.code_version(kind) for kind in before}
    assert after["calibration"] != before["calibration"]
    assert after["ring"] == before["ring"] and after["collision_boundary"] == before["collision_boundary"]


def test_every_module_a_numeric_module_imports_is_hashed():
    """The key follows the code: whatever accplat module a core module or a kind imports (`from . import x`,
    `from .x import`, `from .. import x`, `from ..x import`) is itself among the hashed modules (NUMERIC_MODULES),
    except what holds no numbers: the registries, errors, and executors (where a batch runs, locally or on a
    cluster; the same numbers either way, tests/test_executors.py). A module the numbers depend on but the key does
    not cover would leave a stale table looking current (as road.py once did)."""
    import re

    hashed = set(store.NUMERIC_MODULES)
    missing = []
    for name in sorted(hashed):
        text = (store.PACKAGE_DIR / name).read_text(encoding="utf-8")
        here = Path(name).parent
        for dots, mod, names in re.findall(r"^\s*from (\.+)(\w*) import ([\w, ]+)", text, re.M):
            base = here
            for _ in range(len(dots) - 1):
                base = base.parent
            targets = [mod] if mod else [n.strip() for n in names.split(",")]
            for t in targets:
                for candidate in (base / f"{t}.py", base / t / "__init__.py"):
                    if (store.PACKAGE_DIR / candidate).is_file():
                        rel = candidate.as_posix()
                        if rel not in hashed and rel not in ("errors.py", "executors.py", "kinds/__init__.py",
                                                               "laws/__init__.py"):
                            missing.append(f"{name} imports {rel}")
                        break
    assert not missing, missing


# --- property-based: random configs and options -------------------------------------------------------

KEYS = {"model": ["model", "alpha", "k", "h", "a_max", "v_max", "tau", "td", "xi", "vehicles", "D", "bogus"],
        "leader": ["profile", "v0", "period", "trace", "bogus"],
        "numerics": ["dt", "duration", "update_order", "speed_floor", "collision_threshold", "delay_rounding",
                     "delay_history", "bogus"],
        "perturbation": ["vehicle", "dx", "dv"],
        "sweep": ["column", "column_start", "column_stop", "column_num", "row", "row_min", "row_max", "scan_step",
                  "resolution", "x", "panel_values"]}
VALUES = st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                   st.text(max_size=12),
                   st.sampled_from(["simple", "general", "steady", "csv", "alpha", "k", "tau", "td", "xi", "round"]),
                   st.lists(st.floats(-5, 5), max_size=3))


@st.composite
def raw_configs(draw):
    raw = {"kind": draw(st.sampled_from(["single", "collision_boundary", "stability_map", "perturbation_region",
                                         "nope", 3]))}
    for section in draw(st.lists(st.sampled_from(list(KEYS) + ["junk"]), max_size=4, unique=True)):
        keys = KEYS.get(section, ["x"])
        raw[section] = draw(st.dictionaries(st.sampled_from(keys), VALUES, max_size=4))
    if draw(st.booleans()):
        raw[draw(st.sampled_from(["model", "numerics"]))] = draw(VALUES)  # a section that is not a table
    return raw


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw_configs())
def test_loader_gives_an_experiment_or_a_one_line_config_error(raw):
    try:
        exp = config.resolve(raw, "fuzz")
    except ConfigError as e:
        assert "\n" not in str(e) and str(e)
    else:
        json.dumps(exp.to_dict())  # resolved configs are always serialisable
        config.config_hash(exp, "v")


def toml_literal(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, list):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    return json.dumps(v) if isinstance(v, str) else str(v)


# Overrides that stay cheap to run when valid (the work limit guards the rest).
CHEAP = {"model": ["alpha", "k", "h", "a_max", "tau", "td", "xi", "bogus"],
         "numerics": ["update_order", "speed_floor", "collision_threshold", "dt", "bogus"],
         "leader": ["profile", "v0", "period"],
         "sweep": ["column", "row", "row_min", "row_max", "column_start", "column_stop", "resolution", "scan_step"],
         "bogus": ["x"]}


@st.composite
def overrides(draw):
    out = []
    for _ in range(draw(st.integers(1, 3))):
        section = draw(st.sampled_from(list(CHEAP)))
        key = draw(st.sampled_from(CHEAP[section]))
        value = draw(st.one_of(VALUES.map(toml_literal), st.text(max_size=8)))
        out.append(f"{section}.{key}={value}")
    return out


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(sets=overrides())
def test_cli_run_with_random_overrides_runs_or_fails_cleanly(tmp_path_factory, sets):
    exps = tmp_path_factory.mktemp("e")
    (exps / "tiny.toml").write_text(SLOW.replace("column_num = 160", "column_num = 2")
                                    .replace("duration = 600.0", "duration = 20.0")
                                    .replace("resolution = 0.002", "resolution = 0.005")
                                    .replace("vehicles = 10", "vehicles = 2"))
    results = tmp_path_factory.mktemp("r")
    args = ["--results-dir", str(results), "run", "tiny"] + [x for s in sets for x in ("--set", s)]
    r = CliRunner().invoke(app, args, env={"ACCPLAT_EXPERIMENTS": str(exps)})
    assert "Traceback" not in r.output
    assert r.exit_code in (0, 2), (sets, r.output, r.exception)
    if r.exit_code == 2:
        assert r.output.startswith("error:") and len(r.output.strip().splitlines()) == 1
        assert not list(results.rglob("*.parquet"))
    else:
        assert len(list(results.rglob("*.parquet"))) == 1


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["--alpha", "--k", "--h", "--dt", "--tau", "--td", "--xi", "--a-max",
                                           "--v0", "--vehicles", "--leader", "--model", "--update-order"]),
                          st.one_of(st.text(max_size=6), st.floats(-1e3, 1e3).map(repr), st.integers(-5, 50).map(str))),
                max_size=3))
def test_cli_simulate_with_random_options_runs_or_fails_cleanly(opts):
    args = ["simulate", "--json", "--duration", "5", "--vehicles", "2"] + [x for o in opts for x in o]
    r = CliRunner().invoke(app, args)
    assert r.exit_code in (0, 2), (args, r.output, r.exception)
    assert r.exception is None or isinstance(r.exception, SystemExit)
    if r.exit_code == 0:
        json.loads(r.output)
