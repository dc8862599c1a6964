"""Run outputs that survive faults: appended history, atomic writes, writable-dir checks.

Only rank 0 writes; every function here but ``atomic_write``/``atomic_path`` (which the
caller guards) is a no-op on other ranks. mpi4py is imported only when the process was
started by an MPI launcher (``world``): a serial run that reads cached operators never
loads MPI.
"""

from __future__ import annotations

import csv
import json
import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from flexdyn.errors import InputError

# set by every MPI launcher we know (Open MPI, MPICH/Hydra, Intel MPI, PMIx, Slurm's PMI)
LAUNCHER_ENV = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMI_RANK", "PMIX_RANK", "MPI_LOCALNRANKS")


class SerialComm:
    """The communicator of a process that no MPI launcher started: one rank. Offers the
    calls the cache and output paths make (rank, size, bcast, allreduce, barrier)."""

    rank = 0
    size = 1

    def bcast(self, obj, root: int = 0):
        return obj

    def allreduce(self, obj, op=None):
        return obj

    def barrier(self) -> None:
        pass


def under_mpi_launcher() -> bool:
    """True when the environment shows an MPI launcher (identical on every rank, so all
    ranks agree), or ``FLEXDYN_MPI=1`` asks for MPI."""
    return os.environ.get("FLEXDYN_MPI") == "1" or any(k in os.environ for k in LAUNCHER_ENV)


def world():
    """``MPI.COMM_WORLD`` when MPI is or must be loaded, else a ``SerialComm`` (a serial
    run: the same answers as a one-rank COMM_WORLD, without importing mpi4py)."""
    if "mpi4py.MPI" in sys.modules or under_mpi_launcher():
        from mpi4py import MPI
        return MPI.COMM_WORLD
    return SerialComm()


def mpi_world():
    """``MPI.COMM_WORLD`` (imports mpi4py): the default communicator of finite-element work."""
    from mpi4py import MPI
    return MPI.COMM_WORLD


def is_root() -> bool:
    return world().rank == 0


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix, so writers that pick a format by the
    name still do) for a writer that takes a file name; on success it is synced to disk
    and renamed onto ``path``, on failure removed. Never a truncated ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write(path: Path, write_fn: Callable, binary: bool = False) -> None:
    """Write ``path`` by ``write_fn(fh)`` on a temporary file in the same directory, synced
    to disk and renamed (``os.replace``) onto ``path``: readers see the old file or the
    whole new one. Unguarded: the caller decides which rank writes."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb" if binary else "w") as fh:
            write_fn(fh)


_CREATED: list[Path] = []   # run directories this process made (see discard_unused_dirs)


def prepare_output_dir(path: Path) -> Path:
    """Create ``path`` and prove it writable before any work starts (else InputError)."""
    path = Path(path)
    ok, reason = True, ""
    if is_root():
        try:
            if not path.exists():
                _CREATED.append(path)
            path.mkdir(parents=True, exist_ok=True)
            probe = path / f".write-test-{os.getpid()}"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            ok, reason = False, exc.strerror or str(exc)
    ok, reason = world().bcast((ok, reason), root=0)
    if not ok:
        raise InputError(str(path), f"output directory cannot be written ({reason})")
    return path


def discard_unused_dirs() -> None:
    """Remove the run directories this process created and left empty: bad input found
    after the directory was claimed (e.g. a step count only known after the offline stage)
    still writes nothing."""
    while _CREATED:
        path = _CREATED.pop()
        try:
            path.rmdir()          # only if empty
        except OSError:
            pass


def write_json_atomic(path: Path, data: dict) -> None:
    """Write JSON through a temporary file and a rename: never a truncated file."""
    if not is_root():
        return

    def write(fh):
        json.dump(data, fh, indent=2, default=_json_default)
        fh.write("\n")

    atomic_write(path, write)


def write_text_atomic(path: Path, text: str) -> None:
    """Write a text file through a temporary file and a rename (rank 0 only)."""
    if not is_root():
        return
    atomic_write(path, lambda fh: fh.write(text))


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.bool_):
        return bool(obj)
    raise TypeError(f"not JSON serializable: {type(obj)}")


def monitor_columns(panels) -> list[str]:
    """``PANEL.MONITOR.uK`` for every monitor of every panel, in scene order."""
    return [f"{p.name}.{m}.u{k}" for p in panels for m in p.monitors for k in (1, 2, 3)]


class HistoryWriter:
    """``history.csv``: column t, then the monitor displacement components; rows are
    appended and flushed as they are computed, so a killed run keeps what it did."""

    def __init__(self, path: Path, columns: list[str], append: bool = False):
        self.path = Path(path)
        self.columns = columns
        self._fh = None
        if is_root():
            mode = "a" if append and self.path.exists() else "w"
            self._fh = open(self.path, mode, newline="")
            if mode == "w":
                self._fh.write(",".join(["t"] + columns) + "\n")
                self._fh.flush()

    def append(self, t: np.ndarray, values: np.ndarray) -> None:
        """Append rows; a non-finite value (a panel that has stopped) is an empty cell."""
        if self._fh is None or len(t) == 0:
            return
        block = np.column_stack([np.asarray(t), np.asarray(values)])
        self._fh.write("".join(",".join(f"{v:.12e}" if np.isfinite(v) else "" for v in row)
                               + "\n" for row in block))
        self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def read_history(path: Path) -> tuple[list[str], np.ndarray]:
    """Columns (without t) and the data array (rows, 1 + columns) of a history file; empty
    cells (a panel that had stopped) are NaN."""
    import warnings

    with open(path) as fh:
        header = next(csv.reader(fh))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # "empty input file": a run stopped at once
        data = np.genfromtxt(path, delimiter=",", skip_header=1, ndmin=2)
    return header[1:], data.reshape(-1, len(header))


def truncate_history(path: Path, t_last: float) -> None:
    """Drop history rows after ``t_last`` (used when resuming from a checkpoint)."""
    if not is_root() or not Path(path).exists():
        return
    lines = Path(path).read_text().splitlines(keepends=True)
    keep = [lines[0]]
    for line in lines[1:]:
        try:
            t = float(line.split(",", 1)[0])
        except ValueError:
            break
        if t > t_last * (1 + 1e-12) + 1e-300 or not line.endswith("\n"):
            break
        keep.append(line)
    atomic_write(path, lambda fh: fh.write("".join(keep)))


def peaks(columns: list[str], data: np.ndarray) -> dict:
    """Peak absolute value of each column and the time it occurs."""
    out = {}
    if data.shape[0] == 0:
        return out
    for j, name in enumerate(columns):
        col = np.abs(data[:, j + 1])
        i = int(np.nanargmax(col)) if np.isfinite(col).any() else 0
        out[name] = {"value": float(col[i]), "time": float(data[i, 0])}
    return out
