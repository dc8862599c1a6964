"""The one switch for flexdyn's compiled loops: numba's cached ``njit``, or plain Python."""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

_KEEP = 3     # source versions whose compiled kernels are kept (checkouts, branches)


def numba_jit():
    """numba's cached ``njit`` (numba ships with Debian's DOLFINx, through basix), or None.

    ``FLEXDYN_NO_NUMBA=1`` disables it (one switch for every compiled loop of flexdyn).
    numba's coloured error messages are switched off: through colorama they write an ANSI
    reset to stdout at exit, after (or, from another MPI rank, into) ``--json`` output."""
    if os.environ.get("FLEXDYN_NO_NUMBA"):
        return None
    os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")
    try:
        import numba
    except ImportError:
        return None
    _cache_by_source(numba)
    return numba.njit(cache=True, nogil=True)


def _cache_by_source(numba) -> None:
    """numba's cache in a directory of flexdyn's source (under ``$XDG_CACHE_HOME`` or
    ``~/.cache``, ``flexdyn/numba/<digest>``), unless ``NUMBA_CACHE_DIR`` is set. numba checks
    only a kernel's own file, while a compiled kernel holds the code of every kernel it
    calls: after an edit or an update of another module it would run the old code. Keyed by
    every source file of the package, a change anywhere compiles anew; the latest few
    versions are kept."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha1()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "flexdyn" / "numba"
    here = base / digest.hexdigest()[:16]
    try:
        here.mkdir(parents=True, exist_ok=True)
        os.utime(here)
        for old in sorted(base.iterdir(), key=lambda p: p.stat().st_mtime)[:-_KEEP]:
            shutil.rmtree(old, ignore_errors=True)
    except OSError:              # no writable cache: numba's own place, beside the sources
        return
    numba.config.CACHE_DIR = str(here)


JIT = numba_jit()
kernel = JIT if JIT is not None else (lambda f: f)   # compiled loops, used only with numba


def fast_kernel(f):
    """A compiled arithmetic kernel with fast-math, which lets LLVM vectorize a sum (5-10x
    for a dot product); only kernels without NaN checks may have it."""
    if JIT is None:
        return f
    import numba

    return numba.njit(cache=True, nogil=True, fastmath=True)(f)


def python_fallback() -> None:
    """Replace every compiled kernel of flexdyn by its Python function (a broken numba only
    costs speed): in every loaded flexdyn module, each numba dispatcher becomes its
    ``py_func``, so that kernels calling kernels call Python too."""
    for name, module in list(sys.modules.items()):
        if not name.startswith("flexdyn") or module is None:
            continue
        for attr, value in list(vars(module).items()):
            if hasattr(value, "py_func") and hasattr(value, "signatures"):
                setattr(module, attr, value.py_func)


def float_kernel(f):
    """A compiled kernel whose float arithmetic follows numpy's (a division by zero gives
    inf or NaN instead of raising): for evaluating the user's expressions, whose non-finite
    values the callers check."""
    if JIT is None:
        return f
    import numba

    return numba.njit(cache=True, nogil=True, error_model="numpy")(f)
