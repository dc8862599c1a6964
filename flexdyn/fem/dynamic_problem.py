"""The full-order model's discrete problem: one panel's weak form (W) at the intermediate
time of the generalized-alpha method (FORMULATION.md section 3; Chung & Hulbert 1993).

The balance holds at the intermediate times,

    R(u_{n+1-af}, v_{n+1-af}, a_{n+1-am}; motion(t_{n+1-af})) = 0,
    x_{n+1-a} = (1 - a) x_{n+1} + a x_n,

with the Newmark relations

    a_{n+1} = (u_{n+1} - u_n - dt v_n) / (beta dt^2) - (1 / (2 beta) - 1) a_n,
    v_{n+1} = v_n + dt ((1 - gamma) a_n + gamma a_{n+1}).

The unknown Function is the intermediate displacement u_m = u_{n+1-af} itself, so that
``forms.residual`` (which differentiates the strain with respect to its displacement
argument) is used unchanged; u_{n+1} = (u_m - af u_n) / (1 - af). The Jacobian is
``ufl.derivative`` of that residual. Like DOLFINx's ``NonlinearProblem``, this module holds
the forms, the boundary conditions and the assembly; the iteration is
:class:`flexdyn.fem.newton.ModifiedNewton`'s.
"""

from __future__ import annotations

import numpy as np
import ufl
from petsc4py import PETSc

from flexdyn.fem import compat, forms
from flexdyn.fem.attachments import FullTerms, motion_of
from flexdyn.timestep.alpha import GeneralizedAlpha
from flexdyn.fem.modes import PanelModel
from flexdyn.kinematics.motion import MotionScalars


def newmark_update(c: GeneralizedAlpha, um, u, v, a, dt):
    """u, v, a at t_{n+1} from the intermediate displacement u_m = u_{n+1-af} (module
    docstring). Plain arithmetic, so one definition serves the UFL residual (on Functions
    and a Constant dt) and the state update (on arrays)."""
    u1 = (um - c.alpha_f * u) / (1 - c.alpha_f)
    a1 = (u1 - u - dt * v) / (c.beta * dt ** 2) - (1 / (2 * c.beta) - 1) * a
    v1 = v + dt * ((1 - c.gamma) * a + c.gamma * a1)
    return u1, v1, a1


class GeneralizedAlphaProblem:
    """R(u_m; u_n, v_n, a_n, dt, motion) = 0 of one panel and its Jacobian dR/du_m.

    State: Functions ``u``, ``v``, ``a`` at t_n (with ghosts); ``um`` is the unknown
    u_{n+1-af}; ``dt_c`` and ``motion`` are the form's constants. ``J`` is the matrix the
    Jacobian is assembled into, ``R`` the residual vector.
    """

    def __init__(self, model: PanelModel, coeffs: GeneralizedAlpha,
                 quadrature_degree: int | None = None):
        self.model, self.coeffs = model, coeffs
        self.comm, self.bcs = model.comm, model.bcs
        V, f = model.V, model.forms
        self.u, self.v, self.a = compat.function(V), compat.function(V), compat.function(V)
        self.um = compat.function(V)
        self.dt_c = compat.constant(V.mesh, 1.0)
        self.motion = f.motion
        quad = f.quad if quadrature_degree is None else forms.Quadrature.create(
            V.mesh, model.panel.mesh.order, model.panel.mesh.element, quadrature_degree)
        self.residual_form, self.jacobian_form = self._forms(quad)
        self.R = compat.create_vector(self.residual_form)
        # point masses and applied loads (FORMULATION.md section 12; fem.attachments)
        att = getattr(model, "attachments", None)
        self.attached = FullTerms(att, self.bcs, model.panel.damping.alpha) if att else None
        self.loads_now = np.zeros(0)
        self.J = self.jacobian()

    def _forms(self, quad):
        """R(u_m; u_n, v_n, a_n, dt) of (W) at the intermediate time, and dR/du_m."""
        c, f = self.coeffs, self.model.forms
        af, am = c.alpha_f, c.alpha_m
        u1, v1, a1 = newmark_update(c, self.um, self.u, self.v, self.a, self.dt_c)
        v_mid = (1 - af) * v1 + af * self.v
        a_mid = (1 - am) * a1 + am * self.a
        R = forms.residual(f.material, f.X, self.um, v_mid, a_mid, f.v, self.motion, quad)
        R = f.with_damping(R, self.um, v_mid, quad)  # Rayleigh damping (FORMULATION.md sec. 8)
        J = ufl.derivative(R, self.um, f.du)
        return compat.compile_form(R), compat.compile_form(J)

    # --- the step's data ------------------------------------------------------------------

    def set_step(self, motion: np.ndarray, dt: float) -> None:
        """The motion (``MotionScalars.VECTOR``) at t_{n+1-af} and the step dt."""
        self.set_motion(motion)
        self.dt_c.value = dt

    def set_motion(self, m: np.ndarray) -> None:
        self.motion.set(**MotionScalars.parts(m[:9]))
        self.loads_now = np.asarray(m[9:], float)

    def predict(self, dt: float) -> None:
        """u_m from the constant-acceleration predictor u_{n+1} = u_n + dt v_n + dt^2/2 a_n."""
        af = self.coeffs.alpha_f
        x = self.um.x.array
        x[:] = self.u.x.array
        x += ((1 - af) * dt) * self.v.x.array
        x += ((1 - af) * 0.5 * dt * dt) * self.a.x.array

    # --- assembly (the NonlinearProblem part) -----------------------------------------------

    def residual(self) -> PETSc.Vec:
        """R at the current u_m (clamped entries zero)."""
        compat.assemble_vector(self.residual_form, self.bcs, b=self.R)
        if self.attached:
            self.attached.add_residual(self.R, motion_of(self.motion), *self.mid_state(),
                                       self.loads_now)
        return self.R

    def mid_state(self) -> tuple:
        """u_m, v_{n+1-af}, a_{n+1-am} (owned dof arrays) at the current u_m."""
        n = compat.owned_size(self.model.V)
        um = self.um.x.array[:n]
        _, v1, a1 = newmark_update(self.coeffs, um, self.u.x.array[:n], self.v.x.array[:n],
                                   self.a.x.array[:n], self.dt_c.value)
        c = self.coeffs
        v_mid = (1 - c.alpha_f) * v1 + c.alpha_f * self.v.x.array[:n]
        a_mid = (1 - c.alpha_m) * a1 + c.alpha_m * self.a.x.array[:n]
        return um, v_mid, a_mid

    def mid_derivatives(self) -> tuple[float, float]:
        """d v_{n+1-af} / d u_m and d a_{n+1-am} / d u_m (numbers: the Newmark relations)."""
        c, dt = self.coeffs, float(self.dt_c.value)
        _, v1, a1 = newmark_update(c, 1.0, 0.0, 0.0, 0.0, dt)
        return (1 - c.alpha_f) * v1, (1 - c.alpha_m) * a1

    def jacobian(self) -> PETSc.Mat:
        """dR/du_m at the current u_m, assembled into ``J`` (1 on the clamped diagonal)."""
        if getattr(self, "J", None) is None:
            self.J = compat.assemble_matrix(self.jacobian_form, self.bcs, diagonal=1.0)
        else:
            compat.assemble_matrix_into(self.J, self.jacobian_form, self.bcs, diagonal=1.0)
        if self.attached and self.attached.att.bodies:
            self.attached.add_jacobian(self.J, motion_of(self.motion), *self.mid_derivatives())
        return self.J

    def unknown(self) -> PETSc.Vec:
        return compat.petsc_vec(self.um)

    def update_ghosts(self) -> None:
        compat.scatter_forward(self.um)

    # --- the state ------------------------------------------------------------------------

    def trial(self, dt: float):
        """u, v, a at t_{n+1} (arrays, ghosts included) from the converged u_m."""
        return newmark_update(self.coeffs, self.um.x.array, self.u.x.array, self.v.x.array,
                              self.a.x.array, dt)

    def commit(self, state) -> None:
        """Make ``state`` = (u, v, a) at t_{n+1} (from :meth:`trial`) the current one."""
        for w, x in zip((self.u, self.v, self.a), state):
            w.x.array[:] = x

    def initial_acceleration(self, motion0: np.ndarray) -> None:
        """u = v = 0 and M a0 = -R(0, 0, 0; motion(0)) (M with 1 on the clamped diagonal)."""
        f = self.model.forms
        self.set_motion(motion0)
        M = compat.assemble_matrix(compat.compile_form(f.mass()), self.bcs, diagonal=1.0)
        b = compat.assemble_vector(compat.compile_form(f.rigid_inertia()), self.bcs)
        if self.attached:
            self.attached.add_mass(M)
            zero = np.zeros(compat.owned_size(self.model.V))
            self.attached.add_residual(b, motion_of(self.motion), zero, zero, zero,
                                       self.loads_now)
        b.scale(-1.0)
        ksp = compat.linear_solver(M, self.model.V, self.model.solver, "mass",
                                   prefix="flexdyn_mass_")
        for w in (self.u, self.v, self.a, self.um):
            w.x.array[:] = 0.0
        ksp.solve(b, compat.petsc_vec(self.a))
        compat.scatter_forward(self.a)
        ksp.destroy()
        M.destroy()
        self.motion.set()
