"""The installed-package path (issue 14): build the wheel from a copy of the source, install it into a fresh
virtual environment, and from an empty folder list the experiments, run and plot fig03 and ask the version.

One test, slow by nature: about a minute and a half on the 2-core machine, most of it pip installing the
dependencies (from pip's cache, which `make test`'s own install has just filled; pip may reach PyPI).
"""

import os
import shutil
import subprocess
import sys
import zipfile

from accplat import __version__, experiments, store
from conftest import REPO

PAPER = [f"fig{n:02d}" for n in range(2, 12)]
# What a clean clone does not hold: local environments, results, build leftovers (a stale build/ would leak
# deleted modules into the wheel, which is why the wheel is built from a copy).
NOT_SOURCE = shutil.ignore_patterns(".venv", ".git", "results", "build", "dist", "*.egg-info", "__pycache__",
                                    ".pytest_cache", ".hypothesis")


def clean_env() -> dict:
    """This environment without what would point the installed accplat at the clone or at other folders."""
    drop = {"PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "ACCPLAT_EXPERIMENTS", "ACCPLAT_RESULTS", "ACCPLAT_SCHEDULER"}
    return {k: v for k, v in os.environ.items() if k not in drop}


def sh(args, cwd=None, timeout=600) -> str:
    """Run a command to completion; its stdout, or a failure that shows the command and its output."""
    r = subprocess.run([str(a) for a in args], cwd=cwd, env=clean_env(), capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, f"{' '.join(map(str, args))} -> {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def build_wheel(tmp) -> zipfile.Path:
    """`pip wheel` of a copy of the source tree (symlinks kept, so accplat/_experiments stays the link)."""
    src = tmp / "src"
    shutil.copytree(REPO, src, symlinks=True, ignore=NOT_SOURCE)
    sh([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--wheel-dir", tmp / "dist", src])
    [wheel] = (tmp / "dist").glob("accplat-*.whl")
    return wheel


def test_wheel_installs_and_reproduces_fig03_from_an_empty_folder(tmp_path):
    wheel = build_wheel(tmp_path)
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        shipped = {n: z.read(n) for n in names if n.startswith("accplat/_experiments/")}
    # The package data is the repository's experiments/ (the TOMLs and the traces they fit), file for file, and
    # every module is in the wheel.
    folder = REPO / "experiments"
    assert shipped == {f"accplat/_experiments/{p.relative_to(folder).as_posix()}": p.read_bytes()
                       for p in [*folder.glob("*.toml"), *folder.glob("traces/*.csv")]}
    modules = {p.relative_to(REPO).as_posix() for p in (REPO / "accplat").rglob("*.py") if "__pycache__" not in p.parts}
    assert modules and modules <= names, sorted(modules - names)

    venv = tmp_path / "venv"
    sh([sys.executable, "-m", "venv", venv])
    sh([venv / "bin" / "python", "-m", "pip", "install", "--quiet", wheel])
    accplat = venv / "bin" / "accplat"
    work = tmp_path / "empty"
    work.mkdir()

    listing = sh([accplat, "list"], cwd=work)
    rows = {line.split()[0]: line.split()[2] for line in listing.splitlines() if line.startswith("fig")}
    assert rows == {name: "shipped" for name in PAPER}, listing
    [where] = [line.split(None, 1)[1] for line in listing.splitlines() if line.startswith("shipped:")]
    assert where.startswith(str(venv.resolve())), listing  # the installed copy, not the clone's files

    sh([accplat, "run", "fig03"], cwd=work)
    [table] = (work / "results" / "fig03").glob("*.parquet")
    sh([accplat, "plot", "fig03"], cwd=work)
    figure = work / "results" / "figures" / "fig03.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in work.iterdir()) == ["results"]

    version = sh([accplat, "--version"], cwd=work).strip()
    assert version == f"accplat {__version__} (code version {store.code_version()})"
    assert sh([venv / "bin" / "python", "-m", "accplat", "--version"], cwd=work).strip() == version

    # The same numbers as the clone: the installed run's table has the clone's hash and the clone's data.
    exp = experiments.load_experiment("fig03")
    assert table.stem == experiments.key(exp)
    reference = experiments.run(exp, tmp_path / "clone-results", record=False)
    assert store.read_meta(table)["data_sha256"] == store.read_meta(reference.path)["data_sha256"]
