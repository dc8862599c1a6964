"""Stage 6: prescribed motion of frames and panels (FORMULATION.md section 1).

For a child frame at offset p in its parent, fixed orientation C0 and hinge (n, theta(t)),
with R = C0 Rot(n, theta) the child-to-parent rotation:

    omega = R^T omega_p + theta_dot n
    alpha = R^T alpha_p + theta_ddot n + (R^T omega_p) x (theta_dot n)
    a_O   = R^T (a_p + alpha_p x p + omega_p x (omega_p x p))

A root frame may give omega(t) and V(t) as body components: alpha = d omega/dt,
a_O = dV/dt + omega x V. A panel is a fixed child of its frame (its origin and rotation,
theta = 0), so its operators are in panel components. All quantities are vectorized over
arrays of t, with exact derivatives of the profiles (``expr``).

Gravity (the scene's ``gravity``, ground coordinates) is uniform, so in a frame's axes the
body force rho g_B, g_B = R^T g with R the frame-to-ground rotation, is the same as an
acceleration -g_B of the frame's origin (equivalence principle). ``acc_origin`` is
therefore a_O - g_B, the origin's acceleration relative to free fall: it enters every model
through the a_O motion scalars (and K_G gets the matching load cases), and the load a panel
puts on its frame, -int rho (a - g) dV (section 7), comes out with its weight. Since a_O
transforms linearly down the tree, -g is set once at the root (ground, or a root frame
given by body rates) and propagates. The orientation relative to ground is exact for hinge
chains; for root frames given by body rates it is integrated by 4th-order Magnus steps
(:func:`attitude`).
"""

from __future__ import annotations

import functools
import weakref
from dataclasses import dataclass

import numpy as np

from flexdyn.input.scene import GROUND, Frame, Panel, Scene, frame_chain
from flexdyn.kinematics.vectors import cross, cross_matrix


class MotionScalars:
    """The 12 motion scalars every model reads (FORMULATION.md section 4): the columns
    a_O (3), alpha (3) and the omega-pair products w_k w_l (6), in this one order.

    Every reduced operator is a fixed matrix per scalar; the reduced models' stiffness
    takes the alpha and the pair columns (:meth:`stiffness_coefficients`). The full model
    and the nl model's compiled loop read the one 9-vector (a_O, alpha, omega)
    (``VECTOR``, :meth:`FrameMotion.vector`, slices ``ACC``, ``ALPHA``, ``OMEGA``), from
    which the loop rebuilds the products in ``PAIRS`` order.
    """

    NAMES = ("a1", "a2", "a3", "alpha1", "alpha2", "alpha3",
             "w11", "w22", "w33", "w12", "w13", "w23")
    PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    ACC, ALPHA, PRODUCTS = slice(0, 3), slice(3, 6), slice(6, 12)
    VECTOR = ("a1", "a2", "a3", "alpha1", "alpha2", "alpha3", "omega1", "omega2", "omega3")
    OMEGA = slice(6, 9)     # of VECTOR (ACC and ALPHA are the same in both)

    @classmethod
    def products(cls, omega: np.ndarray) -> np.ndarray:
        """w_k w_l (nt, 6) in ``PAIRS`` order from omega (nt, 3)."""
        w = np.atleast_2d(omega)
        return w.take(_PAIR_K, 1) * w.take(_PAIR_L, 1)

    @classmethod
    def of(cls, acc_origin: np.ndarray, alpha: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """The scalars (nt, 12)."""
        return np.concatenate([np.atleast_2d(acc_origin), np.atleast_2d(alpha),
                               cls.products(omega)], axis=1)

    @classmethod
    def stiffness_coefficients(cls, s: np.ndarray) -> np.ndarray:
        """(nt, 15): the coefficients of the reduced stiffness stack [S_k (3); W_c (12)]."""
        return np.concatenate([s[:, cls.ALPHA], s], axis=1)

    @classmethod
    def unit(cls, index: int) -> dict:
        """The motion (a_O, omega, alpha as keyword arguments) that makes scalar ``index``
        one: a pair case w_k w_l (k != l) by omega = e_k + e_l, for polarization."""
        e, z = np.eye(3), np.zeros(3)
        if index < 3:
            return {"acc_origin": e[index], "omega": z, "alpha": z}
        if index < 6:
            return {"acc_origin": z, "omega": z, "alpha": e[index - 3]}
        k, l = cls.PAIRS[index - 6]
        return {"acc_origin": z, "omega": e[k] + e[l] if k != l else e[k], "alpha": z}

    @classmethod
    def parts(cls, vector: np.ndarray) -> dict:
        """The 9-vector (``VECTOR``) as the keyword arguments of ``forms`` motion constants."""
        return {"acc_origin": vector[cls.ACC], "alpha": vector[cls.ALPHA],
                "omega": vector[cls.OMEGA]}


SCALARS, PAIRS = MotionScalars.NAMES, MotionScalars.PAIRS


@dataclass
class FrameMotion:
    """Motion of a frame at times t, in its own components (arrays (nt, 3))."""

    t: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    acc_origin: np.ndarray  # a_O - g_B: relative to free fall (module docstring)
    rotation: np.ndarray   # (nt, 3, 3) frame-to-ground
    position: np.ndarray   # (nt, 3) origin in ground (for pictures)
    gravity: np.ndarray | None = None  # (nt, 3) g_B, frame components (None: no gravity)
    velocity: np.ndarray | None = None  # (nt, 3) origin's absolute velocity, frame components

    def scalars(self) -> np.ndarray:
        """The 12 motion scalars (nt, 12) in :class:`MotionScalars` order."""
        return MotionScalars.of(self.acc_origin, self.alpha, self.omega)

    def vector(self) -> np.ndarray:
        """(nt, 9): (a_O, alpha, omega) in ``MotionScalars.VECTOR`` order."""
        return np.hstack([self.acc_origin, self.alpha, self.omega])


_PAIR_K, _PAIR_L = (np.array(k) for k in zip(*MotionScalars.PAIRS))


@dataclass
class FreeState:
    """A free-floating root body's motion at times t (its dynamics give it): rotation
    (nt, 3, 3) body-to-ground, the origin's ground position (nt, 3), and in body components
    omega, its rate alpha, the origin's velocity V and dV/dt (nt, 3)."""

    rotation: np.ndarray
    position: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    velocity: np.ndarray
    velocity_rate: np.ndarray


def rows_of(x, shape: tuple) -> np.ndarray:
    """np.broadcast_to(x, shape), a read-only view, without its overhead where x has the
    shape already or is one row of it (the motion of one time: the coupled steps)."""
    x = np.asarray(x)
    if x.shape != shape:
        if len(shape) < 2 or shape[0] != 1 or x.shape != shape[1:]:
            return np.broadcast_to(x, shape)
        x = x[None]
    view = x.view()
    view.flags.writeable = False
    return view


def rotation_about(axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation matrices (nt, 3, 3) by angles theta about the unit axis."""
    N, NN = _axis_matrices(tuple(np.asarray(axis, dtype=float).tolist()))
    th = np.asarray(theta, dtype=float)[:, None, None]
    return _EYE + np.sin(th) * N + (1 - np.cos(th)) * NN


_EYE = np.eye(3)
_EYE.flags.writeable = False


@functools.lru_cache(maxsize=64)
def _axis_matrices(n: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The cross-product matrix N of the axis n and N N (read-only, kept per axis)."""
    N = cross_matrix(n)
    NN = N @ N
    N.flags.writeable = NN.flags.writeable = False
    return N, NN


def rotation_vector(phi: np.ndarray) -> np.ndarray:
    """exp([phi]_x): rotation matrices (nt, 3, 3) by the rotation vectors phi (nt, 3)."""
    phi = np.asarray(phi, dtype=float)
    angle = np.linalg.norm(phi, axis=1)
    safe = np.where(angle > 0, angle, 1.0)
    N = np.zeros((len(phi), 3, 3))
    n = phi / safe[:, None]
    N[:, 0, 1], N[:, 0, 2], N[:, 1, 2] = -n[:, 2], n[:, 1], -n[:, 0]
    N[:, 1, 0], N[:, 2, 0], N[:, 2, 1] = n[:, 2], -n[:, 1], n[:, 0]
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * N + (1 - c) * (N @ N)


def hinge_angle(hinge, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta, theta_dot, theta_ddot of a hinge at times t (exact derivatives).

    With a prescribed ``rate``, theta is its integral from 0, by composite 8-point
    Gauss-Legendre quadrature on panels of at most 0.05 s (machine precision for smooth
    rates; the angle matters only where the hinge axis is not along the parent's spin).
    """
    t = np.asarray(t, dtype=float)
    if hinge.angle is not None:
        return hinge.angle.derivatives(t)
    rate, rate_dot, _ = hinge.rate.derivatives(t)
    if hinge.rate.is_constant():
        return rate * t, rate, rate_dot
    return _integral(hinge.rate, t), rate, rate_dot


_GAUSS_LEGENDRE_8 = np.polynomial.legendre.leggauss(8)


def _integral(expr, t: np.ndarray, h: float = 0.05) -> np.ndarray:
    """Cumulative integral of ``expr`` from 0 to each t (vectorized: every interval between
    sorted times is split into panels of at most h, 8 Gauss points each)."""
    order = np.argsort(t, kind="stable")
    ts = t[order]
    edges = np.concatenate([[0.0], ts])
    a, b = edges[:-1], edges[1:]
    m = np.maximum(1, np.ceil(np.abs(b - a) / h).astype(int))
    owner = np.repeat(np.arange(len(ts)), m)
    first = np.repeat(np.cumsum(m) - m, m)
    local = np.arange(owner.size) - first
    width = ((b - a) / m)[owner]
    lo = a[owner] + local * width
    xg, wg = _GAUSS_LEGENDRE_8
    half = 0.5 * width
    x = ((lo + half)[:, None] + half[:, None] * xg).ravel()
    panels = (expr.value(x).reshape(-1, 8) * wg).sum(axis=1) * half
    pieces = np.bincount(owner, weights=panels, minlength=len(ts))
    result = np.empty(len(ts))
    result[order] = np.cumsum(pieces)
    return result


def _body_rates(exprs, t: np.ndarray, order: int = 2) -> tuple[np.ndarray, ...]:
    """Values and derivatives (nt, 3) of three expressions at times t."""
    out = [np.zeros((len(t), 3)) for _ in range(order)]
    for k, e in enumerate(exprs):
        for arr, value in zip(out, e.derivatives(t)):
            arr[:, k] = value
    return tuple(out)


def _root_motion(frame: Frame, t: np.ndarray, gravity: np.ndarray,
                 angles: tuple | None = None) -> FrameMotion:
    """A root frame: body rates (with attitude from :func:`attitude`), or a hinge on
    ground (``angles``: its theta, theta_dot, theta_ddot when they are not prescribed), or a
    free body (``angles``: its :class:`FreeState`).
    ``gravity`` (ground coordinates) enters as the origin acceleration -g."""
    nt = len(t)
    g = rows_of(np.asarray(gravity, dtype=float), (nt, 3))
    if isinstance(angles, FreeState):
        return _free_motion(t, angles, g)
    if frame.recorded is not None:                 # a free body replayed as it was run
        return _free_motion(t, frame.recorded.state(t), g)
    if frame.omega is not None:
        omega, alpha = _body_rates(frame.omega, t)
        vel, acc = _body_rates(frame.velocity, t)
        rotation, position = attitude(frame, t)
        g_b = np.einsum("tji,tj->ti", rotation, g)
        return FrameMotion(t, omega, alpha, acc + cross(omega, vel) - g_b, rotation,
                           position, g_b, vel)
    zeros = np.zeros((nt, 3))
    ground = FrameMotion(t, zeros, zeros, -g, rows_of(_EYE, (nt, 3, 3)), zeros,
                         g, zeros)
    return child_motion(ground, frame.origin, frame.rotation, frame.hinge, t, angles)


def _free_motion(t: np.ndarray, st: FreeState, g: np.ndarray) -> FrameMotion:
    """A free body's FrameMotion from its state: a_O = dV/dt + omega x V - g_B."""
    shape = (len(t), 3)
    omega, alpha, vel, vel_rate, position = (rows_of(x, shape) for x in (
        st.omega, st.alpha, st.velocity, st.velocity_rate, st.position))
    R = rows_of(st.rotation, (len(t), 3, 3))
    g_b = np.einsum("tji,tj->ti", R, g)
    return FrameMotion(t, omega, alpha, vel_rate + cross(omega, vel) - g_b, R, position, g_b,
                       vel)


def relative_rotation(rotation0: np.ndarray, hinge, t: np.ndarray,
                      angles: tuple | None = None) -> np.ndarray:
    """R = C0 Rot(n, theta(t)), child-to-parent (nt, 3, 3); C0 alone without a hinge
    (``angles``: theta, theta_dot, theta_ddot of a hinge whose motion is not prescribed)."""
    if hinge is None:
        return rows_of(rotation0, (len(t), 3, 3))
    theta = hinge_angle(hinge, t)[0] if angles is None else angles[0]
    return rotation0 @ rotation_about(hinge.axis, np.broadcast_to(theta, np.shape(t)))


def child_motion(parent: FrameMotion, offset: np.ndarray, rotation0: np.ndarray, hinge,
                 t: np.ndarray, angles: tuple | None = None) -> FrameMotion:
    """Motion of a child frame from its parent's (the three formulas above); ``angles``
    gives theta, theta_dot, theta_ddot of a hinge whose motion follows from dynamics."""
    nt = len(t)
    if hinge is None:
        R = relative_rotation(rotation0, None, t)
    else:
        theta, th_d, th_dd = (hinge_angle(hinge, t) if angles is None else
                              (rows_of(x, (nt,)) for x in angles))
        n = hinge.axis
        R = rotation0 @ rotation_about(n, theta)
    RT = np.swapaxes(R, 1, 2)
    w_p, al_p, a_p = parent.omega, parent.alpha, parent.acc_origin
    p = rows_of(offset, (nt, 3))
    w_in = np.einsum("tij,tj->ti", RT, w_p)
    omega, alpha = w_in, np.einsum("tij,tj->ti", RT, al_p)   # a fixed child's
    if hinge is not None:
        spin = th_d[:, None] * n
        omega = w_in + spin
        alpha = alpha + th_dd[:, None] * n + cross(w_in, spin)
    w_p_x_p = cross(w_p, p)
    a_abs = a_p + cross(al_p, p) + cross(w_p, w_p_x_p)
    acc = np.einsum("tij,tj->ti", RT, a_abs)
    rot_g = parent.rotation @ R
    pos_g = parent.position + np.einsum("tij,tj->ti", parent.rotation, p)
    gravity = None if parent.gravity is None else np.einsum("tij,tj->ti", RT, parent.gravity)
    velocity = None if parent.velocity is None else np.einsum(
        "tij,tj->ti", RT, parent.velocity + w_p_x_p)
    return FrameMotion(t, omega, alpha, acc, rot_g, pos_g, gravity, velocity)


# --- attitude of root frames given by body rates ---------------------------------------------

ATTITUDE_STEP = 0.01  # s: the fixed grid of the Magnus integration
_GAUSS = 0.5 - np.sqrt(3) / 6, 0.5 + np.sqrt(3) / 6
_ATTITUDE_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _magnus_steps(frame: Frame, t0: np.ndarray, tau: np.ndarray):
    """Rotation increments exp([phi]_x) (nt, 3, 3) over [t0, t0 + tau] of dR/dt = R [omega]_x
    by the 4th-order Magnus expansion with two Gauss points (Iserles & Norsett 1999),
    phi = tau/2 (w1 + w2) + sqrt(3) tau^2 / 12 (w1 x w2), and the origin's displacement
    int R v dt over the step (axes at t0) by the same Gauss rule, the rotation at each Gauss
    point from omega interpolated linearly between them."""
    c1, c2 = _GAUSS
    h = tau[:, None]
    w1, w2 = (_body_rates(frame.omega, t0 + c * tau, 1)[0] for c in _GAUSS)
    v1, v2 = (_body_rates(frame.velocity, t0 + c * tau, 1)[0] for c in _GAUSS)
    phi = h / 2 * (w1 + w2) + np.sqrt(3) / 12 * h ** 2 * cross(w1, w2)
    slope = (w2 - w1) / (c2 - c1)
    R1, R2 = (rotation_vector(h * (c * w1 + slope * (c * c / 2 - c1 * c))) for c in _GAUSS)
    shift = h / 2 * (np.einsum("tij,tj->ti", R1, v1) + np.einsum("tij,tj->ti", R2, v2))
    return rotation_vector(phi), shift


def _attitude_grid(frame: Frame, t_max: float):
    """Rotations (m + 1, 3, 3) and origins (m + 1, 3) of the frame on the grid k * h."""
    cached = _ATTITUDE_CACHE.get(frame)
    if cached is not None and cached[0] >= t_max:
        return cached[1], cached[2]
    m = int(np.ceil(max(t_max, 0.0) * 1.25 / ATTITUDE_STEP)) + 1
    t0 = np.arange(m) * ATTITUDE_STEP
    steps, shifts = _magnus_steps(frame, t0, np.full(m, ATTITUDE_STEP))
    R = np.empty((m + 1, 3, 3))
    x = np.empty((m + 1, 3))
    R[0], x[0] = frame.rotation, frame.origin
    for k in range(m):
        x[k + 1] = x[k] + R[k] @ shifts[k]
        R[k + 1] = R[k] @ steps[k]
    _ATTITUDE_CACHE[frame] = (m * ATTITUDE_STEP, R, x)
    return R, x


def attitude(frame: Frame, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orientation (frame-to-ground, (nt, 3, 3)) and origin (nt, 3) of a root frame given by
    body rates, from C0 and its origin at t = 0: 4th-order Magnus steps on a fixed grid of
    ``ATTITUDE_STEP`` (cached per frame) and one partial step to each t, so the result does
    not depend on which times are asked for (relative error ~ (|omega| h)^4 / 1000)."""
    t = np.asarray(t, dtype=float)
    R_grid, x_grid = _attitude_grid(frame, float(t.max(initial=0.0)))
    k = np.clip(np.floor(t / ATTITUDE_STEP).astype(int), 0, len(R_grid) - 1)
    t0 = k * ATTITUDE_STEP
    steps, shifts = _magnus_steps(frame, t0, t - t0)
    return R_grid[k] @ steps, x_grid[k] + np.einsum("tij,tj->ti", R_grid[k], shifts)


def frame_motion(scene: Scene, name: str, t: np.ndarray,
                 states: dict | None = None) -> FrameMotion:
    """Motion of frame ``name`` (through its chain of parents) at times t; ``states`` maps
    a frame whose hinge follows from dynamics to its (theta, theta_dot, theta_ddot)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    states = states or {}
    chain = frame_chain(scene, name)
    motion = _root_motion(chain[0], t, scene.gravity, states.get(chain[0].name))
    for frame in chain[1:]:
        motion = child_motion(motion, frame.origin, frame.rotation, frame.hinge, t,
                              states.get(frame.name))
    return motion


def frame_motions(scene: Scene, t: np.ndarray, states: dict | None = None) -> dict:
    """:func:`frame_motion` of every frame at once, each from its parent's (frames come
    parents first): one chain evaluation per frame."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    states = states or {}
    out = {}
    for name, frame in scene.frames.items():
        if frame.parent == GROUND:
            out[name] = _root_motion(frame, t, scene.gravity, states.get(name))
        else:
            out[name] = child_motion(out[frame.parent], frame.origin, frame.rotation,
                                     frame.hinge, t, states.get(name))
    return out


def point_acceleration(acc_origin, omega, alpha, X, v=None, a=None) -> np.ndarray:
    """Absolute acceleration, in the moving frame's components, of a point at X (FORMULATION.md
    section 2): a_O + alpha x X + omega x (omega x X), plus 2 omega x v + a for a point moving
    at v, a relative to the frame. Broadcasts over times (rows of the motion) or points (rows
    of X); the continuum's is the UFL ``forms.absolute_acceleration``, this one the rigid
    bodies' (frames', point masses')."""
    acc = np.asarray(acc_origin, float) + cross(alpha, X) + cross(omega, cross(omega, X))
    if v is not None:
        acc = acc + 2 * cross(omega, v)
    return acc if a is None else acc + a


def not_finite_cause(t: float | None = None) -> str:
    """The one message of a prescribed motion that stops being finite (from ``t``, or at
    the time of the error when None)."""
    when = "at this time" if t is None else f"from t = {t:.6g} s"
    return (f"the prescribed motion is not finite (NaN or Inf) {when}: check the frames' "
            "expressions")


def check_finite_motion(scene: Scene) -> None:
    """An InputError (exit 2) naming the first frame whose motion (rates, accelerations and
    the 12 motion scalars, whose products overflow first) is not finite at t = 0: nothing
    can run. A motion that goes bad later is a run's numerical failure (exit 3, the output
    up to it kept)."""
    from flexdyn.errors import InputError

    states = initial_states(scene)
    for name in scene.frames:
        with np.errstate(all="ignore"):
            m = frame_motion(scene, name, np.zeros(1), states)
            values = np.hstack([m.omega, m.alpha, m.acc_origin, m.scalars()])
        if not np.isfinite(values).all():
            raise InputError(f"{scene.path}: frames.{name}",
                             "its motion is not finite at t = 0 (NaN, Inf or overflow)")


def with_applied(m: FrameMotion, panel: Panel, names: tuple, t: np.ndarray) -> tuple:
    """omega (nt, 3) and the scalars (nt, 12 + L) every reduced operator takes from a
    panel's motion m at times t: the motion's 12, then the time functions f_l(t) of its
    applied loads ``names`` (FORMULATION.md section 12)."""
    if not len(names):
        return m.omega, m.scalars()
    from flexdyn.input.attached import unit_functions

    return m.omega, np.hstack([m.scalars(), unit_functions(panel, names, t)])


def panel_motion(scene: Scene, panel: Panel, t: np.ndarray,
                 states: dict | None = None) -> FrameMotion:
    """Motion of a panel's own axes (a fixed child of its frame) at times t (``states``:
    :func:`frame_motion`)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    return child_motion(frame_motion(scene, panel.frame, t, states), panel.origin,
                        panel.rotation, None, t)


def panel_motion_in(frames: dict, panel: Panel, t: np.ndarray) -> FrameMotion:
    """:func:`panel_motion` from its frame's motion in ``frames`` (:func:`frame_motions`)."""
    return child_motion(frames[panel.frame], panel.origin, panel.rotation, None, t)


def initial_states(scene: Scene, nt: int = 1) -> dict:
    """The states of every dynamic frame at t = 0 (``frame_motion``'s ``states``): a driven
    hinge at theta0, theta_dot0, a free body at its pose and initial velocities (no
    acceleration: the run's consistent ones follow from its equations)."""
    states, zeros = {}, np.zeros(nt)
    for name, f in scene.frames.items():
        if f.is_free:
            b = f.free
            states[name] = FreeState(np.broadcast_to(f.rotation, (nt, 3, 3)),
                                     np.broadcast_to(f.origin, (nt, 3)),
                                     np.broadcast_to(b.omega0, (nt, 3)), np.zeros((nt, 3)),
                                     np.broadcast_to(b.velocity0, (nt, 3)), np.zeros((nt, 3)))
        elif f.is_dynamic:
            states[name] = (zeros + f.hinge.theta0, zeros + f.hinge.theta_dot0, zeros)
    return states


def sampled_states(scene: Scene, samples: int) -> dict:
    """States of every dynamic frame that sample its freedom (a hinge at any angle with
    rates of both signs, a free body in any attitude with any rates; fixed pseudo-random
    values): the motion scalars a dynamic frame can excite are those that are non-zero for
    some of them."""
    rng = np.random.default_rng(20)
    states = {}
    for name, f in scene.frames.items():
        if f.is_free:
            phi = rng.uniform(-np.pi, np.pi, (samples, 3))
            states[name] = FreeState(rotation_vector(phi), np.zeros((samples, 3)),
                                     *(rng.uniform(-1, 1, (samples, 3)) for _ in range(4)))
        elif f.is_dynamic:
            states[name] = (rng.uniform(0, 2 * np.pi, samples), rng.uniform(-1, 1, samples),
                            rng.uniform(-1, 1, samples))
    return states


def active_scalars(scene: Scene, panel: Panel, t_end: float, samples: int = 4001) -> tuple:
    """Names of the motion scalars not identically zero on [0, t_end] (dense sampling; a
    torque-driven hinge's by :func:`sampled_states`)."""
    t = np.linspace(0.0, t_end, samples)
    s = np.abs(panel_motion(scene, panel, t, sampled_states(scene, samples)).scalars())
    groups = [MotionScalars.ACC, MotionScalars.ALPHA, MotionScalars.PRODUCTS]
    active = np.zeros(12, dtype=bool)
    for g in groups:
        scale = s[:, g].max()
        active[g] = s[:, g].max(axis=0) > 1e-12 * scale if scale > 0 else False
    return tuple(name for name, a in zip(SCALARS, active) if a)


def motion_at(scene: Scene, panel: Panel, t, states: dict | None = None) -> np.ndarray:
    """(nt, 9 + L): the motion of the panel's axes at times t (``MotionScalars.VECTOR``;
    ``states``: :func:`frame_motion`'s), then the time functions f_l(t) of its unit applied
    loads (``input.attached.unit_names``): every full-order step's motion constants."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    m = panel_motion(scene, panel, t, states).vector()
    if not panel.applied:
        return m
    from flexdyn.input.attached import unit_functions, unit_names

    return np.hstack([m, unit_functions(panel, unit_names(panel), t)])
