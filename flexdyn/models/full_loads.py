"""The full model's clamp loads and drive torques (FORMULATION.md section 7): each panel's
reaction from the residual of (W) at its clamped degrees of freedom, and the history rows
of a full-order run (``kinematics.loads`` sums them through the frame tree)."""

from __future__ import annotations

import numpy as np

from flexdyn.errors import NumericalError
from flexdyn.kinematics.loads import LoadKinematics, history_block, panel_to_frame
from flexdyn.kinematics.motion import MotionScalars, cross, not_finite_cause
from flexdyn.input.scene import Scene

BLOCK = 256  # output times whose motion the full model evaluates at once


class ClampReaction:
    """The clamp loads of a full-order panel (``full.PanelStepper``) from the residual of (W).

    At an output time, with the stepper's u and v: the residual r0 = R(u, v, a = 0) of (W)
    (damping included) without boundary conditions, the acceleration a_c that makes (W) hold
    at every free dof (M a_c = -r0 there), and the reaction r = r0 + M a_c, whose clamped
    entries are the clamp's nodal forces on the panel. The panel's load on its frame is
    F_j = -sum_i r_i . e_j and M_j = -sum_i r_i . (e_j x X_i) over the clamped nodes (u = 0
    there), i.e. the rigid vectors e_j, e_j x X restricted to the clamped dofs.
    """

    def __init__(self, stepper):
        import ufl  # the finite-element stack only for the full model (a reduced run skips it)

        from flexdyn.fem import compat, forms

        model = stepper.model
        f = model.forms
        self.panel, self.forms, self.bcs = model.panel, f, model.bcs
        r0 = forms.residual(f.material, f.X, stepper.u, stepper.v, ufl.as_vector((0.0, 0.0, 0.0)),
                            f.v, f.motion, f.quad)
        self.r0_form = compat.compile_form(f.with_damping(r0, stepper.u, stepper.v))
        mass = compat.compile_form(f.mass())
        self.M_free = compat.assemble_matrix(mass, model.bcs, diagonal=1.0)
        self.M = compat.assemble_matrix(mass, [], diagonal=0.0)
        # point masses and applied loads (FORMULATION.md section 12) in r0 and M
        from flexdyn.fem.attachments import FullTerms

        att = getattr(model, "attachments", None)
        self.attached = FullTerms(att, model.bcs, model.panel.damping.alpha) if att else None
        self.stepper = stepper
        if self.attached:
            self.attached.add_mass(self.M_free)
            self.attached.add_mass(self.M, constrained=False)
        self.ksp = compat.linear_solver(self.M_free, model.V, model.solver, "mass",
                                        prefix="flexdyn_reaction_")
        self.r0 = compat.create_vector(self.r0_form)
        self.b, self.acc, self.r = self.r0.duplicate(), self.r0.duplicate(), self.r0.duplicate()
        self.rigid = [_clamped_rigid_vector(model, j) for j in range(6)]

    def loads(self, motion: np.ndarray) -> np.ndarray:
        """(6,) clamp loads about the panel's origin, panel components, for the panel's
        motion (``MotionScalars.VECTOR``) at the stepper's time."""
        from flexdyn.fem import compat

        self.forms.motion.set(**MotionScalars.parts(motion[:9]))
        compat.assemble_vector(self.r0_form, [], b=self.r0)
        if self.attached:
            from flexdyn.fem.attachments import motion_of

            n = compat.owned_size(self.stepper.model.V)
            u, v = self.stepper.u.x.array[:n], self.stepper.v.x.array[:n]
            self.attached.add_residual(self.r0, motion_of(self.forms.motion), u, v,
                                       np.zeros(n), np.asarray(motion[9:], float),
                                       constrained=False)
        self.r0.copy(self.b)
        self.b.scale(-1.0)
        compat.zero_constrained(self.b, self.bcs)
        self.ksp.solve(self.b, self.acc)
        self.M.mult(self.acc, self.r)
        self.r.axpy(1.0, self.r0)
        return -np.array([w.dot(self.r) for w in self.rigid])


def _clamped_rigid_vector(model, j: int):
    """The rigid field e_j (j < 3) or e_{j-3} x X, nonzero only at the clamped dofs."""
    from flexdyn.fem import compat

    e = np.eye(3)[j % 3]
    w = compat.function(model.V)
    if j < 3:
        compat.interpolate(w, lambda x: np.outer(e, np.ones(x.shape[1])))
    else:
        compat.interpolate(w, lambda x: cross(e, x.T).T)
    vec = compat.petsc_vec(w).copy()
    free = vec.copy()
    compat.zero_constrained(free, model.bcs)
    vec.axpy(-1.0, free)
    return vec


class FullLoads:
    """Clamp loads of every panel and drive torques of a full-order run, one row per output.

    The motion at the output times t0 + k h (h the output interval) is evaluated in blocks of
    ``BLOCK`` times (``LoadKinematics``), as the stepper does for its steps; a time off that
    grid starts a new block."""

    def __init__(self, scene: Scene, steppers: dict, interval: float):
        self.scene, self.interval = scene, float(interval)
        self.reactions = {name: ClampReaction(st) for name, st in steppers.items()}
        self.block: LoadKinematics | None = None
        self.carriers: list = []   # ``full_carrier.CarrierStepper``: the dynamic frames
        self.carrier_records: dict = {}   # their records at the last row's time
        self.carrier_states: dict = {}    # and their states (``motion.frame_motion``'s)

    def _kinematics(self, t: float) -> LoadKinematics:
        if self.carriers:            # the motion is known only now: one time at once
            states, self.carrier_records = {}, {}
            for c in self.carriers:
                state, self.carrier_records[c.frame] = c.output(t)
                states.update(state)
            self.carrier_states = states
            return LoadKinematics.create(self.scene, np.array([t]), True, states)
        h = self.interval
        if self.block is not None:
            i = int(round((t - self.block.t[0]) / h))
            if 0 <= i < len(self.block.t) and abs(self.block.t[i] - t) <= 1e-9 * h:
                return self.block.row(i)
        self.block = LoadKinematics.create(self.scene, t + h * np.arange(BLOCK), True)
        return self.block.row(0)

    def row(self, t: float, stopped=()) -> np.ndarray:
        """The ``load_columns`` at time t (the steppers' current state); the panels in
        ``stopped`` (failed earlier) and the torques that carry them are NaN."""
        kin = self._kinematics(t)
        y = {name: (np.full((1, 6), np.nan) if name in stopped else
                    panel_to_frame(r.panel, r.loads(kin.panels[name][0])[None, :]))
             for name, r in self.reactions.items()}
        bad = next((n for n, v in y.items() if n not in stopped and not np.isfinite(v).all()),
                   None)
        if bad is not None:
            raise NumericalError(bad, t, "the clamp loads are not finite: " + not_finite_cause())
        return history_block(self.scene, kin, y)[0]


class AttachedLoad:
    """w . y of a full-order panel's point masses and applied loads (FORMULATION.md section
    12): their share of the load the panel puts on its frame, for the frame's equations
    (``full_carrier.LoadFunctional``, which adds it to the body's ``forms.clamp_load``).

    Like the body's, it is minus their virtual work in the rigid virtual displacement
    r_w = w_F + w_M x (X + u): w . y = -R_a . r_w, with R_a their share of the residual of
    (W) at every dof (``attachments.FullTerms``: the masses' inertia and mass-proportional
    damping, minus the applied loads) and r_w at the nodes. This is exact: r_w lies in the
    finite-element space, an applied load's virtual-work vector F_l gives F_l . r_w =
    int t . r_w (a point force's P . r_w at its point's affine motion), and a mass's
    region coordinates of r_w are those of the rigid field (the affine projection commutes
    with w_M x), so that -R_a . r_w = -sum_p w_p a_p . (w_F + w_M x r_p), the mass's
    ``clamp_load``. Its derivative in u: -(dR_a/du)^T r_w - R_a,i x w_M at each node."""

    def __init__(self, problem):
        from flexdyn.fem import compat

        V = problem.model.V
        self.problem, self.terms, self.bcs = problem, problem.attached, problem.bcs
        self.X = compat.owned_nodes(V)[0]
        self.R, self.r = problem.R.duplicate(), problem.R.duplicate()

    def _residual(self, fields: tuple, w: np.ndarray) -> None:
        """R_a at the fields (u, v, a: owned arrays) for the problem's motion, and r_w."""
        from flexdyn.fem.attachments import motion_of

        self.R.set(0.0)
        self.terms.add_residual(self.R, motion_of(self.problem.motion), *fields,
                                self.problem.loads_now, constrained=False)
        u = fields[0].reshape(-1, 3)
        self.r.array = (w[:3] + cross(w[3:], self.X + u)).ravel()

    def value(self, fields: tuple, w: np.ndarray) -> float:
        self._residual(fields, w)
        return -self.R.dot(self.r)

    def add_gradient(self, grad, fields: tuple, w: np.ndarray, cv: float, ca: float) -> None:
        """grad += d(w . y)/du_m at the step's fields (u_m, v_mid, a_mid), whose rates
        change by cv, ca per unit u_m (``GeneralizedAlphaProblem.mid_derivatives``)."""
        from flexdyn.fem.attachments import motion_of

        self._residual(fields, w)
        motion = motion_of(self.problem.motion)
        for body, Mk in zip(self.terms.att.bodies, self.terms.masses):
            C = self.terms.block(body, Mk, motion, cv, ca)
            grad.axpy(-1.0, body.region.adjoint(C.T @ body.region.values(self.r), grad))
        grad.array = grad.array - cross(self.R.array.reshape(-1, 3), w[3:]).ravel()
