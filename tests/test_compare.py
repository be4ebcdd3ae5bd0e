"""accplat compare: identical, same classes with the float differences, or the flipped cells."""

import json
import shutil

import numpy as np
from typer.testing import CliRunner

from accplat import compare, store
from accplat.cli import app


def make_results(tmp_path, exps, name):
    """A reproduced results folder of the test's small experiments."""
    results = tmp_path / name
    r = CliRunner().invoke(app, ["--results-dir", str(results), "reproduce"], env={"ACCPLAT_EXPERIMENTS": str(exps)})
    assert r.exit_code == 0, r.output
    return results


def doctor(results, name, change):
    """Rewrite one stored table with `change` applied, and its manifest entry's data checksum."""
    manifest = json.loads((results / "manifest.json").read_text())
    entry = next(e for e in manifest["experiments"] if e["name"] == name)
    table, meta = store.read_table(results / name / f"{entry['hash']}.parquet")
    change(table)
    store.write_table(results / name / f"{entry['hash']}.parquet", table, meta)
    entry["data_sha256"] = store.read_meta(results / name / f"{entry['hash']}.parquet")["data_sha256"]
    entry["table"] = str(results / name / f"{entry['hash']}.parquet")
    (results / "manifest.json").write_text(json.dumps(manifest))


def test_identical_same_classes_and_flips(tmp_path):
    exps = tmp_path / "experiments"
    exps.mkdir()
    (exps / "quick.toml").write_text("""kind = "collision_boundary"
[model]
vehicles = 3
[numerics]
duration = 30.0
[sweep]
column_num = 4
scan_step = 0.25
""")
    a = make_results(tmp_path, exps, "a")
    b = tmp_path / "b"
    shutil.copytree(a, b)
    text = (b / "manifest.json").read_text().replace(str(a), str(b))
    (b / "manifest.json").write_text(text)
    assert compare.compare(a, b)["quick"]["verdict"] == "identical"
    doctor(b, "quick", lambda t: t.__setitem__("k_safe", t["k_safe"] + 1e-15))
    r = compare.compare(a, b)["quick"]
    assert r["verdict"] == "same classes" and 0 < r["float_diff"]["k_safe"] < 1e-14 and not r["flips"]
    run = CliRunner().invoke(app, ["compare", str(a), str(b)])
    assert run.exit_code == 0 and "same classes" in run.output and "k_safe" in run.output
    flipped = {"boundary": "no_collision", "no_collision": "boundary", "collides_to_row_max": "boundary"}
    doctor(b, "quick", lambda t: t.__setitem__("status", np.where(t.index == 2, flipped[t["status"][2]],
                                                                  t["status"])))
    r = compare.compare(a, b)["quick"]
    run = CliRunner().invoke(app, ["compare", str(a), str(b)])
    assert run.exit_code == 1 and "class flips" in run.output
    assert r["verdict"] == "class flips" and r["flips"] == {"status": [2]} and "k_safe" in r["float_diff"]


def test_a_missing_manifest_is_one_line(tmp_path):
    r = CliRunner().invoke(app, ["compare", str(tmp_path), str(tmp_path)])
    assert r.exit_code == 2 and r.output.startswith("error:") and len(r.output.strip().splitlines()) == 1
