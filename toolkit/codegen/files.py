"""Files of the code generator: hashes, JSON stamps and the check that a directory holds a complete
set, shared by generate, build and the cache.  Writing is toolkit.io's: a regenerated directory is
staged beside its destination and swapped in whole, a stamp file through a rename."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

__all__ = ["files_intact", "read_json", "sha"]


def sha(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_json(path: Path) -> dict | None:
    """The JSON object in path, or None when it is missing or not JSON."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def files_intact(out_dir: Path, stamp: dict) -> bool:
    """Every file the stamp lists is there with the hash it records."""
    try:
        return all(sha(out_dir / name) == digest for name, digest in stamp["files"].items())
    except (OSError, KeyError):
        return False
