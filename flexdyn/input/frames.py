"""The frame tree of a scene: frames, their hinges and free bodies, read from the scene's
``[frames]`` tables (FORMULATION.md sections 1 and 10)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexdyn.input import expr
from flexdyn.input.expr import Expr
from flexdyn.input.loc import Loc, _did_you_mean, only_with, zeros_factory

GROUND = "ground"


@dataclass(frozen=True, eq=False)
class Hinge:
    """Rotation about a fixed unit ``axis`` (child coordinates); exactly one of ``angle``,
    ``rate`` (prescribed) and ``torque`` (driven, from ``theta0``, ``theta_dot0``) is set."""

    axis: np.ndarray
    angle: Expr | None
    rate: Expr | None
    torque: Expr | None = None
    theta0: float = 0.0
    theta_dot0: float = 0.0

    @property
    def driven(self) -> bool:
        """True if the hinge's motion follows from dynamics under ``torque``."""
        return self.torque is not None


@dataclass(frozen=True, eq=False)
class FreeBody:
    """A free-floating root body's initial velocities and applied loads (body components).

    ``omega0`` (rad/s) and ``velocity0`` (the frame origin's, m/s) start it from the pose
    ``Frame.origin``, ``Frame.rotation``; ``torque`` (about the centre of mass, N m) and
    ``force`` (at the centre of mass, N) are expressions of t.
    """

    omega0: np.ndarray
    velocity0: np.ndarray
    torque: tuple[Expr, Expr, Expr]
    force: tuple[Expr, Expr, Expr]


@dataclass(frozen=True, eq=False)
class Frame:
    """A body frame (FORMULATION.md section 1).

    ``rotation`` is child-to-parent at zero hinge angle and ``origin`` is in parent
    coordinates. ``omega`` and ``velocity`` (body components) are either both ``None``
    or both set (a missing one is zero); they occur only on root frames. ``mass``,
    ``center`` (frame coordinates) and ``inertia`` (about the centre, frame components)
    describe the frame's own rigid body (FORMULATION.md section 7); zero by default.
    A frame with a driven hinge or a ``free`` body (root frames only; then ``hinge``,
    ``omega`` and ``velocity`` are None) is dynamic: its body has ``mass`` > 0 and a
    positive-definite ``inertia``.
    """

    name: str
    parent: str
    origin: np.ndarray
    rotation: np.ndarray
    hinge: Hinge | None
    omega: tuple[Expr, Expr, Expr] | None
    velocity: tuple[Expr, Expr, Expr] | None
    mass: float = 0.0
    center: np.ndarray = field(default_factory=zeros_factory(3))
    inertia: np.ndarray = field(default_factory=zeros_factory(3, 3))
    free: FreeBody | None = None
    recorded: object = None   # a free body's motion as a run recorded it (kinematics.carrier)

    @property
    def is_rigid_body(self) -> bool:
        return self.mass > 0 or bool(np.any(self.inertia))

    @property
    def is_free(self) -> bool:
        """True if the frame is a free-floating root body."""
        return self.free is not None

    @property
    def is_dynamic(self) -> bool:
        """True if the frame's motion follows from dynamics: a torque-driven hinge or a
        free body."""
        return self.is_free or (self.hinge is not None and self.hinge.driven)


# --- frames ---------------------------------------------------------------------------


def _check_parents(raw: dict[str, dict], loc: Loc) -> None:
    for name, values in raw.items():
        if name == GROUND:
            raise loc.child(name).error("a frame may not be called 'ground' (the inertial root)")
        parent = values["parent"]
        if parent != GROUND and parent not in raw:
            known = [GROUND, *raw]
            raise loc.child(name).child("parent").error(
                f"unknown frame {parent!r}{_did_you_mean(parent, known)}")


def _parents_first(raw: dict[str, dict], loc: Loc) -> list[str]:
    """Frame names ordered parents first; a cycle of parent links is an error naming it."""
    order: list[str] = []
    for name in raw:
        walk = []
        node = name
        while node != GROUND and node not in order:
            if node in walk:
                cycle = walk[walk.index(node):] + [node]
                raise loc.child(node).child("parent").error(
                    f"cycle in the frame tree: {' -> '.join(cycle)}")
            walk.append(node)
            node = raw[node]["parent"]
        order += reversed(walk)
    return order


def _check_hinge_form(values: dict[str, Any], loc: Loc) -> None:
    """Exactly one of rate, angle and torque; initial values only with torque."""
    if values["torque"] is not None:
        for given in ("rate", "angle"):
            if values[given] is not None:
                raise loc.child("torque").error(f"'torque' cannot be combined with '{given}' "
                                                "(a driven hinge's motion follows from dynamics)")
        return
    if (values["rate"] is None) == (values["angle"] is None):
        raise loc.error("give exactly one of 'rate' and 'angle' (a prescribed hinge) or "
                        "'torque' (a driven one)")
    only_with(values, ("theta0", "theta_dot0"), loc, "without 'torque' (the initial state "
               "of a driven hinge)")


def _hinge(values: dict[str, Any] | None, loc: Loc) -> Hinge | None:
    if values is None:
        return None
    _check_hinge_form(values, loc)
    return Hinge(values["axis"], values["angle"], values["rate"], values["torque"],
                 values["theta0"] or 0.0, values["theta_dot0"] or 0.0)


def _check_dynamic_body(values: dict[str, Any], loc: Loc, what: str) -> None:
    """A dynamic frame (``what``: the words for it) has a body: mass > 0, a
    positive-definite inertia."""
    if not values["mass"] > 0:
        raise loc.child("mass").error(f"{what} needs mass > 0, got {values['mass']:g}")
    moments = np.linalg.eigvalsh(values["inertia"])
    if not moments[0] > 0:
        raise loc.child("inertia").error(
            f"{what} needs a positive-definite inertia, principal moments "
            f"{', '.join(f'{m:.4g}' for m in moments)}")


def _free(values: dict[str, Any], loc: Loc) -> FreeBody | None:
    """The frame's free body: a root frame's only motion form, with a dynamic body."""
    free = values["free"]
    if free is None:
        return None
    for given in ("hinge", "omega", "velocity"):
        if values[given] is not None:
            raise loc.child("free").error(f"'free' cannot be combined with '{given}' (a free "
                                          "body's motion follows from dynamics)")
    if values["parent"] != GROUND:
        raise loc.child("free").error(
            f"'free' is allowed only on root frames (parent = \"ground\"), parent is "
            f"{values['parent']!r} (a frame below a free body rides on it)")
    _check_dynamic_body(values, loc, "a free body")
    return FreeBody(free["omega0"], free["velocity0"], free["torque"], free["force"])


_ZERO3 = (expr.constant(0.0), expr.constant(0.0), expr.constant(0.0))


def _frame(name: str, values: dict[str, Any], loc: Loc) -> Frame:
    free = _free(values, loc)
    omega, velocity = values["omega"], values["velocity"]
    if omega is not None or velocity is not None:
        given = "omega" if omega is not None else "velocity"
        if values["hinge"] is not None:
            raise loc.child("hinge").error(f"'hinge' cannot be combined with '{given}'")
        if values["parent"] != GROUND:
            raise loc.child(given).error(
                f"'{given}' is allowed only when parent = \"ground\" (parent is "
                f"{values['parent']!r}); use a hinge")
        omega, velocity = omega or _ZERO3, velocity or _ZERO3
    hinge = _hinge(values["hinge"], loc.child("hinge"))
    if hinge is not None and hinge.driven:
        _check_dynamic_body(values, loc, "a frame with a torque-driven hinge")
    return Frame(name, values["parent"], values["origin"], values["rotation"], hinge,
                 omega, velocity, values["mass"], values["center"], values["inertia"], free)


def _root(frames: dict[str, Frame], name: str) -> str:
    """The root frame (child of ground) of the tree that holds frame ``name``."""
    while frames[name].parent != GROUND:
        name = frames[name].parent
    return name


def _check_one_dynamic_per_tree(frames: dict[str, Frame], loc: Loc) -> None:
    """At most one dynamic frame (a torque-driven hinge or a free body) below each root
    frame; ``frames`` parents first, so a free root comes before its tree's hinges."""
    dynamic: dict[str, str] = {}      # root -> its tree's dynamic frame
    for name, frame in frames.items():
        if not frame.is_dynamic:
            continue
        root = _root(frames, name)
        if root in dynamic:
            first = dynamic[root]
            both = (f"frame {first!r} is a free body and {name!r} has a torque-driven hinge"
                    if frames[first].is_free else
                    f"frames {first!r} and {name!r} both have a torque-driven hinge")
            raise loc.child(name).child("hinge").error(
                f"{both} in the frame tree of {root!r} (one dynamic frame per frame tree)")
        dynamic[root] = name


def read_frames(raw: dict[str, dict], loc: Loc) -> dict[str, Frame]:
    _check_parents(raw, loc)
    frames = {name: _frame(name, raw[name], loc.child(name))
              for name in _parents_first(raw, loc)}
    _check_one_dynamic_per_tree(frames, loc)
    return frames
