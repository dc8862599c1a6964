"""Stage 7: the reduced models ``linear`` and ``kg`` in time (FORMULATION.md section 4).

Both share every operator but K_G: ``linear`` is the conventional modal model (spin
softening without the motion-induced geometric stiffness), ``kg`` the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexdyn.timestep.integrate import Stacks
from flexdyn.timestep.grid import default_dt as grid_default_dt
from flexdyn.kinematics.motion import MotionScalars, panel_motion, with_applied
from flexdyn.models.modal_operators import ReducedPanel
from flexdyn.input.scene import Panel, Scene


class ReducedSystem:
    """q'' + G(t) q' + K(t) q = Q(t) of one panel, evaluated vectorized over t; also a
    ``integrate.StackedSystem`` (:meth:`stacks`, :meth:`coefficients`) for
    error-controlled steps."""

    kernel = "modal"     # its row kernel in ``models.coupled_hinge``

    def __init__(self, red: ReducedPanel, scene: Scene, panel: Panel, with_kg: bool):
        self.n = red.n
        self.mass = np.eye(red.n)
        self.red, self.scene, self.panel, self.with_kg = red, scene, panel, with_kg
        stiff = _spin12(red)
        if with_kg:
            stiff = stiff + red.geometric
        # applied loads f_l(t) (FORMULATION.md section 12) are scalars after the motion's 12:
        # Q gets f_l Phi^T F_l, kg's K also f_l K_G^l (the geometric stiffness of their static
        # stress, like K_G^c of the motion's unit loads)
        applied = red.applied_names
        self._loads = (np.concatenate([red.load, red.applied_load]) if len(applied)
                       else red.load)
        self.n_applied = len(applied)
        kg_applied = (red.applied_geometric if with_kg else
                      np.zeros_like(red.applied_geometric)) if len(applied) else None
        if kg_applied is not None:
            stiff = np.concatenate([stiff, kg_applied])
        # K(t) = diag(lambda) + sum_k alpha_k S_k + sum_c s_c (W_c + K_G^c)
        self._k_stack = np.concatenate([red.coupling, stiff]).reshape(15 + self.n_applied, -1)
        self._g_stack = red.gyroscopic.reshape(3, -1)
        self._k0 = np.diag(red.eigenvalues).ravel()
        # Rayleigh damping projected on the mass-normalized modes (FORMULATION.md sec. 8):
        # Phi^T (alpha M + beta K_e) Phi = diag(alpha + beta lambda_i)
        d = getattr(panel, "damping", None)  # (no panel: a bare stiffness evaluation)
        self._damping = np.diag((d.alpha + d.beta * red.eigenvalues) if d else np.zeros(red.n))

    def motion_scalars(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """omega (nt, 3) and the scalars (nt, 12 + applied loads): the motion's 12, then
        the applied loads' time functions."""
        return with_applied(panel_motion(self.scene, self.panel, t), self.panel,
                            self.red.applied_names, t)

    def stacks(self) -> Stacks:
        """K = diag(lambda) + sum_c kc_c K_c (the 15 stiffness matrices, coefficients
        ``MotionScalars.stiffness_coefficients``), C = sum_k omega_k G_k + D (the modal
        damping D, coefficient 1), Q = sum_c s_c Q_c (FORMULATION.md sections 4, 8)."""
        n = self.n
        return Stacks(np.diag(self.red.eigenvalues), self._k_stack.reshape(-1, n, n),
                      np.concatenate([self._g_stack.reshape(3, n, n), self._damping[None]]),
                      self._loads)

    def coefficients(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """kc (nt, 15), cc (nt, 4), qc (nt, 12) at the times t (:meth:`stacks`)."""
        omega, s = self.motion_scalars(t)
        cc = np.concatenate([omega, np.ones((len(omega), 1))], axis=1)
        return _stiffness_coefficients(s), cc, s

    def evaluate(self, t: np.ndarray):
        """C, K, Q at the times t; with leading dimension 1 when the motion is constant
        over them (the integrator then reuses one factorization)."""
        omega, s = self.motion_scalars(t)
        if len(t) > 1 and (s == s[:1]).all() and (omega == omega[:1]).all():
            omega, s = omega[:1], s[:1]
        return self.operators(omega, s)

    def operators(self, omega: np.ndarray, s: np.ndarray):
        """C, K, Q for panel angular velocities omega (nt, 3) and motion scalars s (nt, 12)."""
        n = self.n
        s = self._padded(s)
        coeff = _stiffness_coefficients(s)
        used = np.any(coeff != 0, axis=0)          # most scenes excite few scalars
        K = (self._k0 + coeff[:, used] @ self._k_stack[used]).reshape(-1, n, n)
        axes = np.any(omega != 0, axis=0)
        C = (omega[:, axes] @ self._g_stack[axes]).reshape(-1, n, n) + self._damping
        Q = s @ self._loads
        return C, K, Q

    def balance(self, omega: np.ndarray, s: np.ndarray, q: np.ndarray, q_dot: np.ndarray,
                q_ddot: np.ndarray) -> tuple:
        """(q'' + C q' + K q - Q, C, K) at one row of motion (``coupled.PanelEquations``)."""
        C, K, Q = self.operators(omega[None], s[None])
        return q_ddot + C[0] @ q_dot + K[0] @ q - Q[0], C[0], K[0]

    def kernel_operators(self) -> tuple:
        """:meth:`stacks` as a tuple (k0, k, c, q) for a compiled residual
        (``models.coupled_hinge``)."""
        st = self.stacks()
        return st.k0, st.k, st.c, st.q

    def _padded(self, s: np.ndarray) -> np.ndarray:
        """s with zero applied-load columns when given only the motion's 12."""
        if s.shape[1] == 12 + self.n_applied:
            return s
        return np.hstack([s, np.zeros((len(s), self.n_applied))])

    def acceleration(self, omega: np.ndarray, s: np.ndarray, q: np.ndarray,
                     q_dot: np.ndarray) -> np.ndarray:
        """q'' = Q - C q' - K q at rows of motion (omega, s) and state (q, q'), without
        forming C and K (the clamp loads' consistent acceleration, ``loads``)."""
        n = self.n
        s = self._padded(s)
        coeff = _stiffness_coefficients(s)
        force = s @ self._loads - q * self.red.eigenvalues - q_dot @ self._damping.T
        for c in np.nonzero(np.any(coeff != 0, axis=0))[0]:
            force -= coeff[:, c:c + 1] * (q @ self._k_stack[c].reshape(n, n).T)
        for k in np.nonzero(np.any(omega != 0, axis=0))[0]:
            force -= omega[:, k:k + 1] * (q_dot @ self._g_stack[k].reshape(n, n).T)
        return force

    def strain_energy(self, t: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(nt,) 1/2 q^T Lambda q and, with K_G, 1/2 q^T K_G(t) q: the second-order energy
        of the motion-induced prestress in the quadratic strain (it is not a potential of
        the equations: kg's K_G is not derived from a Lagrangian, FORMULATION.md sec. 10)."""
        energy = 0.5 * (q * q * self.red.eigenvalues).sum(1)
        if not self.with_kg:
            return energy
        _, s = self.motion_scalars(t)
        K = np.einsum("tc,cij->tij", s[:, :12], self.red.geometric)
        if self.n_applied:
            K = K + np.einsum("tc,cij->tij", s[:, 12:], self.red.applied_geometric)
        return energy + 0.5 * np.einsum("ti,tij,tj->t", q, K, q)

    def stiffness(self, t: np.ndarray) -> np.ndarray:
        """K(t), (len(t), n, n)."""
        K = self.evaluate(t)[1]
        return np.broadcast_to(K, (len(t),) + K.shape[1:])


def _stiffness_coefficients(s: np.ndarray) -> np.ndarray:
    """(nt, 15 + L): the motion's stiffness coefficients, then the applied loads'."""
    return np.concatenate([MotionScalars.stiffness_coefficients(s[:, :12]), s[:, 12:]], axis=1)


def _spin12(red: ReducedPanel) -> np.ndarray:
    """W_c for all 12 scalars (zero for the a_O and alpha cases)."""
    return np.concatenate([np.zeros((6, red.n, red.n)), red.spin])


@dataclass
class Definiteness:
    """Lowest eigenvalue of the symmetric effective stiffness over the run."""

    panel: str
    min_eigenvalue: float      # (rad/s)^2
    time_of_min: float
    first_negative: float | None
    mode: int                  # mode most involved in the lowest eigenvector (0-based)
    spin: float                # |omega| at the time of the minimum
    with_kg: bool

    @property
    def definite(self) -> bool:
        return self.first_negative is None

    def message(self, eigenvalues: np.ndarray) -> str:
        if self.definite:
            return ""
        f = np.sqrt(max(eigenvalues[self.mode], 0.0))
        head = (f"panel {self.panel}: effective stiffness loses definiteness from "
                f"t = {self.first_negative:.4g} s (lowest eigenvalue {self.min_eigenvalue:.4g} "
                f"(rad/s)^2 at t = {self.time_of_min:.4g} s): ")
        if not self.with_kg:
            return head + (f"spin {self.spin:.4g} rad/s exceeds the frequency {f:.4g} rad/s "
                           f"of mode {self.mode + 1} and no geometric stiffness is included")
        return head + (f"even with the geometric stiffness the motion-induced loads (spin "
                       f"{self.spin:.4g} rad/s and the frame's acceleration) overcome the "
                       f"stiffness of mode {self.mode + 1} ({f:.4g} rad/s): the panel is "
                       "loaded past buckling")


def indefinite_floor(red) -> float:
    """The lowest eigenvalue of a symmetric effective stiffness still counted definite:
    -1e-9 of the panel's first eigenvalue (round-off of a stiffness that is semi-definite,
    the rule of the run's and ``check``'s definiteness)."""
    return -1e-9 * max(red.eigenvalues[0], 1e-300)


def symmetric_lowest(K: np.ndarray) -> tuple[np.ndarray, int, int]:
    """The lowest eigenvalue of the symmetric part of each stiffness K (nt, n, n), the row of
    the smallest, and the mode most involved in its eigenvector (0-based): the one rule of
    the definiteness checks (the run's and ``check``'s)."""
    lam, vec = np.linalg.eigh(0.5 * (K + np.swapaxes(K, 1, 2)))
    i = int(np.argmin(lam[:, 0]))
    return lam[:, 0], i, int(np.argmax(np.abs(vec[i, :, 0])))


def definiteness(system: ReducedSystem, t_end: float, samples: int = 801) -> Definiteness:
    """Sample the symmetric part of K(t) on [0, t_end] and find where it is indefinite."""
    t = np.linspace(0.0, t_end, samples)
    K = system.stiffness(t)
    finite = np.isfinite(K).all(axis=(1, 2))
    if not finite.any():                       # the motion itself is not finite: the
        return Definiteness(system.panel.name, np.nan, 0.0, None, 0, np.nan,  # run will say
                            system.with_kg)
    t, K = t[finite], K[finite]                # non-finite motion is reported by the run
    low, i, mode = symmetric_lowest(K)
    neg = np.nonzero(low < indefinite_floor(system.red))[0]
    omega, _ = system.motion_scalars(t[i:i + 1])
    return Definiteness(system.panel.name, float(low[i]), float(t[i]),
                        float(t[neg[0]]) if len(neg) else None,
                        mode, float(np.linalg.norm(omega[0])),
                        system.with_kg)


def default_dt(reduced: list[ReducedPanel], t_end: float) -> float:
    """``timestep.grid.default_dt`` of the highest retained mode of all panels (a twentieth of
    its period, at most t_end / 200)."""
    w_max = max(float(np.sqrt(max(r.eigenvalues.max(), 0.0))) for r in reduced)
    return grid_default_dt(w_max, t_end)


RUNAWAY = 100.0  # response bound, in panel lengths


def response_bound(red: ReducedPanel, panel: Panel) -> float:
    """A modal amplitude whose displacement is ``RUNAWAY`` times the panel's length: a
    linearized model that gets there is growing without bound, not deflecting."""
    return float(RUNAWAY * panel.length / max(red.mode_peak.max(), 1e-300))


LINEAR_RANGE = 0.1   # deflection / length beyond which a model linear in q is outside its range


def range_warning(panel: Panel, peak: float, fraction: float = LINEAR_RANGE,
                  why: str = "a model linearized in q is outside its range there") -> list:
    """The one range warning of the reduced models: the monitored deflection exceeds
    ``fraction`` of the panel's length, where the model (``why`` says how) stops being
    accurate."""
    if peak <= fraction * panel.length:
        return []
    return [f"panel {panel.name}: peak monitored displacement {peak:.3g} m is "
            f"{100 * peak / panel.length:.0f} % of its length; {why} (compare with "
            "--model full)"]


RANGE = 1.0  # panel lengths: a linearized response beyond this has left its range


def out_of_range(red: ReducedPanel, panel: Panel, q: np.ndarray,
                 monitors: np.ndarray) -> tuple[int, str] | None:
    """First output row where the response leaves the range of a model linearized in q,
    and what left it: a monitored displacement component, or the displacement of one
    mode (|q_i| max |phi_i|), larger than ``RANGE`` panel lengths (FORMULATION.md
    section 4: the model is linear in q, so such a response has no physical meaning)."""
    limit = RANGE * panel.length
    with np.errstate(invalid="ignore"):
        mon = np.abs(monitors).max(axis=1) if monitors.shape[1] else np.zeros(len(q))
        modal = (np.abs(q) * red.mode_peak).max(axis=1) if q.shape[1] else np.zeros(len(q))
    bad = ~(np.maximum(mon, modal) <= limit)          # NaN counts as out of range
    if not bad.any():
        return None
    j = int(np.argmax(bad))
    if mon[j] > limit:
        names = [f"{m}.u{k + 1}" for m in panel.monitors for k in range(3)]
        what = f"monitor {names[int(np.argmax(np.abs(monitors[j])))]} at {mon[j]:.3g} m"
    else:
        what = f"mode {int(np.argmax(np.abs(q[j]) * red.mode_peak)) + 1} at {modal[j]:.3g} m"
    return j, what


def monitor_matrix(monitor_modes: dict, panel: Panel, size: int) -> np.ndarray:
    """(3 * monitors, size): monitor displacement components (panel axes) from the ``size``
    coordinates of a basis whose values at the monitors are ``monitor_modes``."""
    if not panel.monitors:
        return np.zeros((0, size))
    return np.concatenate([monitor_modes[m] for m in panel.monitors])
