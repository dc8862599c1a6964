"""The full-order model under a torque-driven hinge (FORMULATION.md section 10): the hinge's
angular acceleration bordered onto the finite-element systems of the panels it carries.

Each step solves, for the unknowns u_m of every panel (``dynamic_problem``) and the hinge's
z = theta_ddot_{n+1} (theta, theta_dot from it by the Newmark relations, the motion of
every panel at t_{n+1-alpha_f} from them through the frame tree),

    R_p(u_m, z) = 0                                  (each panel's (W), clamped)
    g(u, z) = sum_p w_p . y_p + T_rigid(z) - tau(t, theta, theta_dot) = 0

with y_p = -int rho (a - g) [1; (X + u) x] dV the panel's load on its frame
(``forms.clamp_load``, with the mass-proportional damping force alpha rho u_t like the
acceleration), w_p its weights in the drive torque (``loads.torque_weights``) and T_rigid
the frames' rigid bodies' share (``loads.drive_torques`` without panels). Modified Newton on
the bordered system by its Schur complement, with the factorization each panel's step
already has: J_p x1_p = -R_p, J_p x2_p = dR_p/dz, dz = -(g + sum c_p . x1_p) /
(dg/dz - sum c_p . x2_p), du_p = x1_p - x2_p dz (one extra back-substitution per panel
per Jacobian), c_p = dg/du_m assembled from the derivative of the load functional,
dR_p/dz and dg/dz by a difference in z (R and g are affine in z's acceleration and
quadratic in its rate). Fixed steps; the outputs' theta_ddot is the consistent one (the
hinge's equation at the output's u, v, with each panel's acceleration from (W)).
"""

from __future__ import annotations

import math

import numpy as np
import ufl

from flexdyn.errors import NumericalError
from flexdyn.fem import compat, forms
from flexdyn.fem.dynamic_problem import motion_at, newmark_update
from flexdyn.fem.newton import NewtonFailure
from flexdyn.kinematics import loads
from flexdyn.kinematics.carrier import CarrierGroup


class LoadFunctional:
    """w . y of one panel (module docstring) at its step's intermediate state, its
    derivative in u_m, and the same functional at the state (u, v, a) of the time t_n."""

    def __init__(self, stepper):
        p, model = stepper.problem, stepper.model
        f, c = model.forms, stepper.coeffs
        self.stepper, self.problem, self.bcs = stepper, p, model.bcs
        self.weights = forms.RigidWeights.create(model.V.mesh)
        alpha = model.panel.damping.alpha
        _, v1, a1 = newmark_update(c, p.um, p.u, p.v, p.a, p.dt_c)
        v_mid = (1 - c.alpha_f) * v1 + c.alpha_f * p.v
        a_mid = (1 - c.alpha_m) * a1 + c.alpha_m * p.a
        step = forms.clamp_load(f.material, f.X, p.um, v_mid, a_mid + alpha * v_mid, p.motion,
                                self.weights, f.dx)
        state = forms.clamp_load(f.material, f.X, p.u, p.v, p.a + alpha * p.v, p.motion,
                                 self.weights, f.dx)
        self.step_form = compat.compile_form(step)
        self.grad_form = compat.compile_form(ufl.derivative(step, p.um, f.v))
        self.state_form = compat.compile_form(state)
        self.grad = compat.create_vector(self.grad_form)

    def set_weights(self, w: np.ndarray) -> None:
        self.weights.force.value[:] = w[:3]
        self.weights.moment.value[:] = w[3:]

    def value(self, at_state: bool = False) -> float:
        form = self.state_form if at_state else self.step_form
        return compat.assemble_scalar(form, self.problem.comm)

    def gradient(self):
        """dg/du_m (clamped entries zero), a PETSc vector."""
        with self.grad.localForm() as local:
            local.set(0.0)
        compat.assemble_vector(self.grad_form, [], b=self.grad)
        compat.zero_constrained(self.grad, self.bcs)
        return self.grad


class CarrierStepper:
    """Fixed steps of a torque-driven hinge and the full-order panels it carries (module
    docstring). ``state`` is the hinge's (theta, theta_dot, a) of generalized-alpha."""

    def __init__(self, scene, group: CarrierGroup, steppers: dict, coeffs):
        self.scene, self.group, self.coeffs = scene, group, coeffs
        self.frame = group.frame
        self.hinge = scene.frames[group.frame].hinge
        self.steppers = {p: steppers[p] for p in group.panels}
        self.loads = {p: LoadFunctional(st) for p, st in self.steppers.items()}
        self.state = np.array([self.hinge.theta0, self.hinge.theta_dot0, 0.0])
        self.settings = next(iter(self.steppers.values())).settings
        self.schur, self._dt = None, None   # the bordered Jacobian's pieces and its step

    # --- the hinge's share ---------------------------------------------------------------

    def _states(self, theta, rate, acc) -> dict:
        return {self.frame: (np.array([theta]), np.array([rate]), np.array([acc]))}

    def _set_motion(self, t: float, states: dict, dt: float | None) -> None:
        """Every panel's motion constants at time t for the hinge's state, and their
        torque weights."""
        kin = loads.LoadKinematics.create(self.scene, np.array([t]), states=states)
        for name, st in self.steppers.items():
            panel = self.scene.panels[name]
            m = motion_at(self.scene, panel, t, states)[0]
            if dt is None:
                st.problem.set_motion(m)
            else:
                st.problem.set_step(m, dt)
            self.loads[name].set_weights(loads.torque_weights(self.scene, kin, self.frame, panel))
        self._kin = kin

    def _g(self, t: float, states: dict, at_state: bool = False) -> float:
        """The hinge's equation's residual at the current motion (:meth:`_set_motion`)."""
        rigid = loads.drive_torques(self.scene, self._kin, {})[self.frame][0]
        theta, rate = states[self.frame][0][0], states[self.frame][1][0]
        tau = float(self.hinge.torque.partials(t, theta, rate)[0])
        if not math.isfinite(tau):
            raise NewtonFailure(f"the torque of hinge {self.frame} is not finite (NaN or Inf) "
                                f"at theta = {theta:.6g} rad")
        return sum(f.value(at_state) for f in self.loads.values()) + rigid - tau

    # --- the start ------------------------------------------------------------------------

    def initial_acceleration(self) -> None:
        """Consistent accelerations at t = 0 (u = v = 0): each panel's M a = -R(z) and the
        hinge's equation, affine in z = theta_ddot(0): solved from two trial values."""
        th, thd, _ = self.state
        values = []
        for z in (0.0, 1.0):
            states = self._states(th, thd, z)
            self._set_motion(0.0, states, None)
            for name, st in self.steppers.items():
                st.initial_acceleration(motion_at(self.scene, st.panel, 0.0, states)[0])
            self._set_motion(0.0, states, None)
            values.append(self._g(0.0, states, at_state=True))
        z = -values[0] / (values[1] - values[0])
        states = self._states(th, thd, z)
        for name, st in self.steppers.items():
            st.initial_acceleration(motion_at(self.scene, st.panel, 0.0, states)[0])
        self.state[2] = z

    # --- a step ---------------------------------------------------------------------------

    def _hinge_at(self, z: float, dt: float) -> tuple:
        """(theta, theta_dot) at t_{n+1} and the states at t_{n+1-alpha_f} for z."""
        c = self.coeffs
        th, thd, a = self.state
        th1 = th + dt * thd + dt * dt * ((0.5 - c.beta) * a + c.beta * z)
        thd1 = thd + dt * ((1 - c.gamma) * a + c.gamma * z)
        mid = ((1 - c.alpha_f) * th1 + c.alpha_f * th, (1 - c.alpha_f) * thd1 + c.alpha_f * thd,
               (1 - c.alpha_m) * z + c.alpha_m * a)
        return th1, thd1, self._states(*mid)

    def _evaluate(self, t_m: float, z: float, dt: float) -> tuple:
        """Residuals (copies) of every panel and the hinge's g at z."""
        states = self._hinge_at(z, dt)[2]
        self._set_motion(t_m, states, dt)
        R = {n: st.problem.residual().copy() for n, st in self.steppers.items()}
        return R, self._g(t_m, states)

    def _border(self, t_m: float, z: float, dt: float, R: dict, g: float) -> None:
        """Factorize each panel's Jacobian and form the Schur complement's pieces at z."""
        for st in self.steppers.values():
            st.newton.factorize(np.zeros(9), dt)
        c = {n: f.gradient().copy() for n, f in self.loads.items()}
        dz = 1e-6 * max(1.0, abs(z))
        Rp, gp = self._evaluate(t_m, z + dz, dt)
        x2, schur = {}, (gp - g) / dz
        for n, st in self.steppers.items():
            b = Rp[n]
            b.axpy(-1.0, R[n])
            b.scale(1.0 / dz)
            x2[n] = b.duplicate()
            st.newton.ksp.solve(b, x2[n])
            schur -= c[n].dot(x2[n])
        self._evaluate(t_m, z, dt)          # back to the motion of z
        self.schur, self._dt = (c, x2, schur), dt

    def step(self, t: float, dt: float) -> None:
        """Advance every panel and the hinge from t to t + dt; NewtonFailure if it fails."""
        s = self.settings
        t_m = t + (1 - self.coeffs.alpha_f) * dt
        for st in self.steppers.values():
            st.problem.predict(dt)
        z = self.state[2]
        refresh, previous, on_this = self.schur is None or self._dt != dt, None, 0
        for _ in range(s.max_iterations):
            R, g = self._evaluate(t_m, z, dt)
            if refresh:
                self._border(t_m, z, dt, R, g)
                refresh, previous, on_this = False, None, 0
            c, x2, schur = self.schur
            x1 = {}
            for n, st in self.steppers.items():
                R[n].scale(-1.0)
                x1[n] = R[n].duplicate()
                st.newton.ksp.solve(R[n], x1[n])
            dz = -(g + sum(c[n].dot(x1[n]) for n in x1)) / schur
            converged, worst = True, 0.0
            for n, st in self.steppers.items():
                x1[n].axpy(-dz, x2[n])
                x = st.problem.unknown()
                x.axpy(1.0, x1[n])
                st.problem.update_ghosts()
                du, u = x1[n].norm(), x.norm()
                if not (math.isfinite(du) and math.isfinite(u)):
                    raise NewtonFailure("non-finite iterate")
                converged &= du <= s.rtol * u + st.newton.atol
                worst = max(worst, du / max(s.rtol * u + st.newton.atol, 1e-300))
            z += dz
            on_this += 1
            for st in self.steppers.values():
                st.stats.iterations += 1
            if not math.isfinite(z):
                raise NewtonFailure("non-finite hinge acceleration")
            if converged and abs(dz) * self.coeffs.beta * dt * dt <= s.rtol * max(
                    abs(self.state[0]), 1.0):
                self._commit(z, dt)
                return
            refresh = ((previous is not None and worst > s.refactor_ratio * previous)
                       or on_this >= s.refactor_after)
            previous = worst
        raise NewtonFailure(f"{s.max_iterations} iterations of the bordered system")

    def _commit(self, z: float, dt: float) -> None:
        th1, thd1, _ = self._hinge_at(z, dt)
        for st in self.steppers.values():
            st.problem.commit(st.problem.trial(dt))
            st.stats.accepted(dt)
        self.state[:] = th1, thd1, z

    def advance(self, t: float, dt: float) -> None:
        """:meth:`step`, its failure a NumericalError naming the panels, time and cause."""
        try:
            self.step(t, dt)
        except NewtonFailure as exc:
            raise NumericalError(", ".join(self.group.panels), t,
                                 f"{exc} (the panels coupled through hinge {self.frame})") \
                from None

    # --- outputs --------------------------------------------------------------------------

    def consistent_state(self, t: float) -> tuple[float, float, float]:
        """(theta, theta_dot, theta_ddot) at t with theta_ddot from the hinge's equation at
        the panels' u, v and the accelerations (W) gives them (``loads.ClampReaction``)."""
        th, thd, _ = self.state
        values = []
        for z in (0.0, 1.0):
            values.append(self._required(t, self._states(th, thd, z)))
        tau = float(self.hinge.torque.partials(t, th, thd)[0])
        z = (tau - values[0]) / (values[1] - values[0])
        return th, thd, z

    def _required(self, t: float, states: dict) -> float:
        """The drive torque the panels' reactions need at t for the hinge's state."""
        kin = loads.LoadKinematics.create(self.scene, np.array([t]), True, states)
        y = {n: loads.panel_to_frame(self.scene.panels[n], self.reactions[n].loads(
            kin.panels[n][0])[None, :]) for n in self.steppers}
        return float(loads.drive_torques(self.scene, kin, y)[self.frame][0])

    def attach_reactions(self, reactions: dict) -> None:
        """The panels' ``loads.ClampReaction`` (for :meth:`consistent_state`)."""
        self.reactions = {n: reactions[n] for n in self.steppers}
