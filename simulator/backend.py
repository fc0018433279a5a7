"""Dr.Jit / Mitsuba back-end selection.

Dr.Jit's LLVM back-end (the ``llvm_ad_*`` variants) compiles kernels with the system's libLLVM.
Debian's default libLLVM 15 aborts the whole process on ``dr.maximum``, ``dr.clip``, ``safe_sqrt`` and
inside Mitsuba's dielectric BSDF (``LLVM ERROR: Cannot select: fmaximum``); libLLVM 19 works.  The abort
cannot be caught, so this module checks the library *before* Dr.Jit is imported and raises an error that
names the fix.  ``scripts/setup.sh`` installs Debian's ``libllvm19`` and exports ``DRJIT_LIBLLVM_PATH``.

Nothing here runs at import time of :mod:`simulator`; the check happens on the first call of
:func:`drjit_llvm` (or :func:`mitsuba_variant`).
"""
from __future__ import annotations

import glob
import os
import re

__all__ = ["LLVMBackendError", "find_libllvm", "drjit_llvm", "mitsuba_variant"]

MIN_LLVM_MAJOR = 16
_SEARCH = (
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.*",
    "/usr/lib/aarch64-linux-gnu/libLLVM.so.*",
    "/usr/lib/x86_64-linux-gnu/libLLVM-*.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM-*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
)
_FIX = (
    "Install a newer libLLVM and point Dr.Jit at it, e.g. (Debian, as root):\n"
    "    apt-get update && apt-get install -y libllvm19\n"
    "    export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1\n"
    "or simply run `. scripts/setup.sh`, which does both."
)


class LLVMBackendError(RuntimeError):
    """Raised when no libLLVM usable by Dr.Jit's LLVM back-end is available."""


def _major(path: str) -> int | None:
    m = re.search(r"libLLVM(?:-|\.so\.)(\d+)", os.path.basename(path))
    return int(m.group(1)) if m else None


def find_libllvm() -> str | None:
    """Return the path of the newest libLLVM (major >= 16) found on the system, or ``None``."""
    best: tuple[int, str] | None = None
    for pattern in _SEARCH:
        for path in glob.glob(pattern):
            major = _major(path)
            if major is not None and major >= MIN_LLVM_MAJOR and (best is None or major > best[0]):
                best = (major, path)
    return best[1] if best else None


def _configure_libllvm() -> str:
    path = os.environ.get("DRJIT_LIBLLVM_PATH")
    if path:
        if not os.path.exists(path):
            raise LLVMBackendError(f"DRJIT_LIBLLVM_PATH={path!r} does not exist.\n{_FIX}")
        major = _major(path)
        if major is not None and major < MIN_LLVM_MAJOR:
            raise LLVMBackendError(
                f"DRJIT_LIBLLVM_PATH={path!r} is libLLVM {major}; Dr.Jit needs libLLVM >= "
                f"{MIN_LLVM_MAJOR} here (15 aborts with 'Cannot select: fmaximum').\n{_FIX}"
            )
        return path
    path = find_libllvm()
    if path is None:
        raise LLVMBackendError(
            f"No libLLVM >= {MIN_LLVM_MAJOR} found and DRJIT_LIBLLVM_PATH is unset; Dr.Jit's LLVM "
            f"back-end would use the system default (Debian's libLLVM 15 aborts).\n{_FIX}"
        )
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


_checked: str | None = None


def drjit_llvm():
    """Return the ``drjit.llvm.ad`` module after making sure a working libLLVM is configured.

    Raises
    ------
    LLVMBackendError
        If no libLLVM >= 16 can be found (the message names the install command).
    """
    global _checked
    if _checked is None:
        # Dr.Jit reads DRJIT_LIBLLVM_PATH lazily, on the first use of the LLVM back-end, so setting it
        # here is in time even when drjit itself was already imported.
        _checked = _configure_libllvm()
    import drjit.llvm.ad as llvm_ad

    if not __import__("drjit").has_backend(__import__("drjit").JitBackend.LLVM):
        raise LLVMBackendError(f"Dr.Jit could not initialise its LLVM back-end with {_checked}.\n{_FIX}")
    return llvm_ad


def mitsuba_variant(variant: str = "llvm_ad_mono_polarized"):
    """Set and return Mitsuba with ``variant``; LLVM variants get the libLLVM check first.

    Mitsuba's variant is process-global; callers set it here, at call time, never at import time.
    The PyPI wheels ship single-precision variants only (``scalar_*``, ``llvm_ad_*``): geometry that
    needs float64 takes Mitsuba's intersections and redoes the vector maths in float64 numpy.
    """
    if variant.startswith("llvm"):
        drjit_llvm()
    import mitsuba as mi

    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi
