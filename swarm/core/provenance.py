"""Which code made an output: the package's version and, in a git checkout, its commit.

Read from the package metadata and from the checkout's `.git` files (no `git` process: the
world and the agents call this with Zenoh open, and never fork)."""

from __future__ import annotations

import functools
import importlib.metadata
from pathlib import Path

PACKAGE = "uav-swarm-runtime"
_ROOT = Path(__file__).resolve().parents[2]  # the checkout, for an editable install


@functools.lru_cache(maxsize=1)
def provenance() -> dict[str, str | None]:
    """{"version": the installed package's version, "commit": the checkout's HEAD commit};
    None for what cannot be known (not installed, not a git checkout)."""
    try:
        version: str | None = importlib.metadata.version(PACKAGE)
    except importlib.metadata.PackageNotFoundError:  # run from a source tree that is not installed
        version = None
    return {"version": version, "commit": _commit(_ROOT / ".git")}


def _commit(git: Path) -> str | None:
    """HEAD's commit from a `.git` folder (or a worktree's `.git` file that points at one)."""
    try:
        if git.is_file():  # a worktree: "gitdir: PATH"
            git = Path(git.read_text().split(":", 1)[1].strip())
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref: "):
            return head  # a detached HEAD holds the commit itself
        ref = head.removeprefix("ref: ")
        common = Path((git / "commondir").read_text().strip()) if (git / "commondir").is_file() else Path(".")
        for folder in (git, git / common):
            if (folder / ref).is_file():
                return (folder / ref).read_text().strip()
            packed = folder / "packed-refs"
            if packed.is_file():
                for line in packed.read_text().splitlines():
                    if line.endswith(" " + ref):
                        return line.split(" ", 1)[0]
    except (OSError, IndexError):  # not a checkout, or one this cannot read: the commit is unknown
        return None
    return None
