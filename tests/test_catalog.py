"""Experiment discovery (accplat.catalog): the shipped experiments, a user folder beside them, `accplat new`,
`--version` and `python -m accplat`. The installed-wheel path is tests/test_wheel.py."""

import importlib.metadata
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from accplat import __version__, catalog, experiments, store
from accplat.cli import app
from conftest import REPO

PAPER = [f"fig{n:02d}" for n in range(2, 12)]
BEYOND = ["ext01_brake", "ext01_square", "ext02", "ext03", "ext04_kappa", "ext04_theta", "ext05", "ext06", "ext07_idm",
          "ext07_ovm", "ext08", "ext09", "ext10", "ext11_degrade", "ext11_hold", "ext12", "ext13", "ext14_davis",
          "ext14_follower_stopper", "ext14_pi_saturation", "ext15", "ext16_cacc", "ext16_davis", "ext16_idm",
          "ext16_ovm", "ext17", "ext18_long", "ext18_medium", "ext18_short",
          "ext19", "ext20"]  # beyond the paper (ext18: measured data)
SHIPPED = sorted([*PAPER, *BEYOND])


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """An empty working folder outside the clone, with no experiment folder set."""
    monkeypatch.delenv("ACCPLAT_EXPERIMENTS", raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def one_line_error(r, *words):
    """A user error: exit 2, one line starting 'error:' that contains every word, no traceback."""
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and lines[0].startswith("error:"), r.output
    assert all(w in lines[0] for w in words), r.output


def test_the_package_data_is_the_repository_folder_itself():
    """One copy of each TOML: the package data is a link to experiments/, not a second set of files."""
    assert (REPO / "accplat" / "_experiments").is_symlink()
    assert catalog.shipped_dir() == (REPO / "experiments").resolve()
    assert catalog.names_in(catalog.shipped_dir()) == SHIPPED


def test_in_the_clone_reproduce_runs_exactly_the_shipped_experiments(monkeypatch):
    monkeypatch.delenv("ACCPLAT_EXPERIMENTS", raising=False)
    monkeypatch.chdir(REPO)
    assert experiments.available() == SHIPPED
    assert {e.origin for e in catalog.entries().values()} == {catalog.SHIPPED}
    r = CliRunner().invoke(app, ["list"])
    assert r.exit_code == 0 and "user:" not in r.output and "replaces" not in r.output


def test_an_empty_folder_still_knows_the_paper(folder):
    assert list(catalog.entries()) == SHIPPED and experiments.available() == SHIPPED
    exp = experiments.load_experiment("fig03")
    assert exp.name == "fig03" and exp.kind == "brake_closed_form"
    r = CliRunner().invoke(app, ["list"])
    assert r.exit_code == 0
    assert all(f"{n} " in r.output for n in SHIPPED) and r.output.count(" shipped ") == len(SHIPPED)


def test_a_user_file_adds_and_for_the_same_name_wins_and_says_so(folder):
    user = folder / "experiments"
    user.mkdir()
    fig04 = (catalog.shipped_dir() / "fig04.toml").read_text()
    (user / "fig04.toml").write_text(fig04.replace("vehicles = 10", "vehicles = 7"))
    (user / "mine.toml").write_text(fig04)
    known = catalog.entries()
    assert list(known) == sorted([*SHIPPED, "mine"])
    assert known["fig04"].origin == catalog.USER and known["fig04"].shadows == catalog.shipped_dir() / "fig04.toml"
    assert known["mine"].origin == catalog.USER and known["mine"].shadows is None
    assert known["fig03"].origin == catalog.SHIPPED
    assert experiments.load_experiment("fig04").model.vehicles == 7  # the user's number, not the shipped one
    assert experiments.load_experiment("mine").model.vehicles == 10  # a copy of the shipped one
    assert experiments.available() == ["fig04", "mine"]  # reproduce runs the user's folder
    out = CliRunner().invoke(app, ["list"]).output
    [row] = [line for line in out.splitlines() if line.startswith("fig04 ")]
    assert " user " in row and "replaces the shipped fig04" in row
    assert f"user:    {user.resolve()}" in out


def test_accplat_experiments_is_the_user_folder_and_must_exist(folder, monkeypatch):
    elsewhere = folder / "mine"
    elsewhere.mkdir()
    (elsewhere / "x.toml").write_text((catalog.shipped_dir() / "fig03.toml").read_text())
    (folder / "experiments").mkdir()  # ignored while ACCPLAT_EXPERIMENTS is set
    (folder / "experiments" / "y.toml").write_text((catalog.shipped_dir() / "fig03.toml").read_text())
    monkeypatch.setenv("ACCPLAT_EXPERIMENTS", str(elsewhere))
    assert list(catalog.entries()) == sorted([*SHIPPED, "x"])
    monkeypatch.setenv("ACCPLAT_EXPERIMENTS", str(folder / "missing"))
    one_line_error(CliRunner().invoke(app, ["list"]), "ACCPLAT_EXPERIMENTS", "not a directory")


def test_a_user_trace_is_found_beside_the_user_file(folder, monkeypatch):
    user = folder / "exps"
    user.mkdir()
    (user / "lead.csv").write_text("time,speed\n0,10\n100,20\n")
    (user / "traced.toml").write_text('kind = "single"\n[leader]\nprofile = "csv"\ntrace = "lead.csv"\n')
    monkeypatch.setenv("ACCPLAT_EXPERIMENTS", str(user))
    (folder / "work").mkdir()
    monkeypatch.chdir(folder / "work")  # not the file's folder: the trace path is relative to the file
    exp = experiments.load_experiment("traced")
    assert exp.leader.trace == str((user / "lead.csv").resolve()) and exp.leader.v0 == 10.0


def test_new_copies_a_shipped_experiment_and_never_overwrites(folder):
    r = CliRunner().invoke(app, ["new", "mine", "--from", "fig04"])
    assert r.exit_code == 0, r.output
    copy = folder / "experiments" / "mine.toml"
    assert copy.read_bytes() == (catalog.shipped_dir() / "fig04.toml").read_bytes()
    mine, fig04 = experiments.load_experiment("mine"), experiments.load_experiment("fig04")
    assert mine.name == "mine" and mine.numeric_dict() == fig04.numeric_dict()
    copy.write_text(copy.read_text() + "\n# edited\n")
    edited = copy.read_bytes()
    one_line_error(CliRunner().invoke(app, ["new", "mine", "--from", "fig03"]), str(copy), "already exists")
    assert copy.read_bytes() == edited
    assert sorted(p.name for p in copy.parent.iterdir()) == ["mine.toml"]  # no temp file left


@pytest.mark.parametrize("args,words", [
    (["new", "Bad", "--from", "fig04"], ["NAME", "[a-z0-9_-]+"]),
    (["new", "../x", "--from", "fig04"], ["NAME"]),
    (["new", "ok", "--from", "fig99"], ["--from", "fig99", "fig02"]),
    (["new", "ok", "--from", "../fig04"], ["--from"]),
])
def test_new_refuses_bad_names_and_writes_nothing(folder, args, words):
    one_line_error(CliRunner().invoke(app, args), *words)
    assert list(folder.iterdir()) == []


def test_new_refuses_a_shipped_name_unless_asked_to_shadow_it(folder):
    """`new fig02 --from fig04` would quietly put Fig. 4's config under Fig. 2's name: one line, exit 2, nothing."""
    for args in (["new", "fig02", "--from", "fig04"], ["new", "fig04", "--from", "fig04"]):
        one_line_error(CliRunner().invoke(app, args), "fig0", "shipped", "--shadow")
        assert list(folder.iterdir()) == []
    r = CliRunner().invoke(app, ["new", "fig02", "--from", "fig04", "--shadow"])
    assert r.exit_code == 0 and "replaces the shipped fig02" in r.output, r.output
    copy = folder / "experiments" / "fig02.toml"
    assert copy.read_bytes() == (catalog.shipped_dir() / "fig04.toml").read_bytes()
    assert catalog.entries()["fig02"].shadows == catalog.shipped_dir() / "fig02.toml"
    r = CliRunner().invoke(app, ["new", "mine", "--from", "fig04", "--shadow"])  # --shadow on a new name: a copy
    assert r.exit_code == 0 and "replaces" not in r.output, r.output


def test_new_into_a_file_is_a_clean_error(folder):
    (folder / "experiments").write_text("not a folder")
    one_line_error(CliRunner().invoke(app, ["new", "ok", "--from", "fig04"]), "experiments", "not a directory")


def test_version_names_the_package_and_the_code():
    assert __version__ == importlib.metadata.version("accplat")  # pyproject.toml and accplat/__init__.py agree
    r = CliRunner().invoke(app, ["--version"])
    assert r.exit_code == 0 and r.output.strip() == f"accplat {__version__} (code version {store.code_version()})"


def test_python_dash_m_runs_the_same_cli(folder):
    r = subprocess.run([sys.executable, "-m", "accplat", "--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == f"accplat {__version__} (code version {store.code_version()})"
    r = subprocess.run([sys.executable, "-m", "accplat", "run", "nope"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("error: experiment 'nope': unknown; available: ext01_brake")
