"""Displacement fields of a reduced run: u(X, t) = Phi(X) q(t) (FORMULATION.md section 4).

Every reduced run keeps its modal coordinates, ``modal_PANEL.npz`` (output times, q, the
eigenvalues and the operators' monitor values of the modes), so that the field can be
rebuilt later (``flexdyn render`` does it on demand, :func:`reconstruct_fields`). The
cached operators hold no mode shapes, so the modes are solved again on the same mesh with
the same count and aligned to the ones the run used: a sign per mode, a rotation within a
cluster of equal eigenvalues (a square beam's two bending directions), found from the
monitor values (``ProjectedPanel.monitor_modes``), so u at a monitor equals the monitor's
column of ``history.csv``. Each panel's field goes to ``fields_PANEL.xdmf`` (+ ``.h5``): the
mesh and u in the panel's own axes, m, one step per output time. XDMF writing is
collective: every rank calls the writers. ``python -m flexdyn.models.fields RUN_DIR [DIR]``
rebuilds a run's fields into DIR (default RUN_DIR).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mpi4py import MPI

    from flexdyn.models.modal_operators import ProjectedPanel
    from flexdyn.input.scene import Scene

# DOLFINx is imported inside the writers, not here: ``render`` imports this module for
# :func:`field_path` and must not load DOLFINx next to VTK (the PyPI VTK wheels and
# DOLFINx's libraries clash on std::regex symbols: the first scalar bar aborts).

SIGN_TOLERANCE = 1e-6  # relative monitor mismatch above which a warning is given
CLUSTER = 1e-6         # relative eigenvalue gap below which modes form one cluster


def field_path(out: Path, panel: str) -> Path:
    """``fields_PANEL.xdmf`` of a run directory (the full-order model uses the same name)."""
    return Path(out) / f"fields_{panel}.xdmf"


def modal_path(out: Path, panel: str) -> Path:
    """``modal_PANEL.npz``: a reduced run's modal coordinates."""
    return Path(out) / f"modal_{panel}.npz"


def write_modal(out: Path, red: ProjectedPanel, t: np.ndarray, q: np.ndarray,
                eigenvalues: np.ndarray | None = None, basis: dict | None = None) -> None:
    """Keep a panel's coordinates q (rows, m) at the output times t (rank 0 writes, through
    a temporary file and a rename). ``eigenvalues``: of the m basis vectors (default the
    modes'); ``basis``: how an enriched basis is rebuilt (the nl model: ``n_modes``,
    ``load_cases``, ``options`` of ``nl_basis.BasisOptions``), None for the modes alone."""
    from flexdyn.output import atomic_write, is_root

    if not is_root():
        return
    names = list(red.monitor_modes)
    values = (np.array([red.monitor_modes[k] for k in names]) if names
              else np.zeros((0, 3, np.shape(q)[1])))
    path = modal_path(out, red.panel)
    arrays = dict(t=np.asarray(t, float), q=np.asarray(q, float),
                  eigenvalues=red.eigenvalues if eigenvalues is None else eigenvalues,
                  monitor_names=np.array(names, dtype=str), monitor_values=values,
                  key=np.array(red.key), basis=np.array(json.dumps(basis)))
    atomic_write(path, lambda fh: np.savez(fh, **arrays), binary=True)


def read_modal(path: Path) -> dict:
    """``t``, ``q``, ``eigenvalues`` and ``monitor_modes`` (name -> (3, n)) of a modal file."""
    from flexdyn.errors import InputError

    try:
        with np.load(path, allow_pickle=False) as z:
            names = [str(k) for k in z["monitor_names"]]
            basis = json.loads(str(z["basis"])) if "basis" in z.files else None
            return {"t": z["t"], "q": z["q"], "eigenvalues": z["eigenvalues"],
                    "monitor_modes": {k: z["monitor_values"][i] for i, k in enumerate(names)},
                    "basis": basis}
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(str(path), f"cannot read the modal coordinates ({exc})") from None


def clusters(eigenvalues: np.ndarray, gap: float = CLUSTER) -> list[np.ndarray]:
    """Index groups of (sorted) eigenvalues equal to within ``gap`` relative."""
    lam = np.asarray(eigenvalues, float)
    breaks = np.nonzero(np.diff(lam) > gap * np.maximum(np.abs(lam[1:]), 1e-300))[0] + 1
    return np.split(np.arange(len(lam)), breaks)


def align_modes(cached: dict, fresh: dict, eigenvalues: np.ndarray) -> tuple[np.ndarray, float]:
    """Orthogonal T with Phi_cached ~ Phi_fresh T, from the modes' monitor values.

    Parameters
    ----------
    cached, fresh
        Monitor name -> (3, n) mode values, as in ``ProjectedPanel.monitor_modes``.
    eigenvalues
        The modes' eigenvalues (sorted): T is block diagonal over their clusters, a sign
        for a single mode, the orthogonal Procrustes rotation for a cluster of equal ones.

    Returns
    -------
    (T (n, n), largest relative monitor mismatch after alignment)
        A mode that vanishes at every monitor keeps its sign (``modes.fix_sign``) and is
        not counted in the mismatch.
    """
    n = len(eigenvalues)
    names = list(cached)
    if not names:
        return np.eye(n), 0.0
    a = np.concatenate([cached[k] for k in names])
    b = np.concatenate([fresh[k] for k in names])
    T = np.eye(n)
    for idx in clusters(eigenvalues):
        u, _, vt = np.linalg.svd(b[:, idx].T @ a[:, idx])
        block = u @ vt
        if len(idx) == 1:   # a sign; a mode invisible at the monitors keeps its own
            block = np.where(block < 0, -1.0, 1.0)
        T[np.ix_(idx, idx)] = block
    norms = np.linalg.norm(a, axis=0)
    visible = norms > 1e-8 * max(norms.max(), 1e-300)
    diff = np.linalg.norm(a - b @ T, axis=0)
    mismatch = float((diff[visible] / norms[visible]).max()) if visible.any() else 0.0
    return T, mismatch


def write_panel_field(path: Path, model, vectors: list, t: np.ndarray, q: np.ndarray) -> None:
    """Write u = sum_j q_j(t) phi_j at the times t as an XDMF time series (collective).

    Parameters
    ----------
    model
        The panel's :class:`~flexdyn.fem.modes.PanelModel` (mesh and displacement space).
    vectors
        The n mode vectors (PETSc, owned entries), the basis of q.
    t, q
        Output times (nt,) and modal coordinates (nt, n).
    """

    from flexdyn.fem import compat

    mesh = model.pmesh.mesh
    phi = np.column_stack([v.array for v in vectors])
    u = compat.function(model.V, name="u")
    w = compat.function(compat.linear_space_for_output(mesh), name="u")
    xdmf = compat.xdmf_file(mesh.comm, str(path), "w")
    try:
        xdmf.write_mesh(mesh)
        for tk, qk in zip(t, q):
            compat.petsc_vec(u).array[:] = phi @ qk
            compat.scatter_forward(u)
            compat.interpolate(w, u)
            compat.write_xdmf_function(xdmf, w, float(tk))
    finally:
        xdmf.close()


def panel_field(scene: Scene, name: str, modal: dict, out: Path, t_stop: float | None = None,
                comm: MPI.Comm | None = None) -> str:
    """Write ``fields_NAME.xdmf`` from a panel's modal coordinates (collective).

    Parameters
    ----------
    modal
        ``t``, ``q``, ``eigenvalues``, ``monitor_modes`` of the run (:func:`read_modal`).
    t_stop
        Last time to write (default all); non-finite rows are skipped.

    Returns
    -------
    A warning (one line) if the recomputed modes do not reproduce the run's monitor
    values, else "".
    """
    from flexdyn.fem.modes import build_panel_model, solve_modes
    from flexdyn.output import mpi_world
    from flexdyn.models.modal_operators import _monitor_modes

    comm = comm or mpi_world()
    t, q = modal["t"], modal["q"]
    keep = np.isfinite(q).all(axis=1) & (t <= (np.inf if t_stop is None else t_stop * (1 + 1e-12)))
    model = build_panel_model(scene.panels[name], comm)
    basis = modal.get("basis")
    if basis:
        vectors, groups = enriched_vectors(model, basis)
    else:
        vectors = solve_modes(model, q.shape[1]).vectors
        groups = [np.arange(q.shape[1])]
    fresh = _monitor_modes(model, vectors)
    T, mismatch = np.eye(q.shape[1]), 0.0
    for g in groups:      # the modes by their eigenvalues; enrichment vectors one by one
        if not len(g):
            continue
        lam = modal["eigenvalues"][g] if len(groups) == 1 or g[0] == 0 else g + 1.0
        Tg, mis = align_modes({k: v[:, g] for k, v in modal["monitor_modes"].items()},
                              {k: v[:, g] for k, v in fresh.items()}, lam)
        T[np.ix_(g, g)], mismatch = Tg, max(mismatch, mis)
    write_panel_field(field_path(out, name), model, vectors, t[keep], q[keep] @ T.T)
    if mismatch <= SIGN_TOLERANCE:
        return ""
    return (f"panel {name}: the recomputed modes differ from the run's by {mismatch:.2g} "
            f"(relative) at the monitors; fields_{name}.xdmf may not match history.csv "
            "(rerun with --no-cache)")


def enriched_vectors(model, basis: dict) -> tuple[list, list]:
    """The nl model's basis V (modes, then the M-orthonormal enrichment) rebuilt from its
    options, as ``nl_basis.build_basis`` builds it (deterministic; no tensors), and the
    index groups [modes, enrichment] to align."""
    from flexdyn.fem.modes import solve_modes
    from flexdyn.models.nl_basis import BasisOptions, enrichment_vectors, orthonormalize

    options = BasisOptions(**basis["options"])
    modes = solve_modes(model, int(basis["n_modes"]))
    modes, candidates, _ = enrichment_vectors(model, modes, tuple(basis["load_cases"]), options)
    enrich, _, _ = orthonormalize(model, modes, candidates, options.drop_tolerance)
    n, m = len(modes.vectors), len(modes.vectors) + len(enrich)
    return list(modes.vectors) + enrich, [np.arange(n), np.arange(n, m)]


def write_reduced_fields(scene: Scene, reduced: dict[str, ProjectedPanel], histories: dict,
                         out: Path, t_stop: float, comm: MPI.Comm | None = None) -> list[str]:
    """``fields_PANEL.xdmf`` of every panel of a reduced run (``--fields``).

    Parameters
    ----------
    reduced
        Panel name -> the operators the run used (their eigenvalues and monitor values).
    histories
        Panel name -> (t (nt,), q (nt, n)) at the output times.
    t_stop
        Last time of the run's history; later or non-finite rows are not written.
    """
    warnings = []
    for name, (t, q) in histories.items():
        red = reduced[name]
        modal = {"t": t, "q": q, "eigenvalues": red.eigenvalues,
                 "monitor_modes": red.monitor_modes}
        warnings.append(panel_field(scene, name, modal, out, t_stop, comm))
    return [w for w in warnings if w]


def stale_fields(run_dir: Path, directory: Path | None = None) -> list[str]:
    """Panels of a run whose modal file has no field file (in ``directory``, default the
    run's) at least as new as it."""
    run_dir = Path(run_dir)
    names = sorted(p.name[len("modal_"):-len(".npz")] for p in run_dir.glob("modal_*.npz"))
    out = Path(directory or run_dir)
    return [n for n in names if not field_path(out, n).is_file()
            or field_path(out, n).stat().st_mtime < modal_path(run_dir, n).stat().st_mtime]


def reconstruct_fields(run_dir: Path, directory: Path | None = None,
                       scene_file: Path | None = None) -> list[str]:
    """Rebuild ``fields_PANEL.xdmf`` (into ``directory``, default the run's) for every panel
    of a reduced run whose field file is missing or older than its modal coordinates."""
    from flexdyn.errors import InputError
    from flexdyn.input.scene import load_scene
    from flexdyn.kinematics.carrier import replayed_scene

    run_dir = Path(run_dir)
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        raise InputError(str(run_dir), f"not a run directory ({exc})") from None
    scene = replayed_scene(load_scene(scene_file or summary["scene_path"]), run_dir)
    out = Path(directory or run_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [w for w in (panel_field(scene, n, read_modal(modal_path(run_dir, n)), out)
                        for n in stale_fields(run_dir, out)) if w]


def main(argv: list[str] | None = None) -> int:
    """``python -m flexdyn.models.fields RUN_DIR [DIR [SCENE]]``: rebuild a reduced run's fields."""
    from flexdyn.errors import FlexdynError

    args = list(sys.argv[1:] if argv is None else argv)
    if not 1 <= len(args) <= 3:
        print("usage: python -m flexdyn.models.fields RUN_DIR [DIR [SCENE]]", file=sys.stderr)
        return 2
    try:
        for warning in reconstruct_fields(*map(Path, args)):
            print(f"warning: {warning}", file=sys.stderr)
    except FlexdynError as exc:
        print(f"flexdyn: error: {exc}", file=sys.stderr)
        return exc.exit_status
    return 0


if __name__ == "__main__":
    sys.exit(main())
