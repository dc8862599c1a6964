"""The full model's angular momentum and energy of a panel (FORMULATION.md section 10,
checks), as UFL functionals of its field, for the history columns ``system.H1..3`` and
``system.energy`` of a run with a dynamic frame (``kinematics.momentum`` sums the frames'
rigid bodies and writes the same columns for the reduced models).

With r = X + u, the absolute velocity v_a = V_O + omega x r + u_t (panel components):
P = int rho v_a, H_O = int rho r x v_a, T = 1/2 int rho |v_a|^2, the strain energy
1/2 int S(E) : E on the element's quadrature (the internal force's, so that it is the
potential of the force the steps use), and gravity's -g . (m r_O + R int rho r); point
masses (FORMULATION.md section 12) add the same sums over their points. Applied loads have
no potential here: the energy changes by their work, the momentum by their moment.
"""

from __future__ import annotations

import numpy as np
import ufl

from flexdyn.fem import compat, forms


class PanelInvariants:
    """The functionals of one full-order panel (module docstring)."""

    def __init__(self, stepper):
        model = stepper.model
        f = model.forms
        mesh = model.V.mesh
        self.comm, self.panel = model.comm, model.panel
        self.omega, self.velocity = compat.constant(mesh, np.zeros(3)), compat.constant(
            mesh, np.zeros(3))
        rho, u, u_t = f.material.rho, stepper.u, stepper.v
        r = f.X + u
        v_a = self.velocity + ufl.cross(self.omega, r) + u_t
        e = [ufl.as_vector(np.eye(3)[k].tolist()) for k in range(3)]
        dx = f.dx
        self.P = [compat.compile_form(rho * ufl.dot(v_a, ek) * dx) for ek in e]
        self.H = [compat.compile_form(rho * ufl.dot(ufl.cross(r, v_a), ek) * dx) for ek in e]
        self.S = [compat.compile_form(rho * ufl.dot(r, ek) * dx) for ek in e]
        self.mass = compat.compile_form(rho * dx)
        self.T = compat.compile_form(0.5 * rho * ufl.dot(v_a, v_a) * dx)
        E = forms.green_lagrange(u)
        self.strain = compat.compile_form(0.5 * forms.stress_work(E, E, f.material, f.quad))
        att = stepper.problem.attached
        self.bodies = att.att.bodies if att else []          # point masses (section 12)
        self.stepper, self.n = stepper, compat.owned_size(model.V)

    def _scalar(self, form) -> float:
        return compat.assemble_scalar(form, self.comm)

    def values(self, motion, gravity) -> np.ndarray:
        """(4,) H (ground components, about the ground origin) and E of the panel at the
        stepper's state for its motion (``motion.FrameMotion`` of one time)."""
        self.omega.value[:] = motion.omega[0]
        self.velocity.value[:] = motion.velocity[0]
        R, r_O = motion.rotation[0], motion.position[0]
        P, H_O, T, m, S = self._masses(motion.omega[0], motion.velocity[0])
        P = R @ (P + np.array([self._scalar(F) for F in self.P]))
        H = R @ (H_O + np.array([self._scalar(F) for F in self.H])) + np.cross(r_O, P)
        first = (m + self._scalar(self.mass)) * r_O + R @ (
            S + np.array([self._scalar(F) for F in self.S]))
        energy = (T + self._scalar(self.T) + self._scalar(self.strain)
                  - first @ np.asarray(gravity, float))
        return np.concatenate([H, [energy]])

    def _masses(self, omega, velocity) -> tuple:
        """The point masses' P, H_O, T, mass and first moment (panel components): their
        points r_p = X_p + u_p moving with their regions (``attachments.RigidBody``)."""
        P, H, S, T, m = np.zeros(3), np.zeros(3), np.zeros(3), 0.0, 0.0
        u, v = (f.x.array[:self.n] for f in (self.stepper.u, self.stepper.v))
        for body in self.bodies:
            y, y_t = body.region.values_of(u), body.region.values_of(v)
            r = body.points + body.Ws @ y
            v_a = velocity + np.cross(omega, r) + body.Ws @ y_t
            w = body.weights
            P, H, S = P + w @ v_a, H + w @ np.cross(r, v_a), S + w @ r
            T, m = T + 0.5 * w @ (v_a * v_a).sum(1), m + w.sum()
        return P, H, T, m, S
