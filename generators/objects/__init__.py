"""The six procedural objects of the Dynamic Primitive Dataset, by name."""
from __future__ import annotations

import difflib
import importlib

from ..asset import Asset

from dynprim_bench.names import OBJECTS  # noqa: F401  (one place for every layer)


class UnknownObjectError(ValueError):
    pass


def build_asset(name: str) -> Asset:
    """Build the named procedural asset, normalised to unit size."""
    if name not in OBJECTS:
        close = difflib.get_close_matches(name, OBJECTS, n=2)
        hint = f" (did you mean {' or '.join(close)}?)" if close else ""
        raise UnknownObjectError(f"unknown object {name!r}{hint}; known: {', '.join(OBJECTS)}")
    return importlib.import_module(f"{__name__}.{name}").build().normalized()
