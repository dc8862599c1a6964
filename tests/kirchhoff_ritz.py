"""Ritz reference model of a thin Kirchhoff cantilever plate (numpy/scipy only).

Plate 0 <= x <= a, -b/2 <= y <= b/2, clamped along x = 0 (w = w_x = 0), the
other three edges free.  With D = E h^3 / (12 (1 - nu^2)) the energies are

    U = D/2 int [(w_xx + w_yy)^2 - 2 (1 - nu) (w_xx w_yy - w_xy^2)] dA,
    W = int q w dA,        T = rho h / 2 int w_t^2 dA.

Trial space: w = sum_mn c_mn X_m(x) Y_n(y), where X_m'' is the Legendre
polynomial P_m mapped to [0, a] (X_m is P_m integrated twice from x = 0, so
X_m(0) = X_m'(0) = 0), and Y_n = P_n mapped to [-b/2, b/2].  The 1-D integrals
are exact (Gauss-Legendre); the 2-D matrices are Kronecker products.  Even and
odd Y_n decouple (the plate is symmetric in y), giving two blocks.

Convergence is algebraic, not exponential, because the clamped/free corners
(0, +-b/2) are singular.  The defaults give ~1e-7 relative on w and ~1e-6 on
the first 20 frequencies of a 2 x 1.2 plate.  Run this file for the checks.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import legendre as L
from scipy.linalg import cho_factor, cho_solve, cholesky, eigh, solve_triangular
from scipy.sparse.linalg import LinearOperator, eigsh

NX, NY = 52, 36  # default numbers of polynomials in x and y


def _coefs(nx: int, ny: int, a: float, b: float) -> tuple[list, list]:
    """Legendre coefficients (columns) of [X, X', X''] and [Y, Y', Y''] in x, y."""
    ix, iy = np.eye(nx), np.eye(ny)
    cx = [L.legint(ix, 2, lbnd=-1) * (a / 2) ** 2, L.legint(ix, 1, lbnd=-1) * (a / 2), ix]
    cy = [iy, L.legder(iy, 1) * (2 / b), L.legder(iy, 2) * (2 / b) ** 2]
    return cx, cy


def _grams(coefs: list, npts: int, jac: float) -> dict[str, np.ndarray]:
    """Exact 1-D integrals int f_i^(p) f_j^(q) for pq = 00, 11, 22, 20, and int f_i."""
    t, wts = L.leggauss(npts)
    v = [L.legval(t, c) for c in coefs]  # v[p][i, k] = f_i^(p)(t_k)
    g = {f"{p}{q}": (v[p] * wts * jac) @ v[q].T for p, q in ((0, 0), (1, 1), (2, 2), (2, 0))}
    g["1"] = v[0] @ wts * jac
    return g


def _blocks(a: float, b: float, nu: float, nx: int, ny: int) -> list[tuple]:
    """(K/D, M/(rho h), f/q) for the even and odd Y_n blocks (dofs c_mn, row-major).

    K is the Hessian of U, M that of T / omega^2 and f the gradient of W.
    """
    cx, cy = _coefs(nx, ny, a, b)
    gx, gy = _grams(cx, nx + 3, a / 2), _grams(cy, ny + 2, b / 2)
    out = []
    for p in range(min(ny, 2)):
        g = {k: v[p::2, p::2] if v.ndim == 2 else v[p::2] for k, v in gy.items()}
        cross = np.kron(gx["20"], g["20"].T)  # int w_xx w_yy
        K = (np.kron(gx["22"], g["00"]) + np.kron(gx["00"], g["22"])
             + nu * (cross + cross.T) + 2 * (1 - nu) * np.kron(gx["11"], g["11"]))
        out.append((K, np.kron(gx["00"], g["00"]), np.kron(gx["1"], g["1"])))
    return out


def _rigidity(E: float, h: float, nu: float) -> float:
    """Bending stiffness D = E h^3 / (12 (1 - nu^2))."""
    return E * h**3 / (12 * (1 - nu**2))


def _largest(M: np.ndarray, K: np.ndarray, k: int) -> np.ndarray:
    """k largest mu of M c = mu K c by Lanczos on U^-T M U^-1, K = U^T U.

    Cholesky of K is insensitive to its strong diagonal grading (narrow
    plates, high degree), whereas eigh(K, M) loses the low frequencies.
    """
    N = K.shape[0]
    if k >= N - 1:
        return eigh(M, K, eigvals_only=True)[N - k:]
    U = cholesky(K, check_finite=False)
    op = LinearOperator(K.shape, dtype=float, matvec=lambda v: solve_triangular(
        U, M @ solve_triangular(U, v, check_finite=False), trans="T", check_finite=False))
    return eigsh(op, k, which="LA", v0=np.ones(N), return_eigenvectors=False)


def static_deflection(a: float, b: float, h: float, E: float, nu: float, q: float,
                      points: np.ndarray, nx: int = NX, ny: int = NY) -> np.ndarray:
    """Deflection under uniform pressure q: minimiser of U - int q w dA.

    Parameters
    ----------
    a, b, h : float
        Length (clamped edge at x = 0), width (y in [-b/2, b/2]) and thickness.
    E, nu : float
        Young's modulus and Poisson ratio.
    q : float
        Uniform transverse pressure (force per area), positive along w.
    points : array_like, shape (k, 2)
        (x, y) evaluation points.
    nx, ny : int
        Number of polynomials in x and y.

    Returns
    -------
    np.ndarray, shape (k,)
        Transverse deflection w at the points.
    """
    K, _, f = _blocks(a, b, nu, nx, ny)[0]  # odd Y_n carry no load: block 0 only
    c = cho_solve(cho_factor(_rigidity(E, h, nu) * K), q * f).reshape(nx, -1)
    p, (cx, cy) = np.atleast_2d(np.asarray(points, dtype=float)), _coefs(nx, ny, a, b)
    X, Y = L.legval(2 * p[:, 0] / a - 1, cx[0]), L.legval(2 * p[:, 1] / b, cy[0][:, 0::2])
    return np.einsum("ik,ij,jk->k", X, c, Y)


def frequencies(a: float, b: float, h: float, E: float, nu: float, rho: float,
                n: int, nx: int = NX, ny: int = NY) -> np.ndarray:
    """Lowest natural circular frequencies: omega^2 = stationary values of U / (T / omega^2).

    Parameters
    ----------
    a, b, h, E, nu : float
        Geometry and elastic constants as in `static_deflection`.
    rho : float
        Mass density (T = rho h / 2 int w_t^2 dA).
    n : int
        Number of frequencies returned (n <= nx * ny).
    nx, ny : int
        Number of polynomials in x and y.

    Returns
    -------
    np.ndarray, shape (n,)
        Ascending circular frequencies omega (rad/s).
    """
    D, mu = _rigidity(E, h, nu), []
    for K, M, _ in _blocks(a, b, nu, nx, ny):  # M c = omega^-2 K c
        mu.append(_largest(rho * h * M, D * K, min(n, K.shape[0])))
    return 1.0 / np.sqrt(np.sort(np.concatenate(mu))[::-1][:n])


if __name__ == "__main__":
    np.set_printoptions(precision=8, linewidth=110)
    a, b, h, E, rho, D = 1.0, 0.02, 1e-3, 1e9, 1.0, _rigidity(1e9, 1e-3, 0.0)  # a/b = 50
    w = static_deflection(a, b, h, E, 0.0, 1.0, [(a, 0.0)])[0]
    lam = frequencies(a, b, h, E, 0.0, rho, 2) / np.sqrt(D / (rho * h * a**4))  # nu = 0
    print("beam: w_tip / (q a^4 / 8D) =", w * 8 * D, " (beta L)^2 =", lam, "[3.5160 22.0345]")
    print("Leissa square, nu = 0.3:", frequencies(1, 1, 1, 1, 0.3, 1, 5) / np.sqrt(_rigidity(1, 1, 0.3)),
          "[3.471 8.51 21.3 27.2 30.9]")
    print("NAFEMS FV16 (Hz):", frequencies(10, 10, 0.05, 2e11, 0.3, 8000, 5) / (2 * np.pi),
          "[0.421 1.029 2.582 3.306 3.753]")
    case, pts = (2.0, 1.2, 0.002, 7e10, 0.3), [(2.0, 0.0), (1.0, 0.0), (2.0, 0.6), (2.0, -0.6)]
    for nx, ny in ((NX, NY), (NX + 16, NY + 16)):  # convergence check
        print(f"2.0 x 1.2 x 0.002, nx={nx} ny={ny}: w [m] =", static_deflection(*case, 1.0, pts, nx, ny))
        print("omega [rad/s] =", frequencies(*case, 2766.0, 20, nx, ny))
