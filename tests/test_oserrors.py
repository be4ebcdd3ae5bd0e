"""Operating-system failures at every write give one line naming the path and the reason, a non-zero exit, no
traceback, nothing partial under a final name and no temp file; outputs follow the umask; a failed
`reproduce --force` keeps the last good results.

The full disk is made portably: the child process runs under RLIMIT_FSIZE with SIGXFSZ ignored, so a write
past the limit fails with EFBIG ("File too large") exactly where ENOSPC would on a full disk. Each limit is
chosen from the sizes the same outputs have when written without one, so exactly the output under test fails.
"""

import json
import os
import resource
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from accplat import store

ACCPLAT = str(Path(sys.executable).with_name("accplat"))
EFBIG = os.strerror(27)  # "File too large"

QUICK = """title = "quick"
caption = "a small boundary sweep"
kind = "collision_boundary"
[model]
vehicles = 3
[leader]
profile = "brake-to-stop"
v0 = 32.0
[numerics]
duration = 60.0
[sweep]
column_start = 0.2
column_stop = 4.0
column_num = 4
row_min = 0.0
row_max = 2.0
scan_step = 0.1
resolution = 0.005
"""

ONE = """title = "one"
caption = "one platoon: a table and a recording, no figure"
kind = "single"
[model]
vehicles = 3
[numerics]
duration = 20.0
"""


def limited(limit: int | None = None, umask: int | None = None):
    """A preexec_fn: cap the size of any file the child writes at `limit` bytes (SIGXFSZ ignored, so the
    write fails with EFBIG instead of killing it) and/or set its umask."""
    def setup():
        if limit is not None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        if umask is not None:
            os.umask(umask)
    return setup


def accplat(exps: Path, results: Path, *args, limit=None, umask=None, argv0=(ACCPLAT,), extra_env=None,
            timeout=600):
    """Run the CLI in a child process; return (exit code, stdout, stderr)."""
    env = dict(os.environ, ACCPLAT_EXPERIMENTS=str(exps), **(extra_env or {}))
    p = subprocess.run([*argv0, "--results-dir", str(results), *args], env=env, capture_output=True, text=True,
                       timeout=timeout, preexec_fn=limited(limit, umask))
    return p.returncode, p.stdout, p.stderr


def one_line_error(err: str, path: Path, reason: str = EFBIG) -> None:
    """stderr is one line, `error: <path>...: <reason>`, and no traceback."""
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and str(path) in lines[0] and lines[0].endswith(reason), err


def temps(root: Path) -> list[Path]:
    return [p for p in root.rglob(f"*{store.TMP_SUFFIX}")]


@pytest.fixture(scope="module")
def exps(tmp_path_factory):
    d = tmp_path_factory.mktemp("experiments")
    (d / "quick.toml").write_text(QUICK)
    return d


@pytest.fixture(scope="module")
def good(exps, tmp_path_factory):
    """The outputs written without a limit: their paths (for their sizes) after `reproduce`."""
    results = tmp_path_factory.mktemp("good") / "results"
    rc, out, err = accplat(exps, results, "reproduce")
    assert rc == 0, err
    [table] = sorted((results / "quick").glob("*.parquet"))
    return dict(results=results, table=table, recording=table.with_suffix(".rrd"),
                figure=results / "figures" / "quick.png", manifest=results / "manifest.json")


def files(folder: Path) -> list[Path]:
    """The files in `folder` but its stamps (store.STAMPS: what is known of the files beside them)."""
    return [p for p in folder.iterdir() if p.name != store.STAMPS]


def size(path: Path) -> int:
    return path.stat().st_size


def test_table_write_past_the_limit(exps, good, tmp_path):
    results = tmp_path / "results"
    rc, out, err = accplat(exps, results, "run", "quick", limit=size(good["table"]) // 2)
    assert rc == 1
    one_line_error(err, results / "quick" / good["table"].name)
    assert list((results / "quick").iterdir()) == []  # no table, no temp file


def test_recording_write_past_the_limit_keeps_the_whole_table(exps, good, tmp_path):
    assert size(good["table"]) < size(good["recording"]) // 2
    results = tmp_path / "results"
    rc, out, err = accplat(exps, results, "run", "quick", limit=size(good["recording"]) // 2)
    assert rc == 1
    one_line_error(err, results / "quick" / good["recording"].name)
    [table] = files(results / "quick")  # the table landed whole (and its stamp); no .rrd, no temp file
    assert table.name == good["table"].name and store.cached(table, table.stem)


def test_figure_write_past_the_limit(exps, good, tmp_path):
    results = tmp_path / "results"
    assert accplat(exps, results, "run", "quick")[0] == 0
    rc, out, err = accplat(exps, results, "plot", "quick", limit=size(good["figure"]) // 2)
    assert rc == 1
    one_line_error(err, results / "figures" / "quick.png")
    assert list((results / "figures").iterdir()) == []


def test_manifest_write_past_the_limit(tmp_path):
    # A kind without a figure, its table and recording already stored: `reproduce` writes only the manifest.
    exps = tmp_path / "experiments"
    exps.mkdir()
    (exps / "one.toml").write_text(ONE)
    results = tmp_path / "results"
    assert accplat(exps, results, "reproduce")[0] == 0
    manifest = results / "manifest.json"
    before = manifest.read_bytes()
    manifest.unlink()
    rc, out, err = accplat(exps, results, "reproduce", limit=len(before) // 2)
    assert rc == 1
    one_line_error(err, manifest)
    assert not manifest.exists() and temps(results) == []


def test_simulate_recording_past_the_limit(exps, tmp_path):
    results = tmp_path / "results"
    rc, out, err = accplat(exps, results, "simulate", "--duration", "60", "--rrd", "one.rrd", limit=50_000)
    assert rc == 1
    one_line_error(err, results / "one.rrd")
    assert list(results.iterdir()) == []


def test_bench_json_past_the_limit(exps, tmp_path):
    # The measurements are replaced (they take a minute); the write is bench's own, under the real CLI.
    script = textwrap.dedent("""
        import resource, signal
        from accplat import bench
        from accplat.cli import app

        def measured(quick, repeats, results_dir):
            payload = dict(kernel={}, notes=["x" * 20000])
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (10000, 10000))
            bench._write_atomic(results_dir / "bench.json", payload)
            return payload

        bench.run_bench = measured
        app(prog_name="accplat")
    """)
    results = tmp_path / "results"
    results.mkdir()
    rc, out, err = accplat(exps, results, "bench", "--quick", argv0=(sys.executable, "-c", script))
    assert rc == 1
    one_line_error(err, results / "bench.json")
    assert list(results.iterdir()) == []


def test_results_dir_under_a_file(exps, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    rc, out, err = accplat(exps, blocker / "sub", "run", "quick")
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert str(blocker) in err and "not a directory" in err
    rc, out, err = accplat(exps, blocker, "run", "quick")
    assert rc == 2 and "exists and is not a directory" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("mask", [0o022, 0o007])
def test_outputs_follow_the_umask(exps, tmp_path, mask):
    results = tmp_path / "results"
    rc, out, err = accplat(exps, results, "reproduce", umask=mask)
    assert rc == 0, err
    files = [p for p in results.rglob("*") if p.is_file()]
    kinds = {p.suffix for p in files}
    assert {".parquet", ".rrd", ".png", ".json"} <= kinds
    for p in files:
        assert p.stat().st_mode & 0o777 == 0o666 & ~mask, p
    for d in [p for p in results.rglob("*") if p.is_dir()]:
        assert d.stat().st_mode & 0o777 == 0o777 & ~mask, d


def _snapshot(results: Path) -> dict:
    """name -> bytes of every file under `results`."""
    return {str(p.relative_to(results)): p.read_bytes() for p in results.rglob("*") if p.is_file()}


def test_failed_force_reproduce_keeps_the_last_good_results(exps, good, tmp_path):
    # Copy the good results, then force a recompute whose recording write fails halfway (after the table).
    results = tmp_path / "results"
    for name, data in _snapshot(good["results"]).items():
        (results / name).parent.mkdir(parents=True, exist_ok=True)
        (results / name).write_bytes(data)
    before = _snapshot(results)
    rc, out, err = accplat(exps, results, "reproduce", "--force", limit=size(good["recording"]) // 2)
    assert rc == 1
    one_line_error(err, results / "quick" / good["recording"].name)
    after = _snapshot(results)
    assert set(after) == set(before) and temps(results) == []
    assert after["manifest.json"] == before["manifest.json"]  # not rewritten: the run failed
    assert after[f"quick/{good['recording'].name}"] == before[f"quick/{good['recording'].name}"]
    assert after["figures/quick.png"] == before["figures/quick.png"]
    table = results / "quick" / good["table"].name  # recomputed: the same data, whole
    assert store.cached(table, table.stem)
    assert store.read_meta(table)["data_sha256"] == store.read_meta(good["table"])["data_sha256"]
    manifest = json.loads(after["manifest.json"])
    assert manifest["experiments"][0]["data_sha256"] == store.read_meta(table)["data_sha256"]



def test_permission_denied_is_one_line(exps, good, tmp_path):
    # Root ignores permission bits; as root the child runs without the capabilities that let it (setpriv).
    import shutil

    prefix = []
    if os.geteuid() == 0:
        if not shutil.which("setpriv"):
            pytest.skip("running as root without setpriv: permission bits cannot be enforced")
        prefix = ["setpriv", "--bounding-set=-dac_override,-dac_read_search,-fowner"]
    results = tmp_path / "results"
    (results / "quick").mkdir(parents=True)
    (results / "quick" / good["table"].name).write_bytes(good["table"].read_bytes())
    for d in (results / "quick", results):
        d.chmod(0o555)
    try:
        rc, out, err = accplat(exps, results, "plot", "quick", argv0=(*prefix, ACCPLAT))
        assert rc == 1
        one_line_error(err, results / "figures", os.strerror(13))  # "Permission denied"
        assert "cannot create directory" in err and not (results / "figures").exists()
        results.chmod(0o755)
        (results / "figures").mkdir(mode=0o555)
        rc, out, err = accplat(exps, results, "plot", "quick", argv0=(*prefix, ACCPLAT))
        assert rc == 1
        one_line_error(err, results / "figures" / "quick.png", os.strerror(13))
        assert list((results / "figures").iterdir()) == []
    finally:
        for d in (results, results / "quick", results / "figures"):
            if d.exists():
                d.chmod(0o755)


@pytest.mark.slow  # up to 30 s where rerun's writer hangs
def test_rerun_writer_failure_names_the_os_reason(exps, tmp_path):
    # Without the reservation, rerun's own file writer hits the limit; its RuntimeError becomes the OS reason.
    # RUST_LOG=off: rerun's Rust logger would add its own lines about the failure to stderr.
    script = textwrap.dedent("""
        from accplat import errors
        from accplat.cli import app

        errors.reserve = lambda path, nbytes: None
        app(prog_name="accplat")
    """)
    results = tmp_path / "results"
    try:
        rc, out, err = accplat(exps, results, "simulate", "--duration", "60", "--rrd", "one.rrd", limit=20_000,
                               argv0=(sys.executable, "-c", script), extra_env={"RUST_LOG": "off"}, timeout=30)
    except subprocess.TimeoutExpired:
        # rerun-sdk 0.41's writer often hangs on a failed write (5 times in 6 on an idle 2-core machine, where the
        # run otherwise ends in about 4 s): the reason accplat reserves the space before rerun writes. This test
        # switches the reservation off on purpose; the timeout only bounds that hang.
        pytest.xfail("rerun's file writer hung on the write error (a rerun-sdk 0.41 problem, not accplat's)")
    assert rc == 1
    one_line_error(err, results / "one.rrd")
    assert list(results.iterdir()) == []


def test_full_disk_on_a_tiny_tmpfs(exps, good, tmp_path):
    # ENOSPC itself, where a tmpfs can be mounted (root on Linux): the table fits, the recording does not.
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    room = size(good["table"]) + size(good["recording"]) // 2
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={room}", "tmpfs", str(mnt)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        results = mnt / "results"
        rc, out, err = accplat(exps, results, "run", "quick")
        assert rc == 1
        one_line_error(err, results / "quick" / good["recording"].name, os.strerror(28))  # "No space left on device"
        [table] = files(results / "quick")
        assert store.cached(table, table.stem)
    finally:
        subprocess.run(["umount", str(mnt)], check=True)
