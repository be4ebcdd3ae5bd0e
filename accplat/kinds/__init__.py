"""The experiment kinds, one module each: everything numeric about a kind, all of it part of the cache key.

A kind module defines its `Sweep` (the frozen dataclass of its [sweep] table), `check(exp)` (the checks across
fields that one field's range cannot say), `corners(exp)` (the model values at the corners of everything the
sweep reaches, which config validates like any model), `planned_runs(exp)` (an upper estimate of kernel runs,
for the work limit) and `run(exp, progress)` (the table and its info); optionally `given(sweep, raw)`, the sweep
completed from what the raw config states beyond it (calibration: which limits [model] gives, never raised by a
fit), which config.resolve calls. Its drawing and recording live in
`accplat.views`, outside the hashed code. The numba kernel (accplat.simulate, accplat.executors) is imported inside
the functions that run it, so resolving a config (`list`, `status`, `--help`) never loads numba. The registry
below finds every module of this package (but `common`), so adding a kind is adding its module; it refuses, at
import, a kind missing a part.
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

PARTS = ("Sweep", "check", "corners", "planned_runs", "run")
NAMES = tuple(sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name != "common"))


class RegistryError(ImportError):
    """A kind (or its view) is missing a part. Its message is one line."""


def validated(modules: dict[str, ModuleType], parts: tuple[str, ...], what: str) -> dict[str, ModuleType]:
    """The modules, each checked to define every one of `parts`; else RegistryError naming what is missing."""
    for name, module in modules.items():
        missing = [p for p in parts if not hasattr(module, p)]
        if missing:
            raise RegistryError(f"{what} {name!r} ({module.__name__}) is missing {', '.join(missing)}; "
                                f"every {what} defines {', '.join(parts)}")
    return modules


KINDS: dict[str, ModuleType] = validated({n: importlib.import_module(f"{__name__}.{n}") for n in NAMES}, PARTS, "kind")
