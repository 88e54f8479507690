"""Shared helpers for the planning tests."""

from __future__ import annotations

import importlib
from types import ModuleType

from support import skip_or_fail


def require_module(name: str) -> ModuleType:
    """Import a module the project installs for its tests; fail under CI, skip elsewhere."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        message = (
            f"{name} is not importable ({exc}); install the test extra: pip install -e '.[test]'"
        )
        skip_or_fail(message)
