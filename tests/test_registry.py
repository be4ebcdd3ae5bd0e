"""The kind and view registries refuse an incomplete kind at import, with one clear line."""

import subprocess
import sys
import types

import pytest

from accplat import kinds, views
from accplat.kinds import KINDS, PARTS, RegistryError, validated


def test_every_kind_has_every_part_and_a_view():
    assert set(KINDS) == set(views.VIEWS)
    for module in KINDS.values():
        assert all(hasattr(module, p) for p in PARTS)


def test_a_kind_missing_a_part_is_refused_naming_it():
    fake = types.ModuleType("accplat.kinds.fake")
    fake.Sweep, fake.check, fake.corners, fake.run = object, print, print, print
    with pytest.raises(RegistryError) as e:
        validated({"fake": fake}, PARTS, "kind")
    assert "planned_runs" in str(e.value) and "\n" not in str(e.value)


def test_a_kind_without_a_view_fails_at_import(tmp_path):
    """A kind module added to the registry with no view module: importing accplat.views stops with one line."""
    code = ("import accplat.kinds as k, accplat.kinds.single as s\n"
            "k.KINDS['orphan'] = s\n"
            "import accplat.views\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode != 0
    last = r.stderr.strip().splitlines()[-1]
    assert "RegistryError" in last and "orphan" in last and "accplat/views/orphan.py" in last


def test_the_registry_finds_every_kind_module():
    """A new kind is its module: nothing else lists the kinds."""
    from pathlib import Path

    here = Path(kinds.__file__).parent
    assert {p.stem for p in here.glob("*.py")} - {"__init__", "common"} == set(KINDS)
    assert {"collision_boundary", "stability_map", "single"} <= set(KINDS)


@pytest.mark.parametrize("edited", ["laws/ovm.py", "elementary.py", "random.py"])
def test_numbas_cache_is_keyed_by_the_kernel_and_law_sources(tmp_path, edited):
    """numba's cache watches the decorated function's own file only, and the laws' commands and the elementary
    functions they call are compiled into the kernel's loops: the cache directory is named by a hash of kernel.py,
    elementary.py, random.py and every law module, so an edit of a law or of an elementary function alone is a
    fresh compile
    (here: the key of a copy of the package with one of them edited differs)."""
    import hashlib
    import shutil
    from pathlib import Path

    from accplat import kernel, laws

    here = Path(kernel.__file__).parent
    sources = [here / "kernel.py", here / "elementary.py", here / "random.py", *sorted((here / "laws").glob("*.py"))]
    assert kernel._KEY == hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()[:16]
    assert kernel._KEY in kernel._run_one._cache._cache_path
    copy = tmp_path / "accplat"
    shutil.copytree(here, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / edited).write_text((copy / edited).read_text() + "\n# edited\n")
    code = f"import sys; sys.path.insert(0, {str(tmp_path)!r}); import accplat.kernel as k; print(k._KEY)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env={"PATH": "/usr/bin:/bin", "NUMBA_CACHE_DIR": str(tmp_path / "cache")})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() != kernel._KEY and len(r.stdout.strip()) == 16
    assert len(laws.NAMES) == len(list((here / "laws").glob("*.py"))) - 1
