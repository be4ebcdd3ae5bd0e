import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # for `import naive`

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def results_dir(tmp_path):
    return tmp_path / "results"
