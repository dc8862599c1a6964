"""The carrier's own coordinates and equations (FORMULATION.md section 10), for every model.

A dynamic frame has k coordinates x (their rates x', accelerations x'') and k equations

    r = -(E^T Y + f_applied) = 0,

with Y = (F, M_O) the total load on the frame from everything it carries (its panels, child
frames and its own rigid body: ``loads.frame_loads``, the d'Alembert loads and weights) and
E the directions its freedom allows:

- a torque-driven hinge (:class:`HingeCoordinates`, k = 1): x = theta, E = (0, n), f the
  applied torque tau(t, theta, theta_dot); r = T_required - tau (``loads.drive_torques``);
- a free-floating root body (:class:`FreeCoordinates`, k = 6): x = (phi, xi), quasi-
  coordinates whose rates are the body components of omega and of the origin's velocity V,
  E = I, f = (F, T + c x F) for the force F at the centre of mass c and the torque T (body
  components). The attitude is a rotation matrix advanced by the rotation vector of each
  step's increment of phi (R = R_n exp([phi - phi_n]_x): no angles, so no gimbal lock),
  the origin's ground position by the mid-step rotation of the increment of xi.

The panels' loads enter through their transport to the frame, Y = sum_p T_p y_p + ...
(``loads.load_transport``), so dr/dy_p = -E^T T_p.
"""

from __future__ import annotations

import numpy as np

from flexdyn.kinematics.motion import FreeState, cross, rotation_vector


class HingeCoordinates:
    """theta of a torque-driven hinge (module docstring)."""

    size = 1
    names = ("theta",)

    def __init__(self, scene, frame: str):
        self.frame = frame
        self.hinge = scene.frames[frame].hinge
        self.E = np.concatenate([np.zeros(3), self.hinge.axis])[:, None]
        self._of_t = {}   # t -> tau of a torque of t alone (a step's Newton asks again)

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([self.hinge.theta0]), np.array([self.hinge.theta_dot0])

    def states(self, d, v, a) -> dict:
        """``motion.frame_motion``'s states for rows (or one row) of coordinates."""
        d, v, a = (np.atleast_2d(x) for x in (d, v, a))
        return {self.frame: (d[:, 0], v[:, 0], a[:, 0])}

    def applied(self, t: float, d, v, partials: bool = True) -> tuple:
        """f, df/dx, df/dx' (k,), (k, k), (k, k) (the partials None unless asked for)."""
        torque = self.hinge.torque
        if not torque.uses_state:        # its partials are zero, its value one per time
            f = self._of_t.get(t)
            if f is None:
                if len(self._of_t) >= 8:
                    self._of_t.pop(next(iter(self._of_t)))
                f = self._of_t[t] = float(torque.state_value(t, 0.0, 0.0))
            f_th, f_thd = 0.0, 0.0
        elif partials:
            f, f_th, f_thd = (float(x) for x in torque.partials(t, d[0], v[0]))
        else:
            f, f_th, f_thd = float(torque.state_value(t, d[0], v[0])), None, None
        if not np.isfinite(f):
            raise FloatingPointError(self.not_finite(d[0]))
        if not partials:
            return np.array([f]), None, None
        return np.array([f]), np.array([[f_th]]), np.array([[f_thd]])

    def not_finite(self, theta: float) -> str:
        """The cause of a failure where the torque is not finite."""
        return f"the torque of hinge {self.frame} is not finite (NaN or Inf) at theta = " \
            f"{theta:.6g} rad"

    def accept(self, d) -> None:
        """Nothing to carry from step to step."""

    def record(self, t: float, d, v, a) -> tuple:
        return (float(t), float(d[0]), float(v[0]), float(a[0]))


class FreeCoordinates:
    """The quasi-coordinates of a free-floating root body (module docstring)."""

    size = 6
    names = ("phi1", "phi2", "phi3", "xi1", "xi2", "xi3")

    def __init__(self, scene, frame: str):
        self.frame = frame
        f = scene.frames[frame]
        self.body, self.center = f.free, f.center
        self.E = np.eye(6)
        self.R_ref, self.x_ref = np.array(f.rotation, float), np.array(f.origin, float)
        self.d_ref = np.zeros(6)

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(6), np.concatenate([self.body.omega0, self.body.velocity0])

    def pose(self, d) -> tuple[np.ndarray, np.ndarray]:
        """R (rows, 3, 3) and the origin's ground position (rows, 3) at quasi-coordinates
        d (rows, 6); (3, 3) and (3,) for one row (6,)."""
        one = np.ndim(d) == 1
        inc = np.atleast_2d(np.asarray(d, float)) - self.d_ref
        R = self.R_ref @ rotation_vector(inc[:, :3])
        half = self.R_ref @ rotation_vector(0.5 * inc[:, :3])
        x = self.x_ref + np.einsum("tij,tj->ti", half, inc[:, 3:])
        return (R[0], x[0]) if one else (R, x)

    def states(self, d, v, a) -> dict:
        """``motion.frame_motion``'s states for rows (or one row) of coordinates."""
        d, v, a = (np.atleast_2d(x) for x in (d, v, a))
        R, x = self.pose(d)
        return {self.frame: FreeState(R, x, v[:, :3], a[:, :3], v[:, 3:], a[:, 3:])}

    def applied(self, t: float, d, v, partials: bool = True) -> tuple:
        F = np.array([float(e.value(t)) for e in self.body.force])
        T = np.array([float(e.value(t)) for e in self.body.torque])
        f = np.concatenate([F, T + cross(self.center, F)])
        if not np.isfinite(f).all():
            raise FloatingPointError(f"the force or torque of free body {self.frame} is not "
                                     "finite (NaN or Inf)")
        return f, np.zeros((6, 6)), np.zeros((6, 6))

    def accept(self, d) -> None:
        """Move the attitude's reference to the end of the accepted step."""
        self.R_ref, self.x_ref = self.pose(d)
        self.d_ref = np.array(d, float)

    def record(self, t: float, d, v, a) -> tuple:
        R, x = self.pose(d)
        return (float(t), R, x, np.array(v[:3]), np.array(a[:3]), np.array(v[3:]),
                np.array(a[3:]))


def load_weights(coord, scene, kin, panel) -> np.ndarray:
    """(k, 6) -E^T T_p: the derivative of a frame's equations in a panel's load y (panel
    components, about its origin) at kin's single time (module docstring)."""
    from flexdyn.kinematics.loads import load_transport

    return -coord.E.T @ load_transport(scene, kin, coord.frame, panel)


def coordinates(scene, frame: str):
    """The coordinates of a dynamic frame."""
    f = scene.frames[frame]
    return FreeCoordinates(scene, frame) if f.is_free else HingeCoordinates(scene, frame)
