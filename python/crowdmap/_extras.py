"""Optional dependencies: a missing one is a user error naming the extra that installs it."""

from __future__ import annotations

import importlib
from types import ModuleType

from crowdmap.errors import InputError


def require(module: str, extra: str) -> ModuleType:
    """Import `module`, or raise an InputError saying which crowdmap extra installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        top = module.split(".")[0]
        raise InputError(
            f"{top} is not installed; install it with: pip install 'crowdmap[{extra}]'"
        ) from None
