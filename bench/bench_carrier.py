"""The spin-up beam on a torque-driven hub (FORMULATION.md section 10): every model against
the full-order one and against rigid wings, at Omega = 2, 4 and 6 rad/s.

The beam of ``demos/spinup_beam/scene.toml`` (10 m, the 3D-stable square section,
EI = 14000 N m^2, rho A = 1.2 kg/m, lowest in-plane frequency 3.80 rad/s) is clamped on a
hub that is no longer spun at a prescribed rate: its hinge is driven by a torque,

    tau = I_total alpha_ref(t) + K (theta_ref(t) - theta) + D (theta_dot_ref(t) - theta_dot),

the feed-forward of the rigid system's inertia I_total = I_hub + I_beam (I_beam = the
beam's rigid inertia about the axis, m (L^2/3 + w^2/12) = 400 kg m^2, I_hub a fraction of
it) plus a PD law on the angle of the spin-up profile (Kane, Ryan & Banerjee 1987):
theta_dot_ref = spinup(Omega, T), theta_ref its integral, alpha_ref its derivative. The
gains K = I_total w_c^2, D = 2 zeta I_total w_c put the rigid loop's bandwidth w_c below
the beam's first in-plane frequency. Rigid wings (a rigid beam, I_total theta_ddot = tau,
integrated here by scipy) follow theta_ref exactly; a flexible beam lags during the
spin-up and rings, and the hub answers.

Per Omega the table gives, for rigid wings and for each model (all at one fixed step):
peak |tip u2| (in-plane deflection in the hub frame); peak |theta - theta_rigid|;
max |theta_dot - theta_dot_full|; the tip deflection's relative L2 error against full;
the balances dH3/dt = tau and dE/dt = tau theta_dot integrated over the rows (Simpson),
max |H3 - H3(0) - int tau dt| / max |H3| and the same for E, i.e. the angular momentum's
and energy's drift under the drive; online wall time; speed-up = full's online time /
the model's, measured in this run. ``linear`` (no K_G) loses definiteness once the spin
passes 3.8 rad/s: the row says where it stopped, and its numbers are over the rows it
reached. ``--exudyn PYTHON`` adds Exudyn's floating-frame modal body
(ObjectFFRFreducedOrder, no geometric stiffness) of the same finite-element M and K, run
by that interpreter.

Run: ``.venv/bin/python bench/bench_carrier.py [--omegas 2,4,6] [--models
linear,kg,nl,full] [--nx 20] [--n-modes 8] [--dt 0.005] [--t-end 30] [--exudyn PYTHON]``.
Exudyn installed here in a throwaway venv (``/usr/bin/python3 -m venv /tmp/exu &&
/tmp/exu/bin/pip install exudyn scipy``: the exudyn 1.13.6 wheel for CPython 3.11; its FEM
module needs scipy); ``--exudyn /tmp/exu/bin/python`` then adds it.

What it printed (library at 488bfa1, the demo's mesh 20 x 1 x 1 order 2 solid, 8 modes,
dt = 5 ms, 0..30 s, I_hub = 200 kg m^2, K = 600 N m/rad, D = 1200 N m s/rad; 2 cores
shared with other jobs, load 1.3-2.1; 361 s in all with --exudyn):

  Omega = 2 rad/s, T = 15 s
    model   tip u2   th-th_r  w-w_full   tip err  H drift  E drift online  speed t_end
    rigid   0.0000 0.000e+00 4.669e-04  100.000% 1.96e-10 3.92e-10   0.03      -  30.0
    linear  0.2288 9.586e-04 2.377e-04   16.036% 3.23e-06 1.80e-04   6.69  13.6x  30.0
    kg      0.2079 9.046e-04 8.077e-06    0.012% 3.23e-06 1.85e-04   7.00  13.0x  30.0
    nl      0.2079 8.996e-04 2.752e-07    0.000% 3.23e-06 2.09e-06  12.24   7.4x  30.0
    full    0.2079 8.996e-04         -         - 3.23e-06 2.09e-06  91.17      -  30.0
    exudyn  0.2288 9.845e-04 2.169e-04   16.039%        -        -   1.17  77.7x  30.0
  Omega = 4 rad/s, T = 15 s
    rigid   0.0000 0.000e+00 9.338e-04  100.000% 1.50e-09 3.00e-09   0.04      -  30.0
    linear 18.6441 6.492e-01 1.278e+01  781.532% 1.63e-03 1.01e+00   4.73  18.6x  12.8
    kg      0.4009 1.804e-03 5.668e-05    0.042% 3.23e-06 6.44e-04   9.67   9.1x  30.0
    nl      0.4007 1.766e-03 4.512e-07    0.000% 3.23e-06 2.09e-06  22.88   3.8x  30.0
    full    0.4007 1.766e-03         -         - 3.23e-06 2.09e-06  87.95      -  30.0
    exudyn  9.9970 4.780e-01 2.023e-01 1283.942%        -        -   1.17  75.3x  15.2
  Omega = 6 rad/s, T = 15 s
    rigid   0.0000 0.000e+00 1.401e-03  100.000% 1.22e-10 2.43e-10   0.03      -  30.0
    linear 19.2507 7.509e-01 1.935e+01  503.231% 5.38e-03 1.01e+00   2.54  26.5x   8.9
    kg      0.5723 2.699e-03 1.613e-04    0.082% 3.23e-06 1.19e-03   6.30  10.7x  30.0
    nl      0.5716 2.588e-03 7.915e-07    0.000% 3.23e-06 2.09e-06  13.01   5.2x  30.0
    full    0.5716 2.588e-03         -         - 3.23e-06 2.09e-06  67.24      -  30.0
    exudyn  9.9793 3.337e-01 7.517e-01  551.845%        -        -   1.14  59.0x   9.5

(tip u2 m, th-th_r rad, w-w_full rad/s, online s; every model on the same 20 x 1 x 1 Q2
mesh, whose frequencies are 0.24 % from the 40 x 2 mesh's, ``flexdyn check``: the errors
are model errors on that mesh.) At 7886073 (the coupled steps compiled,
``models/coupled_hinge.py``; one run, 273 s without Exudyn) every column is as above to the
digits shown but nl's w-w_full, 2.955e-07 / 7.298e-07 / 7.551e-07 (rounding: the same
equations evaluated in another order move nl's hub rate by ~5e-7 rad/s over 30 s), and
the online times: kg 1.22 / 2.52 / 1.72 s (52.4x / 39.1x / 51.0x), nl 2.12 / 3.56 / 3.93 s
(30.1x / 27.7x / 22.4x), full 64 / 99 / 88 s. At 1ca87a1 (the hub's whole coupled run
compiled, ``models/hinge_loop.py``; one run, 230 s): kg 0.21 / 0.14 / 0.14 s (329x / 594x /
473x), nl 0.79 / 0.56 / 0.61 s (88x / 149x / 109x), linear 0.22 s (322x) at 2 rad/s, full
70 / 83 / 67 s; nl's w-w_full 3.4e-7 / 4.4e-7 / 2.4e-6 rad/s, and its tip 0.000 / 0.000 /
0.001 %: at 6 rad/s the compiled loop and the Python loop, the same algorithm, part by
2.7e-6 rad/s in the hub rate and 5.8e-6 of the tip's peak over the 30 s at fixed 5 ms steps
(bit for bit to 1 s, 4e-10 at 2 s, then growing about tenfold every 5 s, while H3 and E
agree to 9e-9 and 2e-8: the Newton tolerance's residue carried by the ringing beam), the
scale of nl's agreement with full here. At df21e69 (nl's evaluations 1.5-1.7x cheaper,
``cubic.matvec_into`` and the operators' products; full's bordered Newton refreshing by
``timestep.reuse``; one run, 308 s): kg 0.13 / 0.12 / 0.12 s (416x / 419x / 469x), nl 0.31 /
0.33 / 0.34 s (173x / 152x / 162x), linear 0.13 s (425x) at 2 rad/s, full 53 / 51 / 56 s;
nl's w-w_full 3.5e-7 / 1.1e-6 / 1.5e-6 rad/s (its sums in another order: the same
residue). At fc75c8a (the reduced models' Newton converged block by block, the panels
against their own size, ``timestep.coupled.increment_ratio``; one run, 162 s): nl's
w-w_full 6.7e-10 / 1.4e-8 / 7.9e-8 rad/s, the "residue" above having been that Newton's
(converged in a norm of the whole state, which the hub's angle dominates); kg 0.15 / 0.16
/ 0.16 s (325x / 321x / 360x), nl 0.35 / 0.36 / 0.36 s (140x / 140x / 155x), linear 0.15
s (323x) at 2 rad/s, full 50 / 51 / 56 s. Every other column as above. What it shows:

- Rigid wings follow theta_ref to 2e-9 rad. With this drive the flexible beam moves the
  hub by at most 2.6e-3 rad from them and its rate by 1.4e-3 rad/s (0.023 % of Omega).
- ``nl`` is ``full`` on this beam: hub rate within 3.0e-7 / 7.3e-7 / 7.6e-7 rad/s, tip
  1.4e-6 / 2.6e-6 / 4.1e-6 relative L2 (the column's 0.000 %), and the same H and E drifts
  as ``full``. Its clamp moment holds the terms of second order in q (the mode-pair
  inertia, ``kinematics.pair_inertia``); with them first order in q (library at 12bab0a)
  its hub rate was 4e-5 / 2.8e-4 / 8e-4 rad/s off, 5 times farther than kg's. At t = 7.5 s
  (Omega = 4) the beam's share of the angular momentum, H3 - I_total theta_dot, is +0.209
  N m s in nl and full (it was -0.76 in nl) and +0.374 in kg.
- ``kg`` follows ``full``: tip 0.012 / 0.042 / 0.082 %, hub rate within 8e-6 / 5.7e-5 /
  1.6e-4 rad/s; its carrier equations leave out the clamp moment's second-order terms.
- ``linear`` (no K_G): at 2 rad/s it is stable but its tip is 16 % off (spin softening).
  At 4 and 6 rad/s it diverges. Its tip passes L at t = 12.74 / 8.80 s, and the run ends
  at 12.84 / 8.88 s, where Newton does not converge (exit 3; "the panels coupled through
  frame hub").
- Exudyn's ObjectFFRFreducedOrder on the same M and K (clamped modes 3.7991, 23.859 rad/s)
  agrees with ``linear`` while |tip u2| <= 0.05 L: tip 0.013 / 0.031 / 0.053 %, hub rate
  5.6e-5 / 3.8e-4 / 4.5e-4 rad/s. It diverges too (|tip u2| > L at 15.18 / 9.56 s). Past
  0.05 L the two part, because Exudyn's body keeps the terms of higher order in q.
- Drifts: H3 is 3.2e-6 in every model that stays bounded and falls like dt^2
  (generalized-alpha; kg, 3 s at Omega = 4: 3.8e-5, 9.8e-6, 2.5e-6 at dt = 10, 5, 2.5
  ms). E is 2.1e-6 in ``full`` and ``nl`` (its energy exact on its basis) and 1.8e-4 to
  1.2e-3 in ``linear`` and ``kg`` (their carrier equations first order in q, their energy
  second: this grows with the deflection). For ``linear`` at 4 and 6 rad/s these numbers
  are its divergence.
- Cost (before the compiled run; now 321-360x and 140-155x, above): on a torque-driven hub
  the reduced models were 9-13x (kg) and 4-7x (nl) faster than ``full`` online; with the prescribed rate they are 416x (kg) and 97x (nl) faster,
  8 modes (demos/spinup_beam/expected). Their coupled steps cost 1.1-1.6 ms (kg) and 2-4
  ms (nl) against full's 11-15 ms (CPU time over the first 10 s at Omega = 4: kg 1.1-1.3
  ms, nl 2.1-2.2 ms; 1.6-1.9 and 3.5-4.1 ms at d996f1d, before 7dca9f3): 1.4 Newton
  residuals a step for kg and 1.9 for nl over the run (a Jacobian every 230 steps), each
  0.35 ms (kg) and 0.5 ms (nl) of numpy calls on 3-vectors and small matrices (the hub's
  and the panel's motion, the clamp loads, the panel's equations, the torque), and an
  output's consistent acceleration every 4th step; compiled whole, a kg step costs ~0.02
  ms. Exudyn's C++ body ran the same system 2-6x faster than flexdyn's ``linear`` then;
  ``linear`` now runs it 4x faster than Exudyn (0.22 s against 1.17 s at 2 rad/s, in
  different runs).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from flexdyn import models  # noqa: E402
from flexdyn.input import expr  # noqa: E402
from flexdyn.input.scene import dump_toml, load_scene, write_scene  # noqa: E402
from flexdyn.models.driver import RunOptions  # noqa: E402

DEMO = ROOT / "demos" / "spinup_beam" / "scene.toml"
T_SPIN = 15.0          # s: the spin-up's duration
HUB_FRACTION = 0.5     # I_hub / I_beam
HUB_MASS = 10.0        # kg (on the axis: it does not enter the hinge's equation)
BANDWIDTH = 1.0        # rad/s: w_c, below the first in-plane frequency 3.80 rad/s
ZETA = 1.0             # the rigid loop's damping ratio
MODELS = ("linear", "kg", "nl", "full")
SMALL = 0.05           # |tip u2| / L below which two models linear in q should agree


# --- the drive -------------------------------------------------------------------------


@dataclass(frozen=True)
class Drive:
    """The hub's torque law: feed-forward I_total alpha_ref plus PD on the spin-up's angle."""

    omega: float       # final spin Omega (rad/s)
    T: float           # spin-up time (s)
    inertia: float     # I_total (kg m^2)
    K: float           # N m / rad
    D: float           # N m s / rad

    @classmethod
    def tuned(cls, omega: float, T: float, inertia: float) -> "Drive":
        return cls(omega, T, inertia, inertia * BANDWIDTH**2, 2 * ZETA * inertia * BANDWIDTH)

    def reference(self, t):
        """(theta_ref, theta_dot_ref, alpha_ref) of spinup(Omega, T): with s = min(t, T),
        theta_dot_ref = (Omega/T)(s - (T/2 pi) sin(2 pi s/T)) and theta_ref its integral
        (Omega/T)(s^2/2 + (T/2 pi)^2 (cos(2 pi s/T) - 1)) + Omega (t - s)."""
        t = np.asarray(t, dtype=float)
        s, w, c = np.minimum(t, self.T), 2 * math.pi / self.T, self.T / (2 * math.pi)
        rate = self.omega / self.T
        theta = rate * (s**2 / 2 + c**2 * (np.cos(w * s) - 1)) + self.omega * (t - s)
        theta_dot = rate * (s - c * np.sin(w * s))
        alpha = rate * (1 - np.cos(w * s))          # zero for t >= T (cos(2 pi) = 1)
        return theta, theta_dot, alpha

    def torque(self, t, theta, theta_dot):
        ref, ref_dot, alpha = self.reference(t)
        return self.inertia * alpha + self.K * (ref - theta) + self.D * (ref_dot - theta_dot)

    def expression(self) -> str:
        """The same law as a scene expression (flexdyn/input/expr.py): few nodes, since the
        coupled models evaluate it (with its partials) in every Newton iteration."""
        s, w, c2 = f"min(t, {self.T!r})", 2 * math.pi / self.T, (self.T / (2 * math.pi))**2
        rate = self.omega / self.T
        theta_ref = (f"{rate!r}*({s}**2/2 + {c2!r}*(cos({w!r}*{s}) - 1)) "
                     f"+ {self.omega!r}*(t - {s})")
        return (f"{self.inertia * rate!r}*(1 - cos({w!r}*{s})) + {self.K!r}*({theta_ref} - theta)"
                f" + {self.D!r}*(spinup({self.omega!r}, {self.T!r}) - theta_dot)")


def check_expression(drive: Drive) -> float:
    """Largest difference between the scene expression and ``Drive.torque``, relative to
    the feed-forward's peak, on a grid of t and states around the reference."""
    e = expr.parse(drive.expression(), "torque", state=True)
    t = np.linspace(0, 2 * drive.T, 301)
    theta, theta_dot, _ = drive.reference(t)
    worst = 0.0
    for d in (-0.3, 0.0, 0.2):
        a = e.state_value(t, theta + d, theta_dot - d)
        b = drive.torque(t, theta + d, theta_dot - d)
        worst = max(worst, float(np.abs(a - b).max()))
    return worst / (drive.inertia * 2 * drive.omega / drive.T)


# --- the scene -------------------------------------------------------------------------


def beam_inertia(panel) -> float:
    """The rigid box 0 <= x1 <= L, |x2| <= w/2 about the x3 axis: m (L^2/3 + w^2/12)."""
    m = panel.material.rho * panel.length * panel.width * panel.thickness
    return m * (panel.length**2 / 3 + panel.width**2 / 12)


def carrier_scene(drive: Drive, hub_inertia: float, overrides: dict, out: Path) -> Path:
    """The demo's scene with its hub's prescribed rate replaced by the torque-driven hinge
    (a key cannot be removed by an override, so the hub table is rewritten), then
    ``overrides`` merged in by ``write_scene``."""
    data = tomllib.loads(DEMO.read_text())
    J = hub_inertia
    data["frames"]["hub"] = {"parent": "ground", "mass": HUB_MASS,
                             "inertia": [[J, 0, 0], [0, J, 0], [0, 0, J]],
                             "hinge": {"axis": [0, 0, 1], "torque": drive.expression()}}
    out.parent.mkdir(parents=True, exist_ok=True)
    raw = out.with_name(out.stem + "_raw.toml")
    raw.write_text(f"# {DEMO.name}, hub driven by a torque (bench/bench_carrier.py)\n"
                   + dump_toml(data))
    return write_scene(raw, overrides, out)


# --- runs ------------------------------------------------------------------------------


@dataclass
class Run:
    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    tip_u2: np.ndarray
    torque: np.ndarray
    H3: np.ndarray | None
    energy: np.ndarray | None
    online: float
    note: str = ""


def run_model(scene, model: str, dt: float, out: Path) -> Run:
    result = models.run(scene, RunOptions(model=model, dt=dt, out=out, quiet=True, plots=False))
    s, h, cols = result.summary, result.history, result.columns
    col = lambda name: h[:, 1 + cols.index(name)]          # noqa: E731
    note = "" if result.status == 0 else (
        f"exit {result.status} at t = {s['t_reached']:.4g} s: {s['reason']}")
    return Run(h[:, 0], col("hub.theta"), col("hub.theta_dot"), col("beam.tip.u2"),
               col("hub.torque"), col("system.H3"), col("system.energy"),
               s["wall_time_s"]["online"], note)


def rigid_run(drive: Drive, t: np.ndarray) -> Run:
    """Rigid wings: I_total theta_ddot = tau(t, theta, theta_dot) from rest (scipy, rtol
    1e-11); H3 = I_total theta_dot, E = I_total theta_dot^2 / 2."""
    t0 = time.perf_counter()
    sol = solve_ivp(lambda s, y: [y[1], drive.torque(s, y[0], y[1]) / drive.inertia],
                    (t[0], t[-1]), [0.0, 0.0], t_eval=t, rtol=1e-11, atol=1e-12,
                    method="DOP853")
    online = time.perf_counter() - t0
    theta, theta_dot = sol.y
    return Run(t, theta, theta_dot, np.zeros_like(t), drive.torque(t, theta, theta_dot),
               drive.inertia * theta_dot, drive.inertia * theta_dot**2 / 2, online)


def cumulative(t: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """int_0^t f at the even rows (composite Simpson on pairs of possibly unequal
    intervals); (times, integrals)."""
    n = (len(t) - 1) // 2
    h0, h1 = np.diff(t)[0:2 * n:2], np.diff(t)[1:2 * n:2]
    f0, f1, f2 = f[0:2 * n:2], f[1:2 * n + 1:2], f[2:2 * n + 1:2]
    pair = (h0 + h1) / 6 * ((2 - h1 / h0) * f0 + (h0 + h1)**2 / (h0 * h1) * f1
                            + (2 - h0 / h1) * f2)
    return t[0:2 * n + 1:2], np.concatenate([[0.0], np.cumsum(pair)])


def drift(t: np.ndarray, value: np.ndarray, rate: np.ndarray) -> float:
    """max |value - value(0) - int rate dt| / max |value|: a balance law's residual."""
    te, integral = cumulative(t, rate)
    v = np.interp(te, t, value)
    return float(np.abs(v - v[0] - integral).max() / np.abs(value).max())


# --- Exudyn's floating-frame modal body (optional) --------------------------------------

# Run by the interpreter given with --exudyn: the beam's M and K (flexdyn's finite-element
# matrices, no clamp applied), modes clamped at x1 = 0 by Exudyn
# (ComputeEigenModesWithBoundaryNodes), its ObjectFFRFreducedOrder (no geometric stiffness)
# fixed to a rigid hub on a revolute joint, the same torque law as a user-function load.
EXUDYN_WORKER = '''\
import math
import sys
import time

import numpy as np
import scipy.sparse as sp
import exudyn as exu
import exudyn.itemInterface as eii
from exudyn.FEM import FEMinterface, ObjectFFRFreducedOrderInterface

d = np.load(sys.argv[1])
omega, T, I_total, K, D = d["drive"]
dt, t_end, output_dt, rho_inf = d["steps"]


def reference(t):
    s, w, c = min(t, T), 2 * math.pi / T, T / (2 * math.pi)
    return ((omega / T) * (s**2 / 2 + c**2 * (math.cos(w * s) - 1)) + omega * (t - s),
            (omega / T) * (s - c * math.sin(w * s)), (omega / T) * (1 - math.cos(w * s)))


t0 = time.perf_counter()
fem = FEMinterface()
fem.nodes = {"Position": d["nodes"]}
n = 3 * len(d["nodes"])
fem.massMatrix = sp.csr_matrix((d["M_data"], d["M_indices"], d["M_indptr"]), shape=(n, n))
fem.stiffnessMatrix = sp.csr_matrix((d["K_data"], d["K_indices"], d["K_indptr"]), shape=(n, n))
fem.ComputeEigenModesWithBoundaryNodes(boundaryNodes=list(map(int, d["clamped"])),
                                       nEigenModes=int(d["n_modes"]), useSparseSolver=False)
frequencies = np.sqrt(fem.eigenValues[:int(d["n_modes"])])
cms = ObjectFFRFreducedOrderInterface(fem)

SC = exu.SystemContainer()
mbs = SC.AddSystem()
body = cms.AddObjectFFRFreducedOrder(mbs, positionRef=[0, 0, 0], initialVelocity=[0, 0, 0],
                                     initialAngularVelocity=[0, 0, 0], gravity=[0, 0, 0])
J = float(d["hub_inertia"])
ep0 = [1.0, 0.0, 0.0, 0.0]
n_hub = mbs.AddNode(eii.NodeRigidBodyEP(referenceCoordinates=[0, 0, 0] + ep0,
                                        initialVelocities=[0.0] * 7))
hub = mbs.AddObject(eii.ObjectRigidBody(mass=float(d["hub_mass"]),
                                        inertia=[J, J, J, 0, 0, 0], nodeNumber=n_hub))
ground = mbs.AddObject(eii.ObjectGround())
m_ground = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=ground))
m_hub = mbs.AddMarker(eii.MarkerBodyRigid(bodyNumber=hub))
m_frame = mbs.AddMarker(eii.MarkerNodeRigid(nodeNumber=body["nRigidBody"]))
mbs.AddObject(eii.ObjectJointGeneric(markerNumbers=[m_ground, m_hub],
                                     constrainedAxes=[1, 1, 1, 1, 1, 0]))   # the hinge
mbs.AddObject(eii.ObjectJointGeneric(markerNumbers=[m_hub, m_frame],
                                     constrainedAxes=[1, 1, 1, 1, 1, 1]))   # the clamp


def hub_state(t):
    R = np.asarray(mbs.GetNodeOutput(n_hub, exu.OutputVariableType.RotationMatrix)).reshape(3, 3)
    w = mbs.GetNodeOutput(n_hub, exu.OutputVariableType.AngularVelocity)
    ref = reference(t)[0]
    angle = math.atan2(R[1, 0], R[0, 0])
    return ref + (angle - ref + math.pi) % (2 * math.pi) - math.pi, w[2]


def torque(mbs_, t, load):
    theta, theta_dot = hub_state(t)
    ref, ref_dot, alpha = reference(t)
    return [0.0, 0.0, I_total * alpha + K * (ref - theta) + D * (ref_dot - theta_dot)]


load = mbs.AddLoad(eii.LoadTorqueVector(markerNumber=m_hub, loadVector=[0, 0, 0],
                                        loadVectorUserFunction=torque))
sensors = {
    "R": mbs.AddSensor(eii.SensorNode(nodeNumber=n_hub, storeInternal=True, writeToFile=False,
                                      outputVariableType=exu.OutputVariableType.RotationMatrix)),
    "w": mbs.AddSensor(eii.SensorNode(nodeNumber=n_hub, storeInternal=True, writeToFile=False,
                                      outputVariableType=exu.OutputVariableType.AngularVelocity)),
    "tip": mbs.AddSensor(eii.SensorSuperElement(
        bodyNumber=body["oFFRFreducedOrder"], meshNodeNumber=int(d["tip"]), storeInternal=True,
        writeToFile=False, outputVariableType=exu.OutputVariableType.DisplacementLocal)),
    "tau": mbs.AddSensor(eii.SensorLoad(loadNumber=load, storeInternal=True, writeToFile=False)),
}
mbs.Assemble()
settings = exu.SimulationSettings()
settings.timeIntegration.numberOfSteps = int(round(t_end / dt))
settings.timeIntegration.endTime = t_end
settings.timeIntegration.generalizedAlpha.spectralRadius = rho_inf
settings.timeIntegration.verboseMode = 0
settings.solution.file.write = False
settings.solution.sensors.writePeriod = output_dt
settings.show.statistics = False
offline = time.perf_counter() - t0
t1 = time.perf_counter()
try:
    ok, failure = bool(exu.SolveDynamic(mbs, settings)), ""
except Exception as err:          # a diverging run: keep the rows stored before it
    ok, failure = False, " ".join(str(err).split())[:200]
online = time.perf_counter() - t1
R = mbs.GetSensorStoredData(sensors["R"])
t = R[:, 0]
angle = np.unwrap(np.arctan2(R[:, 1 + 3], R[:, 1 + 0]))
np.savez(sys.argv[2], t=t, theta=angle, theta_dot=mbs.GetSensorStoredData(sensors["w"])[:, 3],
         tip_u2=mbs.GetSensorStoredData(sensors["tip"])[:, 2],
         torque=mbs.GetSensorStoredData(sensors["tau"])[:, 3], online=online, offline=offline,
         frequencies=frequencies, ok=ok, failure=failure, version=exu.__version__)
'''


def export_beam(scene, drive: Drive, hub_inertia: float, dt: float, path: Path) -> Path:
    """The beam's nodes, M and K (assembled from flexdyn's forms without the clamp), its
    clamped and tip nodes and the drive, for EXUDYN_WORKER."""
    from flexdyn.fem import compat
    from flexdyn.fem.modes import build_panel_model

    panel = scene.panels["beam"]
    model = build_panel_model(panel)
    X = model.V.tabulate_dof_coordinates()
    arrays = {}
    for name, form in (("M", model.forms.mass()), ("K", model.forms.elastic_stiffness())):
        indptr, indices, data = compat.assemble_matrix(compat.compile_form(form)).getValuesCSR()
        arrays.update({f"{name}_indptr": indptr, f"{name}_indices": indices, f"{name}_data": data})
    tip = np.asarray(panel.monitors["tip"], dtype=float)
    np.savez(path, nodes=X, clamped=np.flatnonzero(np.abs(X[:, 0]) < 1e-9 * panel.length),
             tip=int(np.argmin(np.linalg.norm(X - tip, axis=1))), n_modes=panel.n_modes,
             hub_mass=HUB_MASS, hub_inertia=hub_inertia,
             drive=[drive.omega, drive.T, drive.inertia, drive.K, drive.D],
             steps=[dt, scene.t_end, scene.output_dt, scene.rho_inf], **arrays)
    return path


def exudyn_run(python: str, scene, drive: Drive, hub_inertia: float, dt: float,
               out: Path) -> Run:
    out.mkdir(parents=True, exist_ok=True)
    worker = out / "exudyn_worker.py"
    worker.write_text(EXUDYN_WORKER)
    data_in = export_beam(scene, drive, hub_inertia, dt, out / "beam.npz")
    r = subprocess.run([python, str(worker), str(data_in), str(out / "result.npz")],
                       capture_output=True, text=True)
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or ["?"])[-1]
        raise RuntimeError(f"the Exudyn worker failed (exit {r.returncode}): {last}")
    d = np.load(out / "result.npz")
    note = (f"Exudyn {d['version']}, its clamped modes "
            f"{np.array2string(d['frequencies'][:4], precision=4)} rad/s, offline "
            f"{float(d['offline']):.1f} s")
    columns = [d[k] for k in ("t", "theta", "theta_dot", "tip_u2", "torque")]
    bad = ~np.isfinite(np.array(columns)).all(axis=0) | (np.abs(d["tip_u2"])
                                                         > scene.panels["beam"].length)
    if bad.any():        # the rows up to where the tip leaves the beam's length, as flexdyn
        n = int(np.argmax(bad))
        note += f"; diverged: |tip u2| > L (or not finite) at t = {d['t'][n]:.4g} s"
        columns = [c[:n] for c in columns]
    if not d["ok"]:
        note += f"; SolveDynamic failed: {d['failure']}"
    return Run(*columns, None, None, float(d["online"]), note)


# --- the table -------------------------------------------------------------------------


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def row(name: str, run: Run, rigid: Run, full: Run | None) -> str:
    n = len(run.t)
    lag = np.abs(run.theta - np.interp(run.t, rigid.t, rigid.theta)).max()
    if full is not None and name != "full":
        m = min(n, len(full.t))
        rate_err = f"{np.abs(run.theta_dot[:m] - full.theta_dot[:m]).max():10.3e}"
        tip_err = f"{rel_l2(run.tip_u2[:m], full.tip_u2[:m]):9.3%}"
        if not np.allclose(run.t[:m], full.t[:m], rtol=0, atol=1e-9):
            rate_err, tip_err = f"{'rows?':>10s}", f"{'rows?':>9s}"
    else:
        rate_err, tip_err = f"{'-':>10s}", f"{'-':>9s}"
    dH = f"{drift(run.t, run.H3, run.torque):9.2e}" if run.H3 is not None else f"{'-':>9s}"
    dE = (f"{drift(run.t, run.energy, run.torque * run.theta_dot):9.2e}"
          if run.energy is not None else f"{'-':>9s}")
    speed = (f"{full.online / run.online:8.1f}x" if full is not None
             and name not in ("full", "rigid") else f"{'-':>9s}")
    return (f"  {name:7s} {np.abs(run.tip_u2).max():9.4f} {lag:10.3e} {rate_err} {tip_err} "
            f"{dH} {dE} {run.online:9.2f} {speed}  {run.t[-1]:5.1f}")


HEADER = (f"  {'model':7s} {'tip u2':>9s} {'|th-th_r|':>10s} {'|w-w_full|':>10s} "
          f"{'tip err':>9s} {'H drift':>9s} {'E drift':>9s} {'online s':>9s} "
          f"{'speed-up':>9s}  {'t_end':>5s}\n"
          f"  {'':7s} {'peak m':>9s} {'peak rad':>10s} {'max rad/s':>10s} {'rel L2':>9s}")


def exudyn_against_linear(exudyn: Run, linear: Run, length: float) -> str:
    """The two floating-frame modal bodies without K_G compared while both tips stay within
    SMALL of the beam's length: beyond it they part by the terms of higher order in q
    that Exudyn's body keeps (its mass matrix depends on q) and flexdyn's linear drops, and
    once the spin passes the first frequency both diverge."""
    m = min(len(exudyn.t), len(linear.t))
    large = np.flatnonzero(np.maximum(np.abs(exudyn.tip_u2[:m]), np.abs(linear.tip_u2[:m]))
                           > SMALL * length)
    m = large[0] if large.size else m
    return (f"  exudyn against linear (t <= {exudyn.t[m - 1]:.4g} s, |tip u2| <= {SMALL:g} L): "
            f"tip u2 {rel_l2(exudyn.tip_u2[:m], linear.tip_u2[:m]):.3%} relative L2, hub rate "
            f"{np.abs(exudyn.theta_dot[:m] - linear.theta_dot[:m]).max():.2e} rad/s max; "
            f"online time linear / exudyn {linear.online / exudyn.online:.3g}")


def case(omega: float, names: list, args, overrides: dict, I_beam: float) -> None:
    """Run every model at final spin ``omega`` and print its table."""
    I_hub = HUB_FRACTION * I_beam
    drive = Drive.tuned(omega, T_SPIN, I_hub + I_beam)
    out = args.out / f"omega{omega:g}"
    path = carrier_scene(drive, I_hub, overrides, args.out / f"omega{omega:g}.toml")
    scene = load_scene(path)
    beam = scene.panels["beam"]
    print(f"Omega = {omega:g} rad/s, T = {T_SPIN:g} s: I_beam = {I_beam:.4g}, I_hub = "
          f"{I_hub:.4g} kg m^2, K = {drive.K:.4g} N m/rad, D = {drive.D:.4g} N m s/rad "
          f"(w_c = {BANDWIDTH:g} rad/s, zeta = {ZETA:g}); mesh {beam.mesh.nx} x "
          f"{beam.mesh.ny} x {beam.mesh.layers}, order {beam.mesh.order} ({beam.mesh.element}),"
          f" {beam.n_modes} modes; dt = {args.dt:g} s, t = 0..{scene.t_end:g} s; scene {path}")
    print(f"  torque expression = Drive.torque to {check_expression(drive):.1e}", flush=True)
    runs = {m: run_model(scene, m, args.dt, out / m) for m in names}
    if args.exudyn:
        runs["exudyn"] = exudyn_run(args.exudyn, scene, drive, I_hub, args.dt, out / "exudyn")
    notes = [f"  {name}: {run.note}" for name, run in runs.items() if run.note]
    if "exudyn" in runs and "linear" in runs:
        notes.append(exudyn_against_linear(runs["exudyn"], runs["linear"], beam.length))
    if not args.exudyn:
        notes.append("  exudyn: not run (--exudyn PYTHON, a Python with exudyn and scipy)")
    grid = max(runs.values(), key=lambda r: len(r.t)).t
    rigid, full = rigid_run(drive, grid), runs.get("full")
    print(f"  rigid wings: max |theta_rigid - theta_ref| = "
          f"{np.abs(rigid.theta - drive.reference(grid)[0]).max():.1e} rad")
    print(HEADER)
    print(row("rigid", rigid, rigid, full))
    for name, run in runs.items():
        print(row(name, run, rigid, full))
    print("\n".join(notes), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--omegas", default="2,4,6")
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--nx", type=int, default=None, help="elements along the beam (demo: 20)")
    ap.add_argument("--n-modes", type=int, default=None, help="modes (demo: 8)")
    ap.add_argument("--dt", type=float, default=0.005, help="one fixed step for every model")
    ap.add_argument("--t-end", type=float, default=30.0)
    ap.add_argument("--out", type=Path, default=None,
                    help="the runs (default: a temporary directory)")
    ap.add_argument("--exudyn", default=None,
                    help="a Python with exudyn and scipy: adds its ObjectFFRFreducedOrder")
    args = ap.parse_args()
    args.out = args.out or Path(tempfile.mkdtemp(prefix="carrier-"))
    overrides = {"t_end": args.t_end, "output_dt": 4 * args.dt}
    if args.nx is not None:
        overrides["panels.beam.mesh.nx"] = args.nx
    if args.n_modes is not None:
        overrides["panels.beam.n_modes"] = args.n_modes
    I_beam = beam_inertia(load_scene(DEMO).panels["beam"])
    t_start = time.perf_counter()
    for omega in args.omegas.split(","):
        case(float(omega), [m for m in args.models.split(",") if m], args, overrides, I_beam)
    print(f"total {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
