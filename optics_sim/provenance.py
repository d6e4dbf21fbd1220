"""What a result was computed with: the toolkit's own code and the packages it depends on.

The package's version stays 0.1.0 between commits, and a saved configuration leaves the
defaults of unset settings to the code (``render.spp``, a method's options): every run's
``metrics.json`` and every study row records these, so a result is told apart from one of
other code.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import platform
from importlib import metadata
from pathlib import Path

VERSION_PACKAGES = ("cosup-toolkit", "numpy", "scipy", "scikit-image", "torch", "mitsuba", "drjit", "pyarrow")


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the toolkit's own source files (``physics``, ``scenes``,
    ``reconstruct``, ``optics_sim``)."""
    import optics_sim
    import physics
    import reconstruct
    import scenes

    digest = hashlib.sha256()
    for package in (physics, scenes, reconstruct, optics_sim):
        root = Path(package.__file__).parent
        for path in sorted(root.rglob("*.py")):
            digest.update(f"{package.__name__}/{path.relative_to(root).as_posix()}\0".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def software_versions() -> dict[str, str]:
    """Versions of Python, the packages a result depends on and the toolkit's own code
    (``code``: :func:`code_fingerprint`; ``git``: :func:`git_commit`, in a checkout), by name
    (read once per process)."""
    return dict(_versions())


@functools.cache
def _versions() -> tuple[tuple[str, str], ...]:
    out = {"python": platform.python_version(), "code": code_fingerprint()}
    commit = git_commit()
    if commit:
        out["git"] = commit
    for name in VERSION_PACKAGES:
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[name] = metadata.version(name)
    return tuple(out.items())


def git_commit() -> str | None:
    """The commit of the git checkout the toolkit runs from, ``+dirty`` with uncommitted changes
    to its files; None for an installed copy (or without git): ``code`` then tells the code apart."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        if head.returncode != 0 or not (root / ".git").exists():
            return None
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+dirty" if status.stdout.strip() else "")
