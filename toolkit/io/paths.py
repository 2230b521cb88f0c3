"""Where the toolkit keeps what it computes once per machine: compiled controllers
(toolkit.codegen.library) and the measured speed of this machine (toolkit.model.budget)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["default_cache_dir"]


def default_cache_dir() -> Path:
    """$FORMATION_CACHE, else ~/.cache/formation-toolkit.

    Returns
    -------
    pathlib.Path
        The cache directory (not created here).
    """
    env = os.environ.get("FORMATION_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "formation-toolkit"
