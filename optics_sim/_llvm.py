"""Find a libLLVM that Dr.Jit's LLVM backend can use, before drjit is imported.

Debian's libLLVM 15 miscompiles Dr.Jit kernels ("Cannot select ... fminimum") and
libLLVM 14 does not start at all, so those are skipped; 16 and newer work.
"""

from __future__ import annotations

import glob
import os
import re

_BROKEN_MAJORS = (14, 15)
_MIN_MAJOR = 16
_SEARCH = (
    "/usr/lib/x86_64-linux-gnu/libLLVM-*.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM-*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
    "/usr/local/opt/llvm/lib/libLLVM.dylib",
)

INSTALL_HINT = (
    "Dr.Jit's LLVM backend needs libLLVM >= 16 (14 and 15 are known to fail). "
    "Install it with `apt-get install libllvm19` (Debian/Ubuntu) or `brew install llvm` "
    "(macOS), or point DRJIT_LIBLLVM_PATH at a libLLVM shared library."
)


def _major(path: str) -> int | None:
    match = re.search(r"(?:LLVM-|llvm-)(\d+)", path)
    return int(match.group(1)) if match else None


def find_libllvm() -> str | None:
    """Return the newest usable libLLVM on this machine, or None.

    Returns
    -------
    str or None
        Path of a libLLVM shared library with major version >= 16.
    """
    found = []
    for pattern in _SEARCH:
        for path in glob.glob(pattern):
            major = _major(path)
            if major is None and path.endswith(".dylib"):
                major = _MIN_MAJOR
            if major is not None and major >= _MIN_MAJOR and os.path.isfile(path):
                found.append((major, len(path), path))
    if not found:
        return None
    found.sort(key=lambda item: (-item[0], item[1]))
    return found[0][2]


def configure_libllvm() -> str | None:
    """Set ``DRJIT_LIBLLVM_PATH`` to a usable libLLVM unless the user already set it."""
    current = os.environ.get("DRJIT_LIBLLVM_PATH")
    if current:
        return current
    path = find_libllvm()
    if path is not None:
        os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


def require_libllvm() -> str:
    """Return the configured libLLVM path or raise with what to install."""
    path = configure_libllvm()
    if path is None or not os.path.exists(path):
        raise RuntimeError(f"No usable libLLVM found (DRJIT_LIBLLVM_PATH={path!r}). {INSTALL_HINT}")
    major = _major(path)
    if major in _BROKEN_MAJORS:
        raise RuntimeError(f"DRJIT_LIBLLVM_PATH={path!r} is libLLVM {major}. {INSTALL_HINT}")
    return path
