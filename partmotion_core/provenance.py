"""What produced a measurement: the code's git commit and the checkpoint's content hash, saved
beside every evaluation so a docs' table can name them."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def code_version() -> str:
    """The short commit of the source tree, '+modified' where tracked files differ from it;
    'unknown' outside a git checkout (an installed wheel)."""
    try:
        git = ["git", "-C", str(ROOT)]
        commit = subprocess.run(
            [*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        )
        dirty = subprocess.run(
            [*git, "diff", "--quiet", "HEAD", "--", "partmotion_core"], capture_output=True
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit.stdout.strip() + ("+modified" if dirty.returncode else "")


def checkpoint_id(path: Path) -> str:
    """A checkpoint's file name and the first 12 hex digits of its SHA-256."""
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
    return f"{Path(path).name} ({digest})"
