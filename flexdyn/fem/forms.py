"""Stage 3: the physics, written once in UFL (FORMULATION.md sections 2-4).

The weak form (W) of a panel in its moving frame B,

    int rho a . v dV + int S(E(u)) : dE(u; v) dV = 0,
    a = a_O + alpha x (X + u) + omega x (omega x (X + u)) + 2 omega x u_t + u_tt,

with Green-Lagrange strain E and St Venant-Kirchhoff stress S. The full-order model
solves it; the reduced model projects its derivatives (mass, Coriolis, spin softening,
rigid-body loads, elastic and geometric stiffness) onto the modes. Nothing here is
hand-linearized: every operator is a UFL derivative of these few expressions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ufl
from ufl.algorithms import expand_derivatives

from flexdyn.fem import compat
from flexdyn.input.scene import Damping, Material
from flexdyn.input.schema import ELEMENTS  # the panel formulations (README, "Elements of thin panels")


def quadrature_degree(order: int) -> int:
    """Quadrature degree for Q``order`` hexahedra: full integration of the mass and
    linear stiffness (Gauss with order + 1 points per direction). FFCx's automatic choice
    for the Green-Lagrange terms is far higher and costs ~10x in assembly."""
    return 2 * order


def measure(mesh, order: int, degree: int | None = None) -> ufl.Measure:
    """dx with the quadrature degree of ``quadrature_degree(order)``, or ``degree``; degree 0
    leaves the choice to FFCx (the naive baseline of the benchmarks)."""
    degree = quadrature_degree(order) if degree is None else degree
    return ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": degree} if degree else {})


@dataclass(frozen=True)
class Quadrature:
    """The measures of one panel's element (FORMULATION.md section 11).

    ``dx`` integrates the inertia and every strain term but the transverse shear;
    ``shear`` integrates the transverse-shear terms E13, E23 of the stress work. For the
    ``solid`` element they are the same (full Gauss integration); for ``sri`` (selective
    reduced integration) ``shear`` has one Gauss point fewer per direction, which frees a
    thin panel's elements of shear locking: a transverse shear strain that must vanish in
    bending is asked to vanish only at the reduced points, where the element can satisfy it.
    """

    dx: ufl.Measure
    shear: ufl.Measure

    @classmethod
    def create(cls, mesh, order: int, element: str = "solid",
               degree: int | None = None) -> "Quadrature":
        """The measures of Q``order`` elements of formulation ``element`` (``degree``
        overrides the full degree; 0 leaves it to FFCx, and then ``sri`` is not reduced)."""
        if element not in ELEMENTS:
            raise ValueError(f"unknown element {element!r} (choose from {ELEMENTS})")
        dx = measure(mesh, order, degree)
        if element == "solid" or degree == 0:
            return cls(dx, dx)
        return cls(dx, measure(mesh, order, quadrature_degree(order - 1) or 1))


@dataclass
class MotionConstants:
    """The frame's motion as mesh constants (B components), changed without recompiling."""

    acc_origin: object
    omega: object
    alpha: object

    @classmethod
    def create(cls, mesh) -> "MotionConstants":
        return cls(*(compat.constant(mesh, np.zeros(3)) for _ in range(3)))

    def set(self, acc_origin=(0, 0, 0), omega=(0, 0, 0), alpha=(0, 0, 0)) -> None:
        self.acc_origin.value[:] = acc_origin
        self.omega.value[:] = omega
        self.alpha.value[:] = alpha


@dataclass
class RigidWeights:
    """Weights (w_F, w_M) of the rigid virtual displacement r = w_F + w_M x (X + u) that
    picks a component of a panel's clamp load (``clamp_load``), as mesh constants."""

    force: object
    moment: object

    @classmethod
    def create(cls, mesh) -> "RigidWeights":
        return cls(compat.constant(mesh, np.zeros(3)), compat.constant(mesh, np.zeros(3)))

    def select(self, j: int) -> None:
        """Component j of (F1, F2, F3, M1, M2, M3)."""
        e = np.eye(6)[j]
        self.force.value[:] = e[:3]
        self.moment.value[:] = e[3:]


@dataclass
class RayleighConstants:
    """alpha and beta of C = alpha M + beta K_e (FORMULATION.md section 8) as mesh constants."""

    alpha: object
    beta: object

    @classmethod
    def create(cls, mesh, damping: Damping) -> "RayleighConstants":
        return cls(compat.constant(mesh, float(damping.alpha)),
                   compat.constant(mesh, float(damping.beta)))


def lame(material: Material) -> tuple[float, float]:
    """Lame parameters (lambda, mu) of an isotropic material."""
    E, nu = material.E, material.nu
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


def green_lagrange(u):
    """E = (F^T F - I) / 2 with F = I + grad u."""
    F = ufl.Identity(3) + ufl.grad(u)
    return 0.5 * (F.T * F - ufl.Identity(3))


def strain_variation(u, v):
    """dE(u; v), the directional derivative of E at u in the direction v."""
    return ufl.derivative(green_lagrange(u), u, v)


def svk_stress(E, material: Material):
    """Second Piola-Kirchhoff stress of St Venant-Kirchhoff: lambda tr(E) I + 2 mu E."""
    lmbda, mu = lame(material)
    return lmbda * ufl.tr(E) * ufl.Identity(3) + 2 * mu * E


def transverse_shear(E):
    """The transverse-shear entries E13, E23 (with their symmetric twins) of a 3x3 tensor,
    the others zero (x3 is the panel's thickness direction)."""
    return ufl.as_matrix([[0, 0, E[0, 2]], [0, 0, E[1, 2]], [E[2, 0], E[2, 1], 0]])


def stress_work(E, dE, material: Material, quad: Quadrature):
    """int S(E) : dE dV, its transverse-shear part (S13 = 2 mu E13, S23 = 2 mu E23: the
    trace term has no shear entries) integrated on ``quad.shear`` (section 11)."""
    if quad.shear is quad.dx:
        return ufl.inner(svk_stress(E, material), dE) * quad.dx
    _, mu = lame(material)
    Es, dEs = transverse_shear(E), transverse_shear(dE)
    return (ufl.inner(svk_stress(E, material), dE - dEs) * quad.dx
            + 2 * mu * ufl.inner(Es, dEs) * quad.shear)


def absolute_acceleration(X, u, u_t, u_tt, motion: MotionConstants):
    """Acceleration of the material point X + u in B components (FORMULATION.md sec. 2)."""
    w, al, a0 = motion.omega, motion.alpha, motion.acc_origin
    r = X + u
    return a0 + ufl.cross(al, r) + ufl.cross(w, ufl.cross(w, r)) + 2 * ufl.cross(w, u_t) + u_tt


def inertia_work(material: Material, X, u, u_t, u_tt, v, motion: MotionConstants, dx):
    """int rho a . v dV."""
    return material.rho * ufl.dot(absolute_acceleration(X, u, u_t, u_tt, motion), v) * dx


def internal_work(material: Material, u, v, quad: Quadrature):
    """int S(E(u)) : dE(u; v) dV  (= int F S : grad v dV), on the element's quadrature."""
    return stress_work(green_lagrange(u), strain_variation(u, v), material, quad)


def residual(material: Material, X, u, u_t, u_tt, v, motion: MotionConstants,
             quad: Quadrature):
    """The weak form (W) with no external load."""
    return (inertia_work(material, X, u, u_t, u_tt, v, motion, quad.dx)
            + internal_work(material, u, v, quad))


def clamp_load(material: Material, X, u, u_t, u_tt, motion: MotionConstants,
               weights: RigidWeights, dx):
    """w_F . F + w_M . M_O, the load the panel puts on its frame (FORMULATION.md section 7):
    F = -int rho a dV, M_O = -int (X + u) x rho a dV, i.e. minus the inertia work of (W) in
    the rigid virtual displacement r = w_F + w_M x (X + u). (The internal work vanishes in
    it: S is symmetric and grad r = w_M x F.) With gravity in the motion's a_O this is
    -int rho (a - g) dV: the panel's weight is included."""
    r = weights.force + ufl.cross(weights.moment, X + u)
    return -inertia_work(material, X, u, u_t, u_tt, r, motion, dx)


def at_rest(form, u0, du, w):
    """The bilinear ``form`` (derivatives expanded) applied to the field w in place of its
    trial function du, with the zero Function u0 replaced by the zero vector: a
    linearization about u = 0 that keeps neither u0 nor du in the compiled form."""
    return ufl.replace(expand_derivatives(form), {u0: ufl.as_vector((0.0, 0.0, 0.0)), du: w})


@dataclass
class PanelForms:
    """UFL forms of one panel, built once from (W).

    ``u0``, ``u0_t``, ``u0_tt`` are zero Functions: derivatives taken at them linearize (W)
    about the undeformed state without writing a second, linear copy of the physics.
    """

    V: object
    quad: Quadrature
    material: Material
    X: object
    motion: MotionConstants
    u0: object
    u0_t: object
    u0_tt: object
    v: object
    du: object
    weights: RigidWeights
    damping: RayleighConstants | None

    @classmethod
    def create(cls, V, material: Material, order: int, element: str = "solid",
               damping: Damping | None = None) -> "PanelForms":
        mesh = V.mesh
        return cls(V=V, quad=Quadrature.create(mesh, order, element), material=material,
                   X=ufl.SpatialCoordinate(mesh), motion=MotionConstants.create(mesh),
                   u0=compat.function(V), u0_t=compat.function(V), u0_tt=compat.function(V),
                   v=ufl.TestFunction(V), du=ufl.TrialFunction(V),
                   weights=RigidWeights.create(mesh),
                   damping=RayleighConstants.create(mesh, damping) if damping else None)

    @property
    def dx(self) -> ufl.Measure:
        """The full measure (inertia, loads)."""
        return self.quad.dx

    def _inertia(self):
        return inertia_work(self.material, self.X, self.u0, self.u0_t, self.u0_tt, self.v,
                            self.motion, self.dx)

    def elastic_stiffness(self):
        """K_e: derivative of the internal work at u = 0."""
        return ufl.derivative(internal_work(self.material, self.u0, self.v, self.quad), self.u0,
                              self.du)

    def mass(self):
        """M: derivative of the inertia with respect to u_tt."""
        return ufl.derivative(self._inertia(), self.u0_tt, self.du)

    def inertia_stiffness(self):
        """d(inertia)/du = int rho v . (alpha x du + omega x (omega x du)); depends on the
        motion constants (set them to unit cases to get K_alpha and K_omega pieces)."""
        return ufl.derivative(self._inertia(), self.u0, self.du)

    def inertia_damping(self):
        """d(inertia)/du_t = int rho v . (2 omega x du): the Coriolis operator."""
        return ufl.derivative(self._inertia(), self.u0_t, self.du)

    def rigid_inertia(self):
        """int rho v . (a_O + alpha x X + omega x (omega x X)): the inertia of the
        undeformed panel, i.e. (W) at u = 0 (its negative is the modal load)."""
        return self._inertia()

    def damping_work(self, u, u_t, v=None, quad=None):
        """Rayleigh damping work at displacement u and velocity u_t (FORMULATION.md sec. 8),
        alpha int rho u_t . v dV + beta int S(E_dot) : dE(u; v) dV, None without damping.

        The first term is M u_t (the inertia's derivative in u_tt). The second is the
        St Venant-Kirchhoff stress of the Green-Lagrange strain rate E_dot = dE(u; u_t), a
        Kelvin-Voigt viscous stress: at rest it is exactly K_e u_t (so C = alpha M + beta K_e
        and the reduced models' modal ratios hold), and unlike K_e u_t itself it does not
        dissipate in rigid rotations: K_e u_t would see the foreshortening of a bent panel as
        axial strain rate, with its axial stiffness (for a 1 m x 5 mm strip bent by 25 mm
        that doubles the first mode's damping)."""
        if self.damping is None:
            return None
        v, quad = self.v if v is None else v, self.quad if quad is None else quad
        inertia = inertia_work(self.material, self.X, self.u0, self.u0_t, self.u0_tt, v,
                               self.motion, quad.dx)
        mass = at_rest(ufl.derivative(inertia, self.u0_tt, self.du), self.u0, self.du, u_t)
        rate = ufl.replace(expand_derivatives(strain_variation(u, self.du)), {self.du: u_t})
        viscous = stress_work(rate, strain_variation(u, v), self.material, quad)
        return self.damping.alpha * mass + self.damping.beta * viscous

    def with_damping(self, form, u, u_t, quad=None):
        """``form`` plus the damping work at (u, u_t) (unchanged without damping)."""
        work = self.damping_work(u, u_t, quad=quad)
        return form if work is None else form + work

    def small_strain(self, w):
        """dE(0; w): the Green-Lagrange strain's variation at rest in the direction w (the
        linear strain sym grad w, derived here rather than written again)."""
        return at_rest(strain_variation(self.u0, self.du), self.u0, self.du, w)

    def clamp_load(self):
        """``clamp_load`` at the undeformed state u0 (a functional: the rigid-body loads)."""
        return clamp_load(self.material, self.X, self.u0, self.u0_t, self.u0_tt, self.motion,
                          self.weights, self.dx)

    def clamp_load_derivatives(self):
        """Derivatives of ``clamp_load`` in u, u_t and u_tt at rest, in the direction of the
        test function: the load's modal participation (linear in q, q_dot, q_ddot)."""
        J = self.clamp_load()
        return tuple(ufl.derivative(J, w, self.v) for w in (self.u0, self.u0_t, self.u0_tt))

    def geometric_stiffness(self, u_static):
        """int S_c : d2E(du, v) dV, the stress of a static solution u_c acting on the
        second variation of E (= sigma_c : grad du^T grad v, sym.)."""
        strain = ufl.derivative(green_lagrange(self.u0), self.u0, u_static)
        second = ufl.derivative(strain_variation(self.u0, self.v), self.u0, self.du)
        return stress_work(strain, second, self.material, self.quad)
