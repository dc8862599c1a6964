"""The models, one object each behind one protocol, and their registry.

A model is a :class:`Model`: its name and description (the command line's help), its
capabilities, the options it declares (:class:`ModelOption`: the command line and
``RunOptions.model_options`` take them from here), and its stages, which the driver runs in
its one sequence (:func:`flexdyn.models.driver.run_model`):

- ``offline(scene, opts, setup) -> driver.Offline``: its operators per panel;
- ``online(scene, opts, setup, offline) -> {panel: driver.PanelTrajectory}``;
- ``write_coordinates(scene, opts, out, offline, trajectories, t_stop) -> warnings``: its
  coordinates and field basis (``modal_PANEL.npz``: ``flexdyn render`` rebuilds u from it)
  and, with ``--fields``, the fields;
- ``summary(scene, opts, setup, offline, trajectories) -> dict``: its own summary fields.

A model that streams its rows while it runs (the full model: checkpoints, ``--resume``)
gives ``own_run`` instead. The command line (``run --model``, ``compare --models``),
``compare``, ``check``, the plots, the demos and the tests read :data:`REGISTRY`. A new
model is one module and one :func:`register` call.

The stages import their module only when they run (the full model's DOLFINx stack is not
loaded to run a reduced model).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

from flexdyn.models import driver
from flexdyn.models.driver import RunOptions, RunResult, failed_result
from flexdyn.errors import InputError, NumericalError
from flexdyn.input.scene import Scene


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
    carrier
        It couples the panels to a dynamic frame, a torque-driven hinge or a free body
        (FORMULATION.md section 10).
    """

    axial_shortening: bool = False
    resume: bool = False
    adaptive: bool = True
    reference: bool = False
    campbell: bool = True
    carrier: bool = False


@dataclass(frozen=True)
class ModelOption:
    """An option a model declares: ``flag`` on the command line (``run``, ``compare``,
    ``check``), ``name`` in ``RunOptions.model_options``; ``parse`` turns the text into the
    value (an ``argparse`` type)."""

    name: str
    flag: str
    parse: Callable
    metavar: str
    help: str


@dataclass(frozen=True)
class Model:
    """One model behind the common protocol (module docstring)."""

    name: str
    description: str
    capabilities: Capabilities
    offline: Callable | None = None
    online: Callable | None = None
    write_coordinates: Callable | None = None
    summary: Callable | None = None
    summary_fields: tuple = ()           # keys added to driver.SUMMARY_KEYS
    options: tuple = ()                  # ModelOption
    own_run: Callable | None = None      # (scene, opts, resume) -> RunResult

    def run(self, scene: Scene, opts: RunOptions, resume=None) -> RunResult:
        if self.own_run is not None:
            return self.own_run(scene, opts, resume)
        return driver.run_model(self, scene, opts)


def lazy(module: str, name: str, **bound) -> Callable:
    """``module.name`` (a flexdyn module), imported when first called, with ``bound``
    keyword arguments."""
    def call(*args, **kwargs):
        fn = getattr(importlib.import_module(f"flexdyn.{module}"), name)
        return fn(*args, **bound, **kwargs)
    return call


def stages(module: str, **bound) -> dict:
    """The four protocol stages of a model written as functions of one module."""
    return {stage: lazy(module, stage, **bound) if stage in ("offline", "online") else
            lazy(module, stage) for stage in ("offline", "online", "write_coordinates",
                                              "summary")}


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
    if scene.dynamic_frames and not model.capabilities.carrier:
        raise InputError(f"{scene.path}: frames.{scene.dynamic_frames[0]}",
                         f"the {model.name} model does not couple panels to a dynamic frame "
                         f"(models that do: {', '.join(names('carrier'))})")
    try:
        return model.run(scene, opts, resume)
    except NumericalError as exc:
        return failed_result(scene, opts, exc)


# --- the registered models -------------------------------------------------------------------


def all_options() -> tuple:
    """Every registered model's declared options (once each: the command line's flags)."""
    seen = {}
    for m in REGISTRY.values():
        for o in m.options:
            seen.setdefault(o.name, o)
    return tuple(seen.values())


def _derivatives(text: str) -> int:
    """``--modal-derivatives``: a whole number in 0..200 (an argparse type)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, not {text!r}")
    if not 0 <= value <= 200:
        raise argparse.ArgumentTypeError("the number of modal derivatives must be in 0..200")
    return value


MODAL_FIELDS = ("rtol", "time_steps", "frequencies_hz", "operators_from_cache", "peaks",
                "load_peaks")

register(Model("linear", "modal model without the geometric stiffness K_G",
               Capabilities(carrier=True),
               **stages("models.modal", with_kg=False), summary_fields=MODAL_FIELDS))
register(Model("kg", "modal model with the motion-induced geometric stiffness K_G (default)",
               Capabilities(carrier=True), **stages("models.modal", with_kg=True), summary_fields=MODAL_FIELDS))
register(Model("nl", "nonlinear reduced model: modes, static corrections and modal "
               "derivatives, cubic St Venant-Kirchhoff force",
               Capabilities(axial_shortening=True, campbell=False, carrier=True),
               **stages("models.nl"),
               summary_fields=MODAL_FIELDS + ("basis", "basis_options", "integration"),
               options=(ModelOption("modal_derivatives", "--modal-derivatives", _derivatives,
                                    "K", "nl: modal derivatives in the basis (default "
                                    "nlbasis.BasisOptions.modal_derivatives, 10)"),)))
register(Model("full", "full-order nonlinear finite elements (the reference)",
               Capabilities(axial_shortening=True, resume=True, reference=True, campbell=False,
                            carrier=True),
               summary_fields=("rtol", "time_steps", "n_dofs", "peaks", "load_peaks", "newton",
                               "linear_solver", "mpi_processes", "resumed", "field_every"),
               own_run=lazy("models.full", "run_full")))
