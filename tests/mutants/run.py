"""Mutation testing with a curated list (tests/mutants/mutants.toml): apply one mutant at a time to a scratch
copy of the tree, run the tests named for it, and print which mutants the tests catch.

    python tests/mutants/run.py [--only NAME ...] [--list] [--keep]

Never edits the real tree: the scratch copy (the files git tracks plus untracked ones it does not ignore) lives in
a temporary folder, and every mutant runs with its own fresh NUMBA_CACHE_DIR, so no compiled kernel of another
mutant (or of the real code) is reused. The tests run with the scratch copy first on PYTHONPATH, so they import
the mutated package, not the editable install. Tables that the claim tests build are kept between mutants
(ACCPLAT_TEST_RESULTS): a table is reused only where its hash, which covers the numeric modules' source, matches,
so a mutant of a numeric module recomputes what it changes.

Before any mutant, every mutant's `original` must occur exactly once in its file (so the list stays in step with
the code) and the selected tests must pass on the unmutated copy. Exit status: 0 when every mutant is caught;
1 when one survives; 2 when the list is out of step with the code or the unmutated tests fail.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
LIST = Path(__file__).with_name("mutants.toml")
FIELDS = {"name", "file", "original", "replacement", "tests", "description"}
TIMEOUT_S = 300  # one mutant's test run (a mutant may set timeout_s); a run past it counts as caught, "timeout"


def load(path: Path = LIST) -> list[dict]:
    """The mutants, each checked for its fields; names unique."""
    mutants = tomllib.loads(path.read_text())["mutant"]
    seen = set()
    for m in mutants:
        missing = FIELDS - m.keys()
        extra = m.keys() - FIELDS - {"k", "timeout_s"}
        if missing or extra:
            raise SystemExit(f"{path.name}: mutant {m.get('name', '?')}: missing {sorted(missing)}, "
                             f"unknown {sorted(extra)}")
        if m["name"] in seen:
            raise SystemExit(f"{path.name}: mutant name {m['name']!r} twice")
        seen.add(m["name"])
        if isinstance(m["tests"], str):
            m["tests"] = m["tests"].split()
    return mutants


def out_of_step(mutants: list[dict], root: Path = REPO) -> list[str]:
    """One line per mutant whose original does not occur exactly once in its file (or whose file is gone)."""
    problems = []
    for m in mutants:
        path = root / m["file"]
        if not path.is_file():
            problems.append(f"{m['name']}: {m['file']} does not exist")
            continue
        n = path.read_text().count(m["original"])
        if n != 1:
            problems.append(f"{m['name']}: original found {n} times in {m['file']} (must be exactly once)")
        if m["original"] == m["replacement"]:
            problems.append(f"{m['name']}: replacement is the original")
    return problems


def scratch_copy(dest: Path) -> None:
    """The working tree's files that git knows or would add (tracked, plus untracked not ignored) into dest."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                           check=True, capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = REPO / rel
        if not (src.is_file() or src.is_symlink()):
            continue  # deleted in the working tree
        out = dest / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, out, follow_symlinks=False)


def run_tests(root: Path, tests: list[str], k: str | None, numba_cache: Path, results: Path,
              timeout_s: float = TIMEOUT_S) -> tuple[bool | None, str]:
    """pytest on the named tests in the scratch copy; (passed, its summary: the first failing test and why, or
    the last lines of its output). passed is None when the run took longer than timeout_s."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(numba_cache), ACCPLAT_TEST_RESULTS=str(results),
               PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
               PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests] + (["-k", k] if k else [])
    try:
        p = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return None, f"timed out after {timeout_s:g} s"
    lines = (p.stdout + p.stderr).strip().splitlines()
    failed = [ln for ln in lines if ln.startswith(("FAILED ", "ERROR "))]
    if p.returncode != 0 and failed:
        return False, failed[0]
    return p.returncode == 0, "\n".join(lines[-15:])


def check_import(root: Path) -> None:
    """The tests must import the scratch copy's package, not the editable install of the real tree."""
    env = dict(os.environ, PYTHONPATH=str(root))
    got = subprocess.run([sys.executable, "-c", "import accplat; print(accplat.__file__)"], cwd=root, env=env,
                         check=True, capture_output=True, text=True).stdout.strip()
    if not Path(got).resolve().is_relative_to(root.resolve()):
        raise SystemExit(f"the scratch copy's tests import {got}, not the copy in {root}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these mutants")
    ap.add_argument("--list", action="store_true", help="print the mutants and check them against the code; run none")
    ap.add_argument("--verbose", action="store_true", help="print how each mutant was caught (its first failing test)")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder (its path is printed)")
    args = ap.parse_args(argv)
    start = time.perf_counter()
    mutants = load()
    problems = out_of_step(mutants)
    if args.only:
        unknown = set(args.only) - {m["name"] for m in mutants}
        if unknown:
            raise SystemExit(f"unknown mutants: {sorted(unknown)}")
        mutants = [m for m in mutants if m["name"] in args.only]
    if args.list:
        w = max(len(m["name"]) for m in mutants)
        for m in mutants:
            print(f"{m['name']:<{w}}  {m['file']:<22} {m['description']}")
    if problems:
        print("mutants.toml is out of step with the code:", *problems, sep="\n  ", file=sys.stderr)
        return 2
    if args.list:
        return 0

    tmp = Path(tempfile.mkdtemp(prefix="accplat-mutants-"))
    root, results = tmp / "tree", tmp / "results"
    try:
        scratch_copy(root)
        check_import(root)
        # the unmutated copy must pass every selected test, or a "caught" means nothing
        selections = {(tuple(m["tests"]), m.get("k")) for m in mutants}
        every_file = sorted({t for tests, _ in selections for t in tests})
        t0 = time.perf_counter()
        ok, tail = run_tests(root, every_file, None, tmp / "numba-baseline", results, 4 * TIMEOUT_S)
        print(f"baseline (no mutant): {' '.join(every_file)}: {'pass' if ok else 'FAIL'} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
        if not ok:
            print(tail, file=sys.stderr)
            return 2
        rows = []
        for i, m in enumerate(mutants):
            path = root / m["file"]
            original = path.read_text()
            path.write_text(original.replace(m["original"], m["replacement"], 1))
            t0 = time.perf_counter()
            try:
                passed, tail = run_tests(root, m["tests"], m.get("k"), tmp / f"numba-{i}", results,
                                         m.get("timeout_s", TIMEOUT_S))
            finally:
                path.write_text(original)
            status = "survived" if passed else "caught" if passed is False else "timeout"
            rows.append((m, status, time.perf_counter() - t0))
            print(f"  [{i + 1}/{len(mutants)}] {m['name']}: {status} ({rows[-1][2]:.0f} s)", flush=True)
            if args.verbose or passed:
                print("      " + tail.replace("\n", "\n      ")[:2000], flush=True)
    finally:
        if args.keep:
            print(f"scratch kept: {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)

    w = max(len(m["name"]) for m, _, _ in rows)
    print()
    print(f"| {'mutant':<{w}} | file | result | s | what it does |")
    print(f"|{'-' * (w + 2)}|---|---|---|---|")
    for m, status, secs in rows:
        desc = m["description"].replace("|", "\\|")  # a Markdown table
        print(f"| {m['name']:<{w}} | {m['file']} | {status} | {secs:.0f} | {desc} |")
    caught = sum(status != "survived" for _, status, _ in rows)  # a timeout: the tests did not pass
    print(f"\nrun time: {time.perf_counter() - start:.0f} s")
    survived = [m["name"] for m, status, _ in rows if status == "survived"]
    if survived:
        print(f"survived: {', '.join(survived)}")
    print(f"caught: {caught} of {len(rows)}")
    return 0 if caught == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
