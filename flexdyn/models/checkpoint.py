"""The full-order run's checkpoint (``checkpoint.npz``) and its Ctrl-C handling.

A checkpoint holds, per panel, the owned entries of u, v, a and of the unknown the Jacobian
in use was assembled at (gathered to rank 0), with the Jacobian's motion and dt, the run's
options and statistics: enough for ``--resume`` to continue bit for bit. Ctrl-C only raises
a flag, so that the run stops between whole steps of every panel and the checkpoint then
written is a consistent state.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np
from mpi4py import MPI

from flexdyn.fem import compat
from flexdyn import output
from flexdyn.errors import InputError
from flexdyn.models.driver import RunOptions
from flexdyn.input.scene import Scene

CHECKPOINT = "checkpoint.npz"
CHECKPOINT_VERSION = 1
CHECKPOINT_SECONDS = float(os.environ.get("FLEXDYN_CHECKPOINT_SECONDS", "10"))
CHECKPOINT_STEPS = 500


def _gather_owned(comm: MPI.Comm, local: np.ndarray) -> np.ndarray | None:
    parts = comm.gather(local, root=0)
    return np.concatenate(parts) if comm.rank == 0 else None


def _scatter_owned(comm: MPI.Comm, full: np.ndarray | None, n_local: int) -> np.ndarray:
    sizes = comm.gather(n_local, root=0)
    chunks = None
    if comm.rank == 0:
        if len(full) != sum(sizes):
            raise InputError(CHECKPOINT, "checkpoint does not match the panel's mesh")
        chunks = np.split(full, np.cumsum(sizes)[:-1])
    return comm.scatter(chunks, root=0)


def _options_dict(opts: RunOptions) -> dict:
    d = asdict(opts)
    d["out"] = str(opts.out) if opts.out is not None else None
    return d


def _panel_meta(st) -> dict:
    meta = {"jac_motion": None if st.jac_motion is None else st.jac_motion.tolist(),
            "jac_dt": st.jac_dt, "n_dofs": st.model.n_dofs}
    control = getattr(st, "control_state", None)
    if control is not None:
        meta["control"] = control()
    return meta


def write_checkpoint(path: Path, comm: MPI.Comm, scene: Scene, opts: RunOptions, step: int,
                     t: float, dt: float, steppers: dict, stats: dict,
                     carriers: list = ()) -> None:
    """All ranks: gather owned u, v, a (and the Jacobian's defining state) to rank 0, which
    writes ``checkpoint.npz`` through a temporary file and a rename. ``carriers``
    (``full_carrier.CarrierStepper``): each dynamic frame's state and the Schur
    complement its panels' steps use, under ``carriers`` and ``PANEL/carrier_*``."""
    arrays = {}
    meta = {"version": CHECKPOINT_VERSION, "scene": scene.name, "step": step, "t": t, "dt": dt,
            "ranks": comm.size, "options": _options_dict(opts), "panels": {}, "stats": stats}
    owned = {name: st.owned_state() for name, st in steppers.items()}
    if carriers:
        meta["carriers"] = {}
        for c in carriers:
            meta["carriers"][c.frame], extra = c.checkpoint_state()
            for name, values in extra.items():
                owned[name].update(values)
    for name, st in steppers.items():
        for key, local in owned[name].items():
            full = _gather_owned(comm, local)
            if comm.rank == 0:
                arrays[f"{name}/{key}"] = full
        meta["panels"][name] = _panel_meta(st)
    if comm.rank == 0:
        arrays["meta"] = np.array(json.dumps(meta))
        output.atomic_write(path, lambda fh: np.savez(fh, **arrays), binary=True)
    comm.Barrier()


def read_checkpoint_meta(path: Path, comm: MPI.Comm) -> dict:
    """Rank 0 reads the checkpoint's metadata; every rank gets it."""
    meta, error = None, ""
    if comm.rank == 0:
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
        except (OSError, ValueError, KeyError) as exc:
            error = f"cannot read checkpoint ({exc})"
    meta, error = comm.bcast((meta, error), root=0)
    if error:
        raise InputError(str(path), error)
    if meta.get("version") != CHECKPOINT_VERSION:
        raise InputError(str(path), f"checkpoint version {meta.get('version')} is not "
                         f"{CHECKPOINT_VERSION}")
    return meta


def load_checkpoint_state(path: Path, comm: MPI.Comm, meta: dict, steppers: dict,
                          carriers: list = ()) -> None:
    """Every rank: its owned part of each panel's state, and the Jacobian re-made; each
    dynamic frame's state (``carriers``, as :func:`write_checkpoint` wrote them)."""
    if meta["ranks"] != comm.size:
        raise InputError(str(path), f"written with {meta['ranks']} MPI processes; resume with "
                         f"the same number (mpirun -n {meta['ranks']})")
    z = np.load(path, allow_pickle=False) if comm.rank == 0 else None
    try:
        for c in carriers:
            info = meta.get("carriers", {}).get(c.frame)
            if info is None:
                raise InputError(str(path), f"frame {c.frame}'s state is not in the checkpoint")
            c.load_checkpoint_state(info, {name: {
                key: _scatter_owned(comm, z[f"{name}/{key}"] if z is not None else None,
                                    compat.owned_size(st.model.V)) for key in c.schur_keys(info)}
                for name, st in c.steppers.items()})
        for name, st in steppers.items():
            info = meta["panels"].get(name)
            if info is None or info["n_dofs"] != st.model.n_dofs:
                raise InputError(str(path), f"panel {name} differs from the checkpoint's")
            n = compat.owned_size(st.model.V)
            state = {key: _scatter_owned(comm, z[f"{name}/{key}"] if z is not None else None, n)
                     for key in ("u", "v", "a", "jac_u")}
            st.load_owned_state(state, info["jac_motion"], info["jac_dt"])
            if "control" in info and hasattr(st, "load_control_state"):
                st.load_control_state(info["control"])
    finally:
        if z is not None:
            z.close()


def resume_options(scene: Scene, opts: RunOptions, resume: Path, comm: MPI.Comm):
    """The options a checkpointed run was started with (display options from ``opts``),
    its metadata and the checkpoint's path; InputError if there is none or it is another
    scene's."""
    path = Path(resume) / CHECKPOINT
    if not comm.bcast(path.exists() if comm.rank == 0 else None, root=0):
        raise InputError(str(resume), f"no {CHECKPOINT} to resume from")
    meta = read_checkpoint_meta(path, comm)
    if meta["scene"] != scene.name:
        raise InputError(str(path), f"checkpoint is of scene {meta['scene']!r}, not "
                         f"{scene.name!r}")
    known = {f.name for f in fields(RunOptions)}
    saved = {k: v for k, v in meta["options"].items() if k in known}
    new = replace(RunOptions(**saved), model=meta["options"].get("model", opts.model),
                  out=Path(resume), quiet=opts.quiet, plots=opts.plots, resume=True)
    return new, meta, path


def trim_xdmf(path: Path, t_last: float) -> None:
    """Drop the time steps after ``t_last`` from an XDMF file (rank 0; resume)."""
    import xml.etree.ElementTree as ET

    if not path.exists():
        return
    try:
        tree = ET.parse(path)
    except ET.ParseError:
        return
    for series in tree.getroot().iter("Grid"):
        if series.get("GridType") != "Collection":
            continue
        for grid in list(series):
            time_el = grid.find("Time")
            if time_el is not None and float(time_el.get("Value")) > t_last * (1 + 1e-12):
                series.remove(grid)
    with output.atomic_path(path) as tmp:
        tree.write(tmp, xml_declaration=True, encoding="utf-8")


class InterruptFlag:
    """While active (``with``), SIGINT sets a flag instead of raising mid-step (main thread
    only); :meth:`requested` tells every rank whether any rank was interrupted."""

    def __init__(self, comm: MPI.Comm):
        self.comm, self.flag, self.previous = comm, False, None

    def __enter__(self) -> "InterruptFlag":
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame) -> None:
        self.flag = True

    def __exit__(self, *exc) -> None:
        import signal

        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
            self.previous = None

    def requested(self) -> bool:
        """Whether any rank was interrupted (all ranks agree, so all stop at the same step)."""
        if self.comm.size == 1:
            return self.flag
        return bool(self.comm.allreduce(int(self.flag), op=MPI.MAX))
