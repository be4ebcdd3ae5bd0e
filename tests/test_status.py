"""`accplat status` (current / stale with what changed / missing / corrupt, outputs older than their table,
exit code, reads only) and the environment provenance in tables, the manifest and `accplat show`."""

import json
import os
import subprocess
import sys
import textwrap

import pytest
from typer.testing import CliRunner

from accplat import store
from accplat.cli import app

from test_oserrors import ONE, QUICK

ENV_KEYS = {"python", "numpy", "numba", "llvmlite", "pandas", "pyarrow", "rerun_sdk", "platform", "cpu_model",
            "cpu_count"}


@pytest.fixture
def exps(tmp_path, monkeypatch):
    d = tmp_path / "experiments"
    d.mkdir()
    (d / "quick.toml").write_text(QUICK)
    (d / "one.toml").write_text(ONE)
    monkeypatch.setenv("ACCPLAT_EXPERIMENTS", str(d))
    return d


def cli(results, *args):
    return CliRunner().invoke(app, ["--results-dir", str(results), *args])


def status(results) -> tuple[int, dict]:
    r = cli(results, "status", "--json")
    return r.exit_code, {e["name"]: e for e in json.loads(r.stdout)["experiments"]}


def test_status_through_a_reproduction_and_edits(exps, tmp_path):
    results = tmp_path / "results"
    code, st = status(results)
    assert code == 1 and {e["state"] for e in st.values()} == {"missing"}

    assert cli(results, "reproduce").exit_code == 0
    code, st = status(results)
    assert code == 0, st
    assert st["quick"]["state"] == st["one"]["state"] == "current"
    assert st["quick"]["figure"] == "current" and st["quick"]["recording"] == "current"
    assert st["one"]["figure"] is None  # kind single has no figure
    text = cli(results, "status")
    assert text.exit_code == 0 and "2 of 2 experiments current" in text.stdout

    (exps / "quick.toml").write_text(QUICK.replace("vehicles = 3", "vehicles = 4"))
    code, st = status(results)
    assert code == 1
    assert st["quick"]["state"] == "stale" and st["quick"]["changes"] == ["config model.vehicles: 3 -> 4"]
    assert st["one"]["state"] == "current"
    text = cli(results, "status")
    assert text.exit_code == 1 and "changed: config model.vehicles: 3 -> 4" in text.stdout

    (exps / "quick.toml").write_text(QUICK)  # back: current again, nothing was rewritten by status
    assert status(results)[0] == 0


def test_status_reports_a_code_change(exps, tmp_path, monkeypatch):
    results = tmp_path / "results"
    assert cli(results, "reproduce").exit_code == 0
    old = {name: store.read_meta(p)["code_version"] for name in ("quick", "one")
           for p in (results / name).glob("*.parquet")}
    monkeypatch.setattr(store, "code_version", lambda kind=None: "0.1.0+000000000000")
    code, st = status(results)
    assert code == 1
    for name, e in st.items():
        assert e["state"] == "stale" and e["changes"] == [f"code version: {old[name]} -> 0.1.0+000000000000"]


def test_status_corrupt_and_outdated_outputs(exps, tmp_path):
    results = tmp_path / "results"
    assert cli(results, "reproduce").exit_code == 0
    _, st = status(results)
    quick_table = results / "quick" / os.path.basename(st["quick"]["table"])
    one_table = results / "one" / os.path.basename(st["one"]["table"])

    figure = results / "figures" / "quick.png"
    t = quick_table.stat().st_mtime
    os.utime(figure, (t - 10, t - 10))  # no longer the file its stamp was recorded for
    one_table.with_suffix(".rrd").unlink()
    code, st = status(results)
    assert code == 1
    assert st["quick"]["state"] == "current" and st["quick"]["figure"] == "stale"
    assert st["one"]["state"] == "current" and st["one"]["recording"] == "missing"

    quick_table.write_bytes(quick_table.read_bytes()[:-100])  # truncated
    code, st = status(results)
    assert code == 1 and st["quick"]["state"] == "corrupt" and st["quick"]["detail"].startswith("unreadable")


def test_status_reads_only_and_never_imports_the_kernel(exps, tmp_path):
    results = tmp_path / "results"
    assert cli(results, "reproduce").exit_code == 0
    before = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in results.rglob("*") if p.is_file()}
    script = textwrap.dedent(f"""
        import sys
        from accplat.cli import app
        try:
            app(["--results-dir", {str(results)!r}, "status"], prog_name="accplat")
        except SystemExit as e:
            assert e.code == 0, e.code
        heavy = ("numba", "accplat.kernel", "pandas", "pyarrow", "matplotlib", "rerun")
        assert not [m for m in sys.modules if m.startswith(heavy)], [m for m in sys.modules if m.startswith(heavy)]
    """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, ACCPLAT_EXPERIMENTS=str(exps)))
    assert p.returncode == 0, p.stderr
    after = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in results.rglob("*") if p.is_file()}
    assert after == before


def test_environment_provenance_in_tables_manifest_and_show(exps, tmp_path):
    results = tmp_path / "results"
    assert cli(results, "reproduce").exit_code == 0
    tables = sorted(results.glob("*/*.parquet"))
    assert len(tables) == 2
    for table in tables:
        env = store.read_meta(table)["environment"]
        assert set(env) == ENV_KEYS
        assert env["python"] == ".".join(map(str, sys.version_info[:3]))
        assert env["numba"] == __import__("numba").__version__ and env["cpu_count"] == os.cpu_count()
    manifest = json.loads((results / "manifest.json").read_text())
    assert set(manifest["environment"]) == ENV_KEYS
    assert all(e["environment"] == manifest["environment"] for e in manifest["experiments"])
    shown = json.loads(cli(results, "show", "quick").stdout)
    assert shown["environment"] == store.read_meta(results / "quick" / os.path.basename(shown["path"]))["environment"]


def test_status_trusts_a_stamp_only_while_the_table_is_unchanged(exps, tmp_path, monkeypatch):
    """A table written (or verified) here is stamped: status then checks its stamp, not its data; without a stamp,
    or once the file changed, it reads the table whole again, and writes nothing either way."""
    from collections import Counter

    results = tmp_path / "results"
    assert cli(results, "reproduce").exit_code == 0
    reads = Counter()
    real = store.read_table
    monkeypatch.setattr(store, "read_table", lambda path: reads.update([path.parent.name]) or real(path))
    code, st = status(results)
    assert code == 0 and not reads, reads

    stamps = results / "quick" / store.STAMPS
    saved = stamps.read_bytes()
    stamps.unlink()  # e.g. a results folder copied from elsewhere without its stamps
    code, st = status(results)
    assert st["quick"]["state"] == "current" and reads == Counter(quick=1)
    assert code == 1 and st["quick"]["recording"] == "stale"  # its key was in the stamps too: rewritten next time
    assert not stamps.exists()  # status writes nothing, not even a stamp

    stamps.write_bytes(saved)
    table = results / "quick" / os.path.basename(st["quick"]["table"])
    data = table.read_bytes()
    table.write_bytes(data[:-100] + bytes(100))  # the same size, another file
    code, st = status(results)
    assert code == 1 and st["quick"]["state"] == "corrupt" and reads == Counter(quick=2)
