"""Displacement fields of a reduced run: u(X, t) = Phi(X) q(t) (FORMULATION.md section 4).

A reduced run keeps only the projected matrices (cached without the mode shapes), so the
modes are solved again on the same mesh with the same count. Their signs are matched to the
operators' own monitor values (``ReducedPanel.monitor_modes``), so u at a monitor equals the
monitor's column of ``history.csv``. Each panel's field goes to ``fields_PANEL.xdmf`` (+
``.h5``): the mesh and u in the panel's own axes, m, one step per output time. XDMF writing
is collective: every rank calls :func:`write_reduced_fields`.
"""

from __future__ import annotations

from pathlib import Path

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mpi4py import MPI

    from .reduce import ReducedPanel
    from .scene import Scene

# DOLFINx is imported inside the writers, not here: ``render`` imports this module for
# :func:`field_path` and must not load DOLFINx next to VTK (the PyPI VTK wheels and
# DOLFINx's libraries clash on std::regex symbols: the first scalar bar aborts).

SIGN_TOLERANCE = 1e-6  # relative monitor mismatch above which a warning is given


def field_path(out: Path, panel: str) -> Path:
    """``fields_PANEL.xdmf`` of a run directory (the full-order model uses the same name)."""
    return Path(out) / f"fields_{panel}.xdmf"


def match_signs(cached: dict, fresh: dict) -> tuple[np.ndarray, float]:
    """Signs s_j making the fresh modes' monitor values equal the cached ones.

    Parameters
    ----------
    cached, fresh
        Monitor name -> (3, n) mode values, as in ``ReducedPanel.monitor_modes``.

    Returns
    -------
    (signs (n,), largest relative mismatch after the sign change)
        A mode that vanishes at every monitor keeps its sign (``modes._fix_sign``) and is
        not counted in the mismatch.
    """
    names = list(cached)
    if not names:
        return np.ones(0), 0.0
    a = np.concatenate([cached[k] for k in names])
    b = np.concatenate([fresh[k] for k in names])
    signs = np.where(np.einsum("ij,ij->j", a, b) < 0, -1.0, 1.0)
    norms = np.linalg.norm(a, axis=0)
    visible = norms > 1e-8 * max(norms.max(), 1e-300)
    diff = np.linalg.norm(a - signs * b, axis=0)
    mismatch = float((diff[visible] / norms[visible]).max()) if visible.any() else 0.0
    return signs, mismatch


def write_panel_field(path: Path, model, vectors: list, t: np.ndarray, q: np.ndarray) -> None:
    """Write u = sum_j q_j(t) phi_j at the times t as an XDMF time series (collective).

    Parameters
    ----------
    model
        The panel's :class:`~flexdyn.modes.PanelModel` (mesh and displacement space).
    vectors
        The n mode vectors (PETSc, owned entries), signs already matched.
    t, q
        Output times (nt,) and modal coordinates (nt, n).
    """

    from . import compat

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


def write_reduced_fields(scene: Scene, reduced: dict[str, ReducedPanel], histories: dict,
                         out: Path, t_stop: float, comm: MPI.Comm | None = None) -> list[str]:
    """``fields_PANEL.xdmf`` of every panel of a reduced run.

    Parameters
    ----------
    reduced
        Panel name -> the operators the run used (their ``n`` and monitor values).
    histories
        Panel name -> (t (nt,), q (nt, n)) at the output times.
    t_stop
        Last time of the run's history; later or non-finite rows are not written.

    Returns
    -------
    Warnings (one line each) for panels whose recomputed modes do not reproduce the
    operators' monitor values.
    """
    from mpi4py import MPI

    from .modes import build_panel_model, solve_modes
    from .reduce import _monitor_modes

    comm = comm or MPI.COMM_WORLD
    warnings = []
    for name, (t, q) in histories.items():
        red = reduced[name]
        keep = (t <= t_stop * (1 + 1e-12)) & np.isfinite(q).all(axis=1)
        model = build_panel_model(scene.panels[name], comm)
        modes = solve_modes(model, red.n)
        signs, mismatch = match_signs(red.monitor_modes, _monitor_modes(model, modes.vectors))
        for v, s in zip(modes.vectors, signs):
            v.scale(s)
        if mismatch > SIGN_TOLERANCE:
            warnings.append(f"panel {name}: the recomputed modes differ from the cached "
                            f"operators' by {mismatch:.2g} (relative) at the monitors; "
                            f"fields_{name}.xdmf may not match history.csv (rerun with --no-cache)")
        write_panel_field(field_path(out, name), model, modes.vectors, t[keep], q[keep])
    return warnings
