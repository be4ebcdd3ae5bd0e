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


def test_the_kernel_refuses_parameter_columns_it_was_not_compiled_for():
    """numba's cache watches kernel.py only: a params.py edit that reorders the columns must not be run silently."""
    code = ("import accplat.params as p\n"
            "p.KERNEL_COLUMNS = p.KERNEL_COLUMNS[::-1]\n"
            "import accplat.kernel\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode != 0 and "update COMPILED_COLUMNS in kernel.py" in r.stderr.strip().splitlines()[-1]
