"""Objects named by import paths, as the zoo YAMLs name code ("package.module.name")."""

from __future__ import annotations

import importlib
from typing import Any


def import_object(path: str, what: str) -> Any:
    """The object that ``path`` (``"package.module.name"`` or ``"package.module:name"``) names.

    :param what: How the error message names the setting that gave ``path``, e.g. ``"symmetry_augmentation"``.
    :raises ValueError: naming ``what`` and ``path``, if nothing importable has that path.
    """
    module, _, name = str(path).replace(":", ".").rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError) as error:
        raise ValueError(f"{what} {path!r} names nothing importable: {error}") from error
