"""The one switch for flexdyn's compiled loops: numba's cached ``njit``, or plain Python."""

from __future__ import annotations

import os
import sys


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
    return numba.njit(cache=True, nogil=True)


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
