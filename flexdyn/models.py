"""The models, one object each behind one protocol, and their registry.

A model is a :class:`Model`: its name and description (the command line's help), its
run (offline + online + the run directory, through :mod:`flexdyn.driver`), the extra keys its ``summary.json`` adds to the driver's core, and its capabilities. The
command line (``run --model``, ``compare --models``), ``compare``, ``check``, the plots,
the demos and the tests read :data:`REGISTRY`. A new model is one module with its
``run_X(scene, opts) -> RunResult`` plus one :func:`register` call below.

The entries import their module only when they run (the full model's DOLFINx stack is not
loaded to run a reduced model).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .driver import RunOptions, RunResult, failed_result
from .errors import InputError, NumericalError
from .scene import Scene


@dataclass(frozen=True)
class Capabilities:
    """What a model can do.

    Attributes
    ----------
    axial_shortening
        It represents the second-order axial displacement (u1) of a bent panel
        (FORMULATION.md section 5); models linear in q do not.
    resume
        An interrupted run continues (``--resume DIR``).
    adaptive
        Error-controlled steps (``--rtol``).
    reference
        It is the reference other models are judged against (``compare``).
    campbell
        Its frequencies at steady spin are those of fixed matrices (``flexdyn campbell``):
        the models linear in q.
    """

    axial_shortening: bool = False
    resume: bool = False
    adaptive: bool = True
    reference: bool = False
    campbell: bool = True


@dataclass(frozen=True)
class Model:
    """One model behind the common protocol (module docstring)."""

    name: str
    description: str
    run: Callable[[Scene, RunOptions], RunResult]
    capabilities: Capabilities
    summary_fields: tuple = ()           # keys added to driver.SUMMARY_KEYS


REGISTRY: dict[str, Model] = {}


def register(model: Model) -> Model:
    """Add a model to :data:`REGISTRY` (its name must be new)."""
    if model.name in REGISTRY:
        raise ValueError(f"model {model.name!r} is registered already")
    REGISTRY[model.name] = model
    return model


def names(can: str | None = None) -> tuple[str, ...]:
    """The registered models' names, those with the capability ``can`` if given."""
    return tuple(m.name for m in REGISTRY.values()
                 if can is None or getattr(m.capabilities, can))


def get(name: str, where: str = "--model") -> Model:
    """The registered model ``name``, or an InputError naming the choices."""
    if name not in REGISTRY:
        raise InputError(where, f"unknown model {name!r} (choose from {', '.join(REGISTRY)})")
    return REGISTRY[name]


def reference() -> Model:
    """The model every comparison is judged against."""
    return get(names("reference")[0])


def resumable() -> Model:
    """The model ``--resume`` continues when none is named."""
    return get(names("resume")[0])


def run(scene: Scene, opts: RunOptions, resume=None) -> RunResult:
    """Run ``opts.model`` on ``scene`` (``resume``: a run directory to continue). The one
    status policy: a model that raises a NumericalError ends with status 3, its output so
    far kept (:func:`driver.failed_result`)."""
    model = get(opts.model)
    if resume is not None and not model.capabilities.resume:
        raise InputError("--resume", f"the {model.name} model cannot resume a run "
                         f"(models that can: {', '.join(names('resume'))})")
    try:
        if resume is not None:
            return model.run(scene, opts, resume=resume)
        return model.run(scene, opts)
    except NumericalError as exc:
        return failed_result(scene, opts, exc)


# --- the registered models -------------------------------------------------------------------

def _run_reduced(scene: Scene, opts: RunOptions) -> RunResult:
    from .run import run_reduced

    return run_reduced(scene, opts)


def _run_nl(scene: Scene, opts: RunOptions) -> RunResult:
    from .nl import run_nl_options

    return run_nl_options(scene, opts)


def _run_full(scene: Scene, opts: RunOptions, resume=None) -> RunResult:
    from .full import run_full

    return run_full(scene, opts, resume=resume)


REDUCED_FIELDS = ("rtol", "time_steps", "frequencies_hz", "operators_from_cache", "peaks",
                  "load_peaks")

register(Model("linear", "modal model without the geometric stiffness K_G", _run_reduced,
               Capabilities(), REDUCED_FIELDS))
register(Model("kg", "modal model with the motion-induced geometric stiffness K_G (default)",
               _run_reduced, Capabilities(), REDUCED_FIELDS))
register(Model("nl", "nonlinear reduced model: modes, static corrections and modal "
               "derivatives, cubic St Venant-Kirchhoff force", _run_nl,
               Capabilities(axial_shortening=True, campbell=False),
               REDUCED_FIELDS + ("basis", "basis_options", "integration")))
register(Model("full", "full-order nonlinear finite elements (the reference)", _run_full,
               Capabilities(axial_shortening=True, resume=True, reference=True, campbell=False),
               ("rtol", "time_steps", "n_dofs", "peaks", "load_peaks", "newton", "linear_solver",
                "mpi_processes", "resumed", "field_every")))
