import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # for `import naive`

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def results_dir(tmp_path):
    return tmp_path / "results"


# Left out of `make test-fast` as a whole (pytest -m "not slow"): the full figures, and the files that build a
# wheel, start the viewer or a browser, or run SUMO. Single slow tests elsewhere carry @pytest.mark.slow.
SLOW_PATHS = ("smoke/", "test_wheel.py", "test_viewer.py", "test_sumo.py")


def pytest_collection_modifyitems(config, items):
    tests = Path(__file__).parent
    for item in items:
        where = Path(str(item.fspath)).resolve().relative_to(tests).as_posix()
        if any(where == p or where.startswith(p) for p in SLOW_PATHS):
            item.add_marker(pytest.mark.slow)
