"""Presentation, one module per experiment kind, outside the hashed code: restyling never invalidates a table.

A view module defines `draw(exp, table, meta, out)` (the figure, from the stored table only; `None` for a kind
whose table is the result) and `record(exp, table, meta)` (which runs a recording replays, and the map behind the
figure; `meta` is the table's metadata, {} where there is none, as for `accplat simulate --rrd`). The registry
refuses, at import, a kind without a view or a view missing a part.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from ..kinds import KINDS, RegistryError, validated

PARTS = ("draw", "record")


def _load() -> dict[str, ModuleType]:
    """Import the view of every registered kind."""
    views = {}
    for name in KINDS:
        try:
            views[name] = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{name}":
                raise
            raise RegistryError(f"kind {name!r} has no view: add accplat/views/{name}.py "
                                f"defining {', '.join(PARTS)}") from None
    return validated(views, PARTS, "view")


VIEWS: dict[str, ModuleType] = _load()
