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
quadratic in its rate). A panel's point masses and applied loads add their share to y_p
(``full_loads.AttachedLoad``). Fixed steps (:class:`CarrierStepper`) or error-controlled
ones (:class:`AdaptiveCarrierStepper`); the outputs' theta_ddot is the consistent one (the
hinge's equation at the output's u, v, with each panel's acceleration from (W)). What a
checkpoint needs to go on bit for bit: :meth:`CarrierStepper.checkpoint_state`.
"""

from __future__ import annotations

import copy
import math
from contextlib import ExitStack, contextmanager

import numpy as np
import ufl

from flexdyn.errors import NumericalError
from flexdyn.fem import compat, forms
from flexdyn.fem.dynamic_problem import newmark_update
from flexdyn.kinematics.motion import motion_at
from flexdyn.fem.newton import NewtonFailure
from flexdyn.kinematics import loads
from flexdyn.kinematics.carrier import CarrierGroup
from flexdyn.kinematics.carrier_equations import coordinates, load_weights
from flexdyn.models.full_loads import AttachedLoad
from flexdyn.timestep.control import carrier_atol, default_atol, newton_noise
from flexdyn.timestep.coupled import step_ratio
from flexdyn.timestep.hermite import hermite_into
from flexdyn.timestep.reuse import refresh_due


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
        self.attached = AttachedLoad(p) if p.attached else None   # masses, applied loads
        self.w = np.zeros(6)

    def set_weights(self, w: np.ndarray) -> None:
        self.w = np.asarray(w, float)
        self.weights.force.value[:] = w[:3]
        self.weights.moment.value[:] = w[3:]

    def _state(self) -> tuple:
        """u, v, a at t_n (owned arrays)."""
        n = compat.owned_size(self.problem.model.V)
        return tuple(f.x.array[:n] for f in (self.problem.u, self.problem.v, self.problem.a))

    def value(self, at_state: bool = False) -> float:
        form = self.state_form if at_state else self.step_form
        value = compat.assemble_scalar(form, self.problem.comm)
        if self.attached:
            fields = self._state() if at_state else self.problem.mid_state()
            value += self.attached.value(fields, self.w)
        return value

    def gradient(self):
        """dg/du_m (clamped entries zero), a PETSc vector."""
        with self.grad.localForm() as local:
            local.set(0.0)
        compat.assemble_vector(self.grad_form, [], b=self.grad)
        if self.attached:
            self.attached.add_gradient(self.grad, self.problem.mid_state(), self.w,
                                       *self.problem.mid_derivatives())
        compat.zero_constrained(self.grad, self.bcs)
        return self.grad


class CarrierStepper:
    """Fixed steps of a dynamic frame and the full-order panels it carries (module
    docstring). ``state`` is the frame's coordinates (d, v, a) of generalized-alpha."""

    def __init__(self, scene, group: CarrierGroup, steppers: dict, coeffs):
        self.scene, self.group, self.coeffs = scene, group, coeffs
        self.frame = group.frame
        self.coord = coordinates(scene, group.frame)
        self.k = self.coord.size
        self.steppers = {p: steppers[p] for p in group.panels}
        self.loads = {p: LoadFunctional(st) for p, st in self.steppers.items()}
        d0, v0 = self.coord.initial()
        self.state = [d0, v0, np.zeros(self.k)]
        self.settings = next(iter(self.steppers.values())).settings
        self.schur, self._dt = None, None   # the bordered Jacobian's pieces and its step
        self.reactions: dict = {}

    # --- the frame's equations -------------------------------------------------------------

    def _set_motion(self, t: float, states: dict, dt: float | None) -> None:
        """Every panel's motion constants at time t for the frame's state, and the weights
        of its loads in the frame's equations (-E^T T_p)."""
        kin = loads.LoadKinematics.create(self.scene, np.array([t]), states=states)
        self._weights, self._motions = {}, {}
        for name, st in self.steppers.items():
            panel = self.scene.panels[name]
            m = self._motions[name] = motion_at(self.scene, panel, t, states)[0]
            if dt is None:
                st.problem.set_motion(m)
            else:
                st.problem.set_step(m, dt)
            self._weights[name] = load_weights(self.coord, self.scene, kin, panel)
        self._kin = kin

    def _g(self, t: float, x, v, at_state: bool = False) -> np.ndarray:
        """The frame's equations' residual (k,) at the current motion (:meth:`_set_motion`)."""
        rigid = -self.coord.E.T @ loads.frame_loads(self.scene, self._kin, {})[self.frame][0]
        try:
            applied = self.coord.applied(t, x, v)[0]
        except FloatingPointError as exc:
            raise NewtonFailure(str(exc)) from None
        g = rigid - applied
        for name, f in self.loads.items():
            for i, w in enumerate(self._weights[name]):
                f.set_weights(w)
                g[i] += f.value(at_state)
        return g

    def _gradients(self) -> dict:
        """dg/du_m (k PETSc vectors per panel) at the current motion."""
        out = {}
        for name, f in self.loads.items():
            out[name] = []
            for w in self._weights[name]:
                f.set_weights(w)
                out[name].append(f.gradient().copy())
        return out

    # --- the start ------------------------------------------------------------------------

    def _start_residual(self, z) -> np.ndarray:
        d, v, _ = self.state
        states = self.coord.states(d, v, z)
        self._set_motion(0.0, states, None)
        for st in self.steppers.values():
            st.initial_acceleration(motion_at(self.scene, st.panel, 0.0, states)[0])
        self._set_motion(0.0, states, None)
        return self._g(0.0, d, v, at_state=True)

    def initial_acceleration(self) -> None:
        """Consistent accelerations at t = 0 (u = v = 0): each panel's M a = -R(z) and the
        frame's equations, affine in its accelerations z: solved from k + 1 trial values."""
        z = _affine_root(self._start_residual, self.k)
        self._start_residual(z)
        self.state[2] = z

    # --- a step ---------------------------------------------------------------------------

    def _at(self, z, dt: float) -> tuple:
        """(d1, v1) at t_{n+1} and the mid-step (d, v, a) for the accelerations z."""
        c = self.coeffs
        d, v, a = self.state
        d1 = d + dt * v + dt * dt * ((0.5 - c.beta) * a + c.beta * z)
        v1 = v + dt * ((1 - c.gamma) * a + c.gamma * z)
        mid = ((1 - c.alpha_f) * d1 + c.alpha_f * d, (1 - c.alpha_f) * v1 + c.alpha_f * v,
               (1 - c.alpha_m) * z + c.alpha_m * a)
        return d1, v1, mid

    def _evaluate(self, t_m: float, z, dt: float) -> tuple:
        """Residuals (copies) of every panel and the frame's g at z."""
        mid = self._at(z, dt)[2]
        self._set_motion(t_m, self.coord.states(*mid), dt)
        R = {n: st.problem.residual().copy() for n, st in self.steppers.items()}
        return R, self._g(t_m, mid[0], mid[1])

    def _border(self, t_m: float, z, dt: float, R: dict, g) -> None:
        """Factorize each panel's Jacobian and form the Schur complement's pieces at z."""
        for n, st in self.steppers.items():   # at the motion of z (a checkpoint's restore)
            st.newton.factorize(self._motions[n], dt)
        c = self._gradients()
        S = np.empty((self.k, self.k))
        x2 = {n: [] for n in self.steppers}
        for j in range(self.k):
            dz = 1e-6 * max(1.0, abs(z[j]))
            zp = z.copy()
            zp[j] += dz
            Rp, gp = self._evaluate(t_m, zp, dt)
            S[:, j] = (gp - g) / dz
            for n, st in self.steppers.items():
                b = Rp[n]
                b.axpy(-1.0, R[n])
                b.scale(1.0 / dz)
                x = b.duplicate()
                st.newton.linear_solve(b, x)
                x2[n].append(x)
                for i in range(self.k):
                    S[i, j] -= c[n][i].dot(x)
        self._set_motion(t_m, self.coord.states(*self._at(z, dt)[2]), dt)   # back to z's
        self.schur, self._dt = (c, x2, S), dt

    def step(self, t: float, dt: float) -> None:
        """Advance every panel and the frame from t to t + dt; NewtonFailure if it fails."""
        self._commit(self._solve(t, dt), dt)

    def _solve(self, t: float, dt: float) -> np.ndarray:
        """The bordered Newton iteration of the step t -> t + dt: the frame's accelerations
        z at t + dt (every panel's unknown u_m converged; nothing committed) and the last
        increments (``increments``: the panels' ||du||, the frame's coordinates');
        NewtonFailure if it fails."""
        s = self.settings
        t_m = t + (1 - self.coeffs.alpha_f) * dt
        for st in self.steppers.values():
            st.problem.predict(dt)
        z = self.state[2].copy()
        refresh, previous, on_this = self.schur is None or self._dt != dt, 0.0, 0
        for _ in range(s.max_iterations):
            R, g = self._evaluate(t_m, z, dt)
            if refresh:
                self._border(t_m, z, dt, R, g)
                refresh, previous, on_this = False, 0.0, 0
            c, x2, S = self.schur
            x1, rhs = {}, -g.copy()
            for n, st in self.steppers.items():
                R[n].scale(-1.0)
                x1[n] = R[n].duplicate()
                st.newton.linear_solve(R[n], x1[n])
                rhs -= np.array([ci.dot(x1[n]) for ci in c[n]])
            dz = np.linalg.solve(S, rhs)
            converged, worst = True, 0.0
            for n, st in self.steppers.items():
                for j in range(self.k):
                    x1[n].axpy(-dz[j], x2[n][j])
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
            if not np.isfinite(z).all():
                raise NewtonFailure("non-finite accelerations of the carrier")
            size = np.abs(dz).max() * self.coeffs.beta * dt * dt
            if converged and size <= s.rtol * max(np.abs(self.state[0]).max(), 1.0):
                self.increments = (math.sqrt(sum(x.norm() ** 2 for x in x1.values())),
                                   float(np.linalg.norm(dz)) * self.coeffs.beta * dt * dt)
                return z
            # the one refresh rule, on the worst increment in units of its tolerance
            refresh = refresh_due(worst, previous, 1.0, on_this, s.refactor_ratio,
                                  s.refactor_after)
            previous = worst
        raise NewtonFailure(f"{s.max_iterations} iterations of the bordered system")

    def _commit(self, z, dt: float) -> None:
        for st in self.steppers.values():
            st.problem.commit(st.problem.trial(dt))
            st.stats.accepted(dt)
        self._commit_frame(z, dt)

    def _commit_frame(self, z, dt: float) -> None:
        d1, v1, _ = self._at(z, dt)
        self.coord.accept(d1)
        self.state = [d1, v1, z]

    def advance(self, t: float, dt: float) -> None:
        """:meth:`step`, its failure a NumericalError naming the panels, time and cause."""
        try:
            self.step(t, dt)
        except NewtonFailure as exc:
            raise NumericalError(", ".join(self.group.panels), t,
                                 f"{exc} (the panels coupled through frame {self.frame})") \
                from None

    # --- checkpoint state -----------------------------------------------------------------

    def checkpoint_state(self) -> tuple[dict, dict]:
        """(meta, {panel: {key: owned array}}): the frame's state and attitude reference,
        the Schur complement in use (S, its dt; each panel's c_i and x2_j): with the
        panels' states and Jacobians (``PanelStepper.owned_state``) what ``--resume``
        needs to go on bit for bit."""
        meta = {"state": [x.tolist() for x in self.state],
                "reference": {k: np.asarray(getattr(self.coord, k)).tolist()
                              for k in REFERENCE if hasattr(self.coord, k)},
                "schur_dt": self._dt, "S": None}
        arrays = {}
        if self.schur is not None:
            c, x2, S = self.schur
            meta["S"] = S.tolist()
            n = {p: compat.owned_size(st.model.V) for p, st in self.steppers.items()}
            arrays = {p: {**{f"carrier_c{i}": v.array[:n[p]].copy() for i, v in enumerate(c[p])},
                          **{f"carrier_x{j}": v.array[:n[p]].copy() for j, v in enumerate(x2[p])}}
                      for p in self.steppers}
        return meta, arrays

    def schur_keys(self, meta: dict) -> list:
        """The array keys :meth:`checkpoint_state` wrote per panel for this ``meta``."""
        if meta.get("S") is None:
            return []
        return [f"carrier_c{i}" for i in range(self.k)] + [f"carrier_x{j}" for j in range(self.k)]

    def load_checkpoint_state(self, meta: dict, arrays: dict) -> None:
        """The inverse of :meth:`checkpoint_state` (``arrays``: this rank's owned parts)."""
        self.state = [np.array(x, float) for x in meta["state"]]
        for k, value in meta["reference"].items():
            setattr(self.coord, k, np.array(value, float))
        if meta["S"] is None:
            self.schur, self._dt = None, None
            return
        vectors = {}
        for p, st in self.steppers.items():
            vectors[p] = []
            for key in self.schur_keys(meta):
                v = st.problem.R.duplicate()
                v.set(0.0)
                v.array = arrays[p][key]
                vectors[p].append(v)
        c = {p: v[:self.k] for p, v in vectors.items()}
        x2 = {p: v[self.k:] for p, v in vectors.items()}
        self.schur, self._dt = (c, x2, np.array(meta["S"], float)), float(meta["schur_dt"])

    # --- outputs --------------------------------------------------------------------------

    def attach_reactions(self, reactions: dict) -> None:
        """The panels' ``full_loads.ClampReaction`` (for :meth:`output`)."""
        self.reactions = {n: reactions[n] for n in self.steppers}

    def _required(self, t: float, z) -> np.ndarray:
        """The frame's equations at t with the panels' reactions for the accelerations z."""
        d, v, _ = self.state
        states = self.coord.states(d, v, z)
        kin = loads.LoadKinematics.create(self.scene, np.array([t]), True, states)
        y = {n: loads.panel_to_frame(self.scene.panels[n], self.reactions[n].loads(
            kin.panels[n][0])[None, :]) for n in self.steppers}
        total = loads.frame_loads(self.scene, kin, y)[self.frame][0]
        return -self.coord.E.T @ total - self.coord.applied(t, d, v)[0]

    def output(self, t: float) -> tuple:
        """(states for ``motion.frame_motion``, the record of ``carrier_equations``) at t,
        with the accelerations from the frame's equations at the panels' u, v and the
        accelerations (W) gives them (``full_loads.ClampReaction``)."""
        d, v, _ = self.state
        z = _affine_root(lambda z: self._required(t, z), self.k)
        return self.coord.states(d, v, z), self.coord.record(t, d, v, z)


def _affine_root(f, k: int) -> np.ndarray:
    """z with f(z) = 0 for f affine in z (k,): from f(0) and f(e_j)."""
    f0 = f(np.zeros(k))
    A = np.column_stack([f(np.eye(k)[j]) - f0 for j in range(k)])
    return np.linalg.solve(A, -f0)


REFERENCE = ("R_ref", "x_ref", "d_ref")   # a free body's attitude reference (carrier_equations)


class AdaptiveCarrierStepper(CarrierStepper):
    """Error-controlled steps of a dynamic frame and its full-order panels (FORMULATION.md
    section 9): the steps of ``full_steps.LevelControl`` (powers of two of the output
    interval, landing on the output times) chosen by the reduced coupled models' measure
    (``timestep.coupled``): the panels' block, their fields' coordinates in their lowest
    modes (``full_steps._ModalNorm``: the coordinates of ``kg``), and the frame's block,
    its coordinates, each against its own peak with atol as the reduced models set it.
    As for a panel alone (``full_steps.AdaptivePanelStepper``), a block's tolerance is
    never below four times Newton's last increment in it. The panels' steppers
    (``AdaptivePanelStepper``) keep their tick and previous state in step with the frame's,
    so that their ``state_at`` interpolates the outputs inside a step."""

    def __init__(self, scene, group: CarrierGroup, steppers: dict, coeffs, control, dt0: float):
        super().__init__(scene, group, steppers, coeffs)
        self.control = control
        self.tick, self.level = 0, control.level_for(dt0)
        self.no_grow, self.r_prev, self.peaks = False, 1.0, [0.0, 0.0]
        self.previous = None     # (tick, frame state, coordinates) before the last step
        sts = list(self.steppers.values())
        self.atol = [default_atol(control.rtol, max(st.panel.length for st in sts),
                                  max(st._norm.mode_peak for st in sts)),
                     carrier_atol(control.rtol, self._rigid_inertia())]

    def checkpoint_state(self) -> tuple[dict, dict]:
        meta, arrays = super().checkpoint_state()
        meta["control"] = {"tick": self.tick, "level": self.level, "no_grow": self.no_grow,
                           "r_prev": self.r_prev, "peaks": list(self.peaks)}
        return meta, arrays

    def load_checkpoint_state(self, meta: dict, arrays: dict) -> None:
        super().load_checkpoint_state(meta, arrays)
        c = meta["control"]
        self.tick, self.level, self.no_grow = int(c["tick"]), int(c["level"]), bool(c["no_grow"])
        self.r_prev, self.peaks, self.previous = float(c["r_prev"]), list(c["peaks"]), None

    def _rigid_inertia(self) -> np.ndarray:
        """diag dg/dz with the panels undeformed and at rest (the reduced models' R_a of
        the frame's coordinates, whose square root scales them, ``models.coupled``)."""
        d, v, _ = self.state
        g = [self._g_at_rest(d, v, z) for z in np.vstack([np.zeros(self.k), np.eye(self.k)])]
        return np.array([g[1 + j][j] - g[0][j] for j in range(self.k)])

    def _g_at_rest(self, d, v, z) -> np.ndarray:
        self._set_motion(0.0, self.coord.states(d, v, z), None)
        return self._g(0.0, d, v, at_state=True)

    def advance_to(self, target: int) -> None:
        """Steps until the tick reaches ``target`` (it may pass it: :meth:`state_at`)."""
        while self.tick < target:
            self._trial()

    def _trial(self) -> None:
        """One trial step: accepted, or rejected with a smaller next step."""
        c = self.control
        level = c.aligned(self.tick, self.level)
        dt, t = c.dt(level), self.tick * c.unit
        try:
            z = self._solve(t, dt)
        except NewtonFailure as exc:
            self._cut(t, dt, level, str(exc))
            return
        states = {n: st.problem.trial(dt) for n, st in self.steppers.items()}
        r, norms = self._ratio(states, z, dt)
        accepted, next_level, no_grow, r_prev = c.after_trial(level, self.level, self.no_grow,
                                                               r, self.r_prev)
        if not accepted:
            for st in self.steppers.values():
                st.stats.rejected_steps += 1
            self.level, self.no_grow = next_level, no_grow
            return
        if not math.isfinite(r):
            raise NumericalError(", ".join(self.group.panels), t, f"non-finite state at dt = "
                                 f"{dt:.3g} s (the panels coupled through frame {self.frame})")
        self.previous = (self.tick, [x.copy() for x in self.state], copy.copy(self.coord))
        for n, st in self.steppers.items():
            st._accept(states[n], dt, c.ticks(level), norms[n])
        self._commit_frame(z, dt)
        self.tick += c.ticks(level)
        self.level, self.no_grow, self.r_prev = next_level, no_grow, r_prev

    def _ratio(self, states: dict, z, dt: float) -> tuple[float, dict]:
        """The trial's error ratio: ``timestep.coupled``'s over the two blocks (class
        docstring), each block's atol raised so that its tolerance is at least its Newton
        noise; and each panel's norm of u1 (its ``_ModalNorm``)."""
        da = [st._norm.coordinates(states[n][2] - st.a.x.array)
              for n, st in self.steppers.items()] + [z - self.state[2]]
        coords = {n: st._norm.coordinates(states[n][0]) for n, st in self.steppers.items()}
        norms = {n: float(np.linalg.norm(x)) for n, x in coords.items()}
        d1 = list(coords.values()) + [self._at(z, dt)[0]]
        da, d1 = np.concatenate(da), np.concatenate(d1)
        n = len(da) - self.k
        blocks = [np.arange(n), np.arange(n, n + self.k)]
        c, atol = self.control, []
        for b, idx in enumerate(blocks):
            peak = max(self.peaks[b], float(np.linalg.norm(d1[idx])))
            floor = newton_noise(self.coeffs.beta, self.increments[b]) * c.span / dt - c.rtol * peak
            atol.append(max(self.atol[b], floor))
        r = step_ratio(blocks, self.coeffs, dt, np.zeros_like(da), da, d1, self.peaks, c.rtol,
                       atol, c.span)
        return (r if math.isfinite(r) else math.inf), norms

    def _cut(self, t: float, dt: float, level: int, cause: str) -> None:
        """Newton failed: the next trial is half as long (NumericalError at the bound)."""
        c, names = self.control, ", ".join(self.group.panels)
        if level <= -c.sub_levels:
            raise NumericalError(names, t, f"Newton did not converge ({cause}) at the smallest "
                                 f"step (dt = {dt:.3g} s; the panels coupled through frame "
                                 f"{self.frame})")
        first = next(iter(self.steppers.values()))
        for st in self.steppers.values():
            st.stats.step_cuts += 1
        first.warn(f"panels {names} (frame {self.frame}): Newton failed at t = {t:.6g} s "
                   f"({cause}), retrying with dt = {dt / 2:.3g} s")
        self.level, self.no_grow = level - 1, True

    @contextmanager
    def state_at(self, tick: int):
        """While active, the panels' u, v and the frame's state are those at ``tick``
        (inside the last step: cubic Hermite interpolants, the frame's attitude on the
        step's first reference, as the reduced models' outputs)."""
        if tick == self.tick or self.previous is None:
            yield
            return
        t0, start, coord = self.previous
        h, s = (self.tick - t0) * self.control.unit, (tick - t0) / (self.tick - t0)
        out = [np.empty(self.k) for _ in range(3)]
        hermite_into(s, h, *start, *self.state, *out)
        saved = self.state, self.coord
        with ExitStack() as stack:
            for st in self.steppers.values():
                stack.enter_context(st.state_at(tick))
            self.state, self.coord = out, coord
            try:
                yield
            finally:
                self.state, self.coord = saved
