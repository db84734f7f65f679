"""Covariances of lrbo's depth fit (:func:`lrbo_lib.registration.refine_icp_depth`) at its
solution: the Tukey M-estimator's sandwich of independent residuals, and the share of a
smooth (spatially correlated) depth error whose amplitude the residuals show. Why each is
needed, and how they were chosen: :mod:`lrbo_lib.registration.depth` and
``benchmarks/FAULTS_LOG.md`` (*Low-frequency depth error*).
"""

from __future__ import annotations

import numpy as np

__all__ = ["tukey_sandwich_covariance", "correlated_field_covariance", "FIELD_CELL_RAD",
           "FIELD_SCALE_RAD"]

#: the cells of :func:`correlated_field_covariance`, radians of viewing angle (about the
#: scale of a structured-light camera's depth wobble; the simulated cell's field has
#: 16 x 12 nodes over 74 x 50 degrees, one per 4.6 x 4.2 degrees)
FIELD_CELL_RAD = float(np.radians(4.0))
#: ... and the distance between the field's independent nodes (its correlation scale)
FIELD_SCALE_RAD = float(np.radians(5.0))


def tukey_sandwich_covariance(J, r, c: float) -> np.ndarray:
    """Covariance (P, P) of a Tukey-biweight least-squares solution, ``A^-1 B A^-1``.

    ``J`` (N, P) are the residuals' derivatives, ``r`` (N,) the residuals at the solution,
    ``c`` the Tukey width (residuals beyond it have no weight). With ``psi(r) = r (1 -
    (r/c)^2)^2``: ``A = sum psi'(r) J^T J`` and ``B = sum psi(r)^2 J^T J`` (Huber's
    asymptotic covariance of an M-estimator). Unlike ``var(r) (J^T W J)^-1`` it does not
    take the residuals inside the window for the noise: when the noise is wide for the
    window (a noisier or farther camera), ``A`` shrinks and the covariance grows with the
    information the truncation lost. When ``A`` is not positive definite (most residuals
    near the edge of the window: the noise is far wider than it) the precision is unknown
    and every entry is inf, so that the predicted-error gate flags the result. Raises
    LinAlgError when singular.
    """
    u2 = (np.asarray(r) / c) ** 2
    inside = u2 < 1.0
    psi = np.where(inside, r * (1.0 - u2) ** 2, 0.0)
    dpsi = np.where(inside, (1.0 - u2) * (1.0 - 5.0 * u2), 0.0)
    A = (J * dpsi[:, None]).T @ J
    if np.linalg.eigvalsh(A).min() <= 0:
        return np.full((J.shape[1], J.shape[1]), np.inf)
    Ai = np.linalg.inv(A)
    return Ai @ ((J * (psi ** 2)[:, None]).T @ J) @ Ai


def _field_variance(a, v, S) -> float:
    """Maximum-likelihood ``s2`` of ``a ~ N(0, s2 S + diag(v))`` (cells whose white part
    ``v`` is large weigh little): a grid over 0 and 1e-12 .. 1e-4 m^2 (up to 10 mm at
    0.5 m), refined by golden section in log space. One eigendecomposition of
    ``V^-1/2 S V^-1/2`` makes each likelihood evaluation O(K)."""
    v = np.maximum(v, 1e-18)
    iv = 1.0 / np.sqrt(v)
    lam, Q = np.linalg.eigh(S * np.outer(iv, iv))
    lam = np.maximum(lam, 0.0)
    y2 = (Q.T @ (a * iv)) ** 2

    def nll(s2):  # up to the constant sum(log v)
        t = s2 * lam + 1.0
        return float(np.sum(np.log(t)) + np.sum(y2 / t))

    grid = np.concatenate([[0.0], np.logspace(-12, -4, 33)])
    best = grid[int(np.argmin([nll(x) for x in grid]))]
    if best > 0:
        lo, hi = np.log(best) - 0.3, np.log(best) + 0.3
        for _ in range(20):
            m1, m2 = lo + 0.382 * (hi - lo), lo + 0.618 * (hi - lo)
            if nll(np.exp(m1)) < nll(np.exp(m2)):
                hi = m2
            else:
                lo = m1
        best = float(np.exp(0.5 * (lo + hi)))
    return float(best)


def correlated_field_covariance(J, r, c_depth, points_cam, window: float, *,
                                cell_rad: float = FIELD_CELL_RAD,
                                scale_rad: float = FIELD_SCALE_RAD, min_cell_points: int = 8,
                                full: bool = False):
    """The pose covariance from a smooth depth error whose amplitude the residuals show.

    A camera's low-frequency depth error (structured-light wobble, multipath) moves
    neighbouring points together, so it does not average over the points as independent
    noise does, and no sandwich of independent residuals sees it. Model it as one depth
    shift ``a_k`` per cell of ``cell_rad`` x ``cell_rad`` of viewing angle (tangents
    ``x / z``, ``y / z`` of ``points_cam``), Gaussian with a variance that grows like the
    random noise, ``sigma_f^2 (z_k / 0.5 m)^4``, and correlated between cells as
    ``exp(-1.5 (d / scale_rad)^2)`` of their distance ``d`` (the correlation of a field
    interpolated between independent nodes ``scale_rad`` apart).

    ``J`` (N, P) are the residuals' derivatives and ``r`` (N,) the residuals at the
    solution, ``c_depth`` (N,) each residual's derivative by its point's depth (``n . R d``)
    and ``window`` the Tukey width. Each cell's shift is read from its residuals (one
    Newton step of the cell's own M-estimate) with its white part (the cell's sandwich).
    The shifts move the solution by ``-A^-1 sum_k g_k a_k`` with ``g_k = sum psi'(r_i) J_i
    c_i``, so the covariance is ``A^-1 G^T Cov(a) G A^-1`` (its top-left 6 x 6 returned).
    The residuals show only the part of the field the fit did not absorb, ``M a`` with ``M
    = I - (G / sum psi' c^2) A^-1 G^T``, and the smooth part it absorbs is the larger share
    of a correlated field: ``sigma_f^2`` is the maximum-likelihood variance of the read
    shifts under ``sigma_f^2 M Cov_1(a) M^T + diag(white)`` (restricted likelihood).

    Returns (covariance (6, 6), or (P, P) of every parameter with ``full``, or None; sigma_f
    in mm at 0.5 m or None; cells used): None where fewer than ``P + 3`` cells hold
    ``min_cell_points`` points."""
    J, r, c = np.asarray(J, float), np.asarray(r, float), np.asarray(c_depth, float)
    P = np.asarray(points_cam, float)
    n_par = J.shape[1]
    u2 = (r / window) ** 2
    inside = u2 < 1.0
    w = np.where(inside, (1.0 - u2) ** 2, 0.0)
    dpsi = np.where(inside, (1.0 - u2) * (1.0 - 5.0 * u2), 0.0)
    tan = P[:, :2] / P[:, 2:3]
    ij = np.floor(tan / cell_rad).astype(np.int64)
    _, cell, counts = np.unique(ij, axis=0, return_inverse=True, return_counts=True)
    cell = cell.ravel()
    K0 = len(counts)
    sd_cc = np.bincount(cell, dpsi * c * c, K0)
    s_psi = np.bincount(cell, w * r * c, K0)
    nw = np.bincount(cell, inside.astype(float), K0)
    use = (nw >= min_cell_points) & (sd_cc > 0)
    K = int(use.sum())
    if K < n_par + 3:
        return None, None, K
    den = np.where(use, sd_cc, 1.0)
    a = (s_psi / den)[use]
    v = (np.bincount(cell, (w * r * c) ** 2, K0) / den ** 2)[use]
    centre = np.column_stack([np.bincount(cell, tan[:, i], K0) for i in (0, 1)]) / counts[:, None]
    centre = centre[use]
    d2 = np.sum((centre[:, None, :] - centre[None, :, :]) ** 2, axis=2)
    Rho = np.exp(-1.5 * d2 / scale_rad ** 2)
    sg = ((np.bincount(cell, P[:, 2], K0) / counts)[use] / 0.5) ** 2
    S = Rho * np.outer(sg, sg)  # the field's covariance between the cells, per unit sigma_f^2
    G = np.zeros((K0, n_par))
    np.add.at(G, cell, J * (dpsi * c)[:, None])
    G = G[use]
    try:
        Ai = np.linalg.inv((J * dpsi[:, None]).T @ J)
        # the residuals show the field less what the fit absorbed: a - (G / sd_cc) A^-1 G^T a
        M = np.eye(K) - (G / sd_cc[use][:, None]) @ Ai @ G.T
        sig2 = _field_variance(a, v, M @ S @ M.T)
    except np.linalg.LinAlgError:
        return None, None, K
    C = Ai @ (G.T @ (sig2 * S) @ G) @ Ai
    return (C if full else C[:6, :6]), 1000.0 * float(np.sqrt(sig2)), K
