"""Wall time of the online integration: 80,000 generalized-alpha steps, n = 20 modes.

The system is random but stable and time-varying like a spinning-up panel:
C(t) = D + omega(t) G (G skew), K(t) = diag(lambda) + omega(t)^2 K1 + alpha(t) K2,
Q(t) = omega(t)^2 q1 + alpha(t) q2, with a spin-up over the first half and a steady spin
over the second half (where C and K are constant).

The same system with error-controlled steps (``rtol``) follows, with the error of each run
against a fixed-step run at dt/4.

Run: ``python3 bench/bench_integrate.py [n] [steps]``.
"""

import sys
import time

import numpy as np

from flexdyn.timestep.integrate import Stacks, integrate


class SpinUpSystem:
    """M q'' + C(t) q' + K(t) q = Q(t) from a few fixed matrices and scalar profiles."""

    def __init__(self, n: int, t_spin: float, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.n, self.mass, self.t_spin = n, np.eye(n), t_spin
        lam = (2 * np.pi * np.linspace(1.0, 60.0, n)) ** 2
        G = rng.standard_normal((n, n))
        self.parts_C = np.stack([np.diag(0.02 * np.sqrt(lam)), G - G.T])
        K1, K2 = rng.standard_normal((2, n, n))
        self.parts_K = np.stack([np.diag(lam), -0.5 * (K1 + K1.T), 0.1 * (K2 - K2.T)])
        self.parts_Q = rng.standard_normal((2, n))

    def profile(self, t):
        """Spin rate omega and its derivative alpha (Kane-Ryan-Banerjee spin-up to 1 rad/s)."""
        T = self.t_spin
        ts = np.minimum(t, T)
        omega = (ts - T / (2 * np.pi) * np.sin(2 * np.pi * ts / T)) / T
        alpha = np.where(t < T, (1 - np.cos(2 * np.pi * ts / T)) / T, 0.0)
        return omega, alpha

    def evaluate(self, t):
        omega, alpha = self.profile(np.asarray(t, float))
        one = np.ones_like(omega)
        c = np.stack([one, omega], axis=1)
        k = np.stack([one, omega ** 2, alpha], axis=1)
        C = (c @ self.parts_C.reshape(2, -1)).reshape(-1, self.n, self.n)
        K = (k @ self.parts_K.reshape(3, -1)).reshape(-1, self.n, self.n)
        Q = k[:, 1:] @ self.parts_Q
        return C, K, Q

    def stacks(self) -> Stacks:
        """The same operators for the error-controlled path (StackedSystem)."""
        return Stacks(self.parts_K[0], self.parts_K[1:], self.parts_C, self.parts_Q)

    def coefficients(self, t):
        omega, alpha = self.profile(np.asarray(t, float))
        k = np.stack([omega ** 2, alpha], axis=1)
        return k, np.stack([np.ones_like(omega), omega], axis=1), k


def main(n: int = 20, steps: int = 80_000) -> None:
    t_end, dt = 80.0, 80.0 / steps
    system = SpinUpSystem(n, t_spin=t_end / 2)
    t = time.perf_counter()
    system.evaluate(np.linspace(0, t_end, steps))
    t_eval = time.perf_counter() - t
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        traj = integrate(system, t_end, dt, rho_inf=0.9, output_every=10)
        best = min(best, time.perf_counter() - t)
    print(f"n = {n}, {steps} steps: {best:.3f} s "
          f"({best / steps * 1e6:.2f} us/step; evaluate alone {t_eval:.3f} s), "
          f"completed={traj.completed}, max|q| = {np.abs(traj.d).max():.3g}")
    ref = integrate(system, t_end, dt / 4, rho_inf=0.9, output_every=40)
    scale = np.abs(ref.d).max()
    for rtol in (1e-3, 1e-4, 1e-5):
        best = np.inf
        for _ in range(3):
            t = time.perf_counter()
            tr = integrate(system, t_end, dt, rho_inf=0.9, output_every=10, rtol=rtol)
            best = min(best, time.perf_counter() - t)
        print(f"rtol = {rtol:g}: {tr.accepted} steps (+{tr.rejected} rejected, step "
              f"{tr.smallest_step:.3g}..{tr.largest_step:.3g} s) in {best:.4f} s, error "
              f"{np.abs(tr.d - ref.d).max() / scale:.2g} against dt/4 (fixed dt: "
              f"{np.abs(traj.d - ref.d).max() / scale:.2g})")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
