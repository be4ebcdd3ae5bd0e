import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # for `import naive`

REPO = Path(__file__).resolve().parent.parent

# The experiments on measured data (sweep.trace = "data:...") read the data directory: where ACCPLAT_DATA is unset,
# the tests use the one tests/realdata.py finds (the shared copy beside the project), so that they and the datasets'
# own tests agree on whether the data are here; without it those experiments skip, saying how to get the data.
if not os.environ.get("ACCPLAT_DATA"):
    import realdata

    if realdata.root().is_dir():
        os.environ["ACCPLAT_DATA"] = str(realdata.root())


@pytest.fixture
def results_dir(tmp_path):
    return tmp_path / "results"


@pytest.fixture(scope="session")
def shipped_results(tmp_path_factory):
    """The one results folder of a session's runs of shipped experiments (tests/smoke, the doctored claims, the
    adaptive maps' full grids): `experiments.run` finds a table an earlier test stored there and runs nothing,
    so each shipped experiment is computed once per session. ACCPLAT_TEST_RESULTS names a folder to keep between
    sessions (`make mutants` sets it); a stored table is reused only where its hash, which covers the numeric
    modules' source, still matches."""
    keep = os.environ.get("ACCPLAT_TEST_RESULTS")
    return Path(keep) if keep else tmp_path_factory.mktemp("shipped-results")


@pytest.fixture(scope="session")
def stored(shipped_results):
    """stored(name): the (table, meta) of a shipped experiment, run once per session through the package's API
    into `shipped_results`; a fresh copy each call, so that a test doctors its own."""
    from accplat import config, experiments, store

    cache = {}

    def get(name):
        if name not in cache:
            try:
                exp = experiments.load_experiment(name)
            except config.NeedsData as e:
                pytest.skip(f"{name}: {e}")
            res = experiments.run(exp, shipped_results)
            cache[name] = store.read_table(res.path)
        t, meta = cache[name]
        return t.copy(), dict(meta)

    return get


# Left out of `make test-fast` as a whole (pytest -m "not slow"): the full figures, and the files that build a
# wheel, start the viewer or a browser, or run SUMO. Single slow tests elsewhere carry @pytest.mark.slow.
SLOW_PATHS = ("smoke/", "test_wheel.py", "test_viewer.py", "test_sumo.py")


# `make test` runs the suite on two pytest-xdist workers (--dist loadgroup): each file's tests stay on one
# worker, so a module fixture (one viewer, one wheel) is set up once, and every test that reads a shipped
# experiment's table (the `shipped_results` fixture) is on the same worker, so each experiment is computed once.
SHIPPED_GROUP = "shipped-experiments"


def pytest_collection_modifyitems(config, items):
    tests = Path(__file__).parent
    for item in items:
        where = Path(str(item.fspath)).resolve().relative_to(tests).as_posix()
        if any(where == p or where.startswith(p) for p in SLOW_PATHS):
            item.add_marker(pytest.mark.slow)
        shipped = "shipped_results" in getattr(item, "fixturenames", ())
        item.add_marker(pytest.mark.xdist_group(SHIPPED_GROUP if shipped else where))
