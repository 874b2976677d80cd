"""Compiled per-particle kernels of the unscented filters' bearing-range hot path (numba).

The numpy code in :mod:`slamkit.filtering.ufastslam_updates` (``pose_update``,
``landmark_update``, on stacked sigma points for any sensor) is the reference; these kernels
compute the same equations for a bearing-range sensor in explicit algebra, one particle at a time
inside compiled loops (equation numbers as in :mod:`slamkit.filtering.ufastslam`). The proposal
is a chain of small dependent UKF updates (eqs. 27-29 "repeated per observed landmark", about 17
per step on sim-floor): in numpy each costs a few dozen array operations on ``(N, 7..11)``
arrays, ~200 µs of per-call overhead whatever ``N``; compiled, one update of one particle is a
few hundred floating-point operations.

Kernels (all arrays float64 and C-contiguous, booleans as ``bool_``):

- :func:`psd_roots` — the ``"cholesky-psd"`` root of a batch ``(M, n, n)`` with the semantics of
  :func:`~slamkit.filtering.unscented.cholesky_psd_fast`: the Cholesky factor of
  ``S + 10⁻¹² max_i S_ii I`` for every matrix; if that fails for any matrix of the batch, the
  semi-definite factor :func:`~slamkit.filtering.unscented.cholesky_psd` of every matrix; a
  matrix with a non-finite entry is reported (index ≥ 0) for the caller to raise.
- :func:`proposal_br` — the sequential (iterated) UKF proposal over a step's observations
  (eqs. 27-29, 37; Yan et al. 2011, eqs. 24-29), with the pose root taken before each update
  over the whole particle batch, as the numpy path does.
- :func:`landmark_update_br` — the (iterated) UKF landmark update of a batch of distinct
  landmarks (eqs. 31-35; Yan et al. 2011, eq. 30).

The kernels never raise: they return the index of the first bad matrix (−1 when none), and the
wrappers in :mod:`slamkit.filtering.ufastslam_updates` turn it into an
:class:`~slamkit.errors.EstimatorError` naming the particle.

``cache=True``: the first call in a fresh environment compiles (measured 3-10 s on the shared
2-core machine) and writes the machine code next to this file (``__pycache__``) or, where that is
not writable (a read-only clone), to numba's user-wide cache directory (``~/.cache/numba``;
``NUMBA_CACHE_DIR`` overrides both); later processes load it (~0.5 s). Where no cache directory is
writable at all numba refuses ``cache=True`` at import; the kernels are then compiled without the
on-disk cache, once per process (:func:`_jit`).

References
----------
C. Kim, R. Sakthivel, W. K. Chung, "Unscented FastSLAM", IEEE T-RO 24(4), 2008 (as restated in
the Hf SLAM paper, §2.3).
X. Yan, C. Zhao, J. Xiao, "A novel FastSLAM algorithm based on iterated unscented Kalman filter",
ROBIO 2011.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

__all__ = ["landmark_update_br", "proposal_br", "psd_roots"]


def _jit(f: Callable[..., Any]) -> Any:
    """``numba.njit(cache=True)``, or ``numba.njit`` where numba finds no writable cache
    directory (it raises ``RuntimeError`` at decoration then)."""
    try:
        return numba.njit(cache=True)(f)
    except RuntimeError:
        return numba.njit(f)


_PI = math.pi
_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_LOG_2PI = math.log(2.0 * math.pi)


@_jit
def _wrap(a: float) -> float:
    """``wrap`` of :mod:`slamkit.geometry`: ``(a + π) mod 2π − π``."""
    return (a + _PI) % _TWO_PI - _PI


@_jit
def _wrap_residual(a: float) -> float:
    """``a − 2π rint(a / 2π)`` (``ufastslam_updates._wrap_residual``)."""
    return a - _TWO_PI * np.rint(a * _INV_TWO_PI)


@_jit
def _sensor_pose(
    p0: float, p1: float, p2: float, o0: float, o1: float, o2: float
) -> tuple[float, float, float]:
    """The sensor's pose ``(p0, p1, p2) ⊕ (o0, o1, o2)`` (``geometry.compose``)."""
    c, sn = math.cos(p2), math.sin(p2)
    return p0 + c * o0 - sn * o1, p1 + sn * o0 + c * o1, _wrap(p2 + o2)


@_jit
def _max_diagonal(S: np.ndarray) -> float:
    """``max_i S_ii`` of a square matrix (the scale of the jitter and of the pivot floor)."""
    mx = S[0, 0]
    for i in range(1, S.shape[0]):
        if S[i, i] > mx:
            mx = S[i, i]
    return mx


@_jit
def _chol_jitter(S: np.ndarray, jitter: float, L: np.ndarray) -> bool:
    """Cholesky factor of ``S + jitter · max_i S_ii · I`` into ``L``; False where a pivot is not
    positive (LAPACK's failure)."""
    n = S.shape[0]
    mx = _max_diagonal(S)
    scale = jitter * mx
    for j in range(n):
        d = S[j, j] + scale
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        piv = math.sqrt(d)
        L[j, j] = piv
        for i in range(j + 1, n):
            num = S[i, j]
            for k in range(j):
                num -= L[i, k] * L[j, k]
            L[i, j] = num / piv
        for i in range(j):
            L[i, j] = 0.0
    return True


@_jit
def _chol_semidefinite(S: np.ndarray, tol: float, L: np.ndarray) -> None:
    """``unscented.cholesky_psd`` of one matrix: pivots at or below ``tol · max_i S_ii`` and their
    columns set to zero."""
    n = S.shape[0]
    mx = _max_diagonal(S)
    floor = tol * mx
    for i in range(n):
        for k in range(n):
            L[i, k] = 0.0
    for j in range(n):
        d = S[j, j]
        for k in range(j):
            d = d - L[j, k] * L[j, k]
        piv = math.sqrt(d) if d > floor else 0.0
        L[j, j] = piv
        inv = 1.0 / piv if piv > 0.0 else 0.0
        for i in range(j + 1, n):
            num = S[i, j]
            for k in range(j):
                num = num - L[i, k] * L[j, k]
            L[i, j] = num * inv


@_jit
def psd_roots(S: np.ndarray, out: np.ndarray, jitter: float, tol: float) -> int:
    """``"cholesky-psd"`` roots of ``S (M, n, n)`` into ``out`` (see the module docstring).

    Returns −1, or the index of the first matrix with a non-finite entry (then ``out`` is not
    meaningful)."""
    M = S.shape[0]
    ok = True
    for m in range(M):
        if not _chol_jitter(S[m], jitter, out[m]):
            ok = False
            break
    if ok:
        return -1
    n = S.shape[1]
    for m in range(M):
        for i in range(n):
            for k in range(n):
                if not math.isfinite(S[m, i, k]):
                    return m
    for m in range(M):
        _chol_semidefinite(S[m], tol, out[m])
    return -1


@_jit
def _pose_update_one(
    x: np.ndarray,
    P: np.ndarray,
    A: np.ndarray,
    mu: np.ndarray,
    lm_root: np.ndarray,
    n: int,
    j: int,
    use_lm: bool,
    z: np.ndarray,
    R: np.ndarray,
    offset: np.ndarray,
    use_offset: bool,
    wm: np.ndarray,
    wc: np.ndarray,
    gamma: float,
    iterations: int,
    work: np.ndarray,
) -> float:
    """One (iterated) UKF pose update of particle ``n`` by row ``j``, in place on ``x[n]``,
    ``P[n]`` (``ufastslam_updates.pose_update`` for a single particle); returns the log-weight
    factor. ``A (N, 3, 3)`` the pose roots, ``lm_root (N, J, 2, 2)`` the landmark roots.

    Sigma points: centre, pose ± (``γ A`` columns), then with ``use_lm`` landmark ±
    (``γ B`` columns) at the centre pose. ``work (12, S)`` is scratch. The arrays are indexed
    in place (no per-call views or allocations: at 11 sigma points their reference counting cost
    as much as the arithmetic).

    ``sin``/``cos`` of a predicted bearing ``atan2(Δy, Δx) − θ`` are taken from ``Δ/r`` and the
    heading's ``cos θ``, ``sin θ`` (computed once per pose point and rotated by the rigid shift of
    a later iteration): one ``atan2`` and one square root per sigma point."""
    S = wm.shape[0]
    g = gamma
    gw = g * wc[1]
    # work rows: 0 Δx, 1 Δy, 2 θ, 3-5 their first-iteration values, 6 Δr, 7 Δb, 8-11 cos/sin θ
    r00, r01, r11 = R[j, 0, 0], R[j, 0, 1], R[j, 1, 1]
    if use_offset:
        oc0, oc1, oc2 = offset[0], offset[1], offset[2]
    else:
        oc0 = oc1 = oc2 = 0.0
    a00, a01, a02 = A[n, 0, 0], A[n, 0, 1], A[n, 0, 2]
    a10, a11, a12 = A[n, 1, 0], A[n, 1, 1], A[n, 1, 2]
    a20, a21, a22 = A[n, 2, 0], A[n, 2, 1], A[n, 2, 2]
    m0, m1 = mu[n, j, 0], mu[n, j, 1]
    y0 = y1 = y2 = 0.0
    logw = 0.0
    a = b = d = det = 1.0
    Gr0 = Gr1 = Gr2 = Gb0 = Gb1 = Gb2 = 0.0
    for it in range(iterations):  # IUKF iterations (Yan et al. 2011, eq. 29)
        if it > 0 and not use_offset:  # the points move rigidly by A y (no lever arm)
            s0 = a00 * y0 + a01 * y1 + a02 * y2
            s1 = a10 * y0 + a11 * y1 + a12 * y2
            s2 = a20 * y0 + a21 * y1 + a22 * y2
            c2, sn2 = math.cos(s2), math.sin(s2)
            for s in range(S):
                work[0, s] = work[3, s] - s0
                work[1, s] = work[4, s] - s1
                work[2, s] = work[5, s] + s2
                work[8, s] = work[10, s] * c2 - work[11, s] * sn2  # cos, sin of θ + s2
                work[9, s] = work[11, s] * c2 + work[10, s] * sn2
        else:
            xc0, xc1, xc2 = x[n, 0], x[n, 1], x[n, 2]
            if it > 0:
                xc0 += a00 * y0 + a01 * y1 + a02 * y2
                xc1 += a10 * y0 + a11 * y1 + a12 * y2
                xc2 += a20 * y0 + a21 * y1 + a22 * y2
            for s in range(7):  # eq. 22 around x_i: centre, +γA_k, −γA_k
                p0, p1, p2 = xc0, xc1, xc2
                if s > 0:
                    k = (s - 1) % 3
                    sg = 1.0 if s < 4 else -1.0
                    p0 = xc0 + sg * (g * A[n, 0, k])
                    p1 = xc1 + sg * (g * A[n, 1, k])
                    p2 = xc2 + sg * (g * A[n, 2, k])
                if use_offset:
                    p0, p1, p2 = _sensor_pose(p0, p1, p2, oc0, oc1, oc2)
                work[0, s] = m0 - p0  # landmark − sensor
                work[1, s] = m1 - p1
                work[2, s] = p2
                work[8, s] = math.cos(p2)
                work[9, s] = math.sin(p2)
            if use_lm:  # joint points: landmark ± γ B_k at the centre pose
                for s in range(7, 11):
                    k = (s - 7) % 2
                    sg = 1.0 if s < 9 else -1.0
                    work[0, s] = work[0, 0] + sg * (g * lm_root[n, j, 0, k])
                    work[1, s] = work[1, 0] + sg * (g * lm_root[n, j, 1, k])
                    work[2, s] = work[2, 0]
                    work[8, s] = work[8, 0]
                    work[9, s] = work[9, 0]
            for s in range(S):
                work[3, s] = work[0, s]
                work[4, s] = work[1, s]
                work[5, s] = work[2, s]
                work[10, s] = work[8, s]
                work[11, s] = work[9, s]
        # eq. 27: ζ_i = h(χ_i), their mean (bearing on the circle) and P_vv = P_zz + R
        rh = 0.0
        ss = 0.0
        cs = 0.0
        for s in range(S):
            ex, ey = work[0, s], work[1, s]
            r = math.hypot(ex, ey)
            br = math.atan2(ey, ex) - work[2, s]
            work[6, s] = r
            work[7, s] = br
            rh += r * wm[s]
            if r > 0.0:  # sin, cos of atan2(Δy, Δx) − θ
                ss += ((ey * work[8, s] - ex * work[9, s]) / r) * wm[s]
                cs += ((ex * work[8, s] + ey * work[9, s]) / r) * wm[s]
            else:
                ss += math.sin(br) * wm[s]
                cs += math.cos(br) * wm[s]
        bh = math.atan2(ss, cs)
        pa = pb = pd = 0.0
        for s in range(S):
            dr_s = work[6, s] - rh
            db_s = _wrap_residual(work[7, s] - bh)
            work[6, s] = dr_s
            work[7, s] = db_s
            pa += dr_s * dr_s * wc[s]
            pb += dr_s * db_s * wc[s]
            pd += db_s * db_s * wc[s]
        a = pa + r00
        b = pb + r01
        d = pd + r11
        det = a * d - b * b
        # P_xz = A G (eq. 28), G = γ w_c (Δζ⁺ − Δζ⁻)
        Gr0 = gw * (work[6, 1] - work[6, 4])
        Gr1 = gw * (work[6, 2] - work[6, 5])
        Gr2 = gw * (work[6, 3] - work[6, 6])
        Gb0 = gw * (work[7, 1] - work[7, 4])
        Gb1 = gw * (work[7, 2] - work[7, 5])
        Gb2 = gw * (work[7, 3] - work[7, 6])
        er = z[j, 0] - rh
        eb = _wrap_residual(z[j, 1] - bh)
        if it > 0:  # ν + Gᵀ y (Yan et al. 2011, eq. 29)
            er = er + (Gr0 * y0 + Gr1 * y1 + Gr2 * y2)
            eb = eb + (Gb0 * y0 + Gb1 * y1 + Gb2 * y2)
        sr = (d * er - b * eb) / det  # P_vv⁻¹ e
        sb = (a * eb - b * er) / det
        if it == 0:  # weight factor (eq. 37)
            logw = -0.5 * (er * sr + eb * sb + math.log(det) + 2.0 * _LOG_2PI)
        y0 = Gr0 * sr + Gb0 * sb  # x_{i+1} = x + A y
        y1 = Gr1 * sr + Gb1 * sb
        y2 = Gr2 * sr + Gb2 * sb
    x0 = x[n, 0] + (a00 * y0 + a01 * y1 + a02 * y2)
    x1 = x[n, 1] + (a10 * y0 + a11 * y1 + a12 * y2)
    x2 = x[n, 2] + (a20 * y0 + a21 * y1 + a22 * y2)
    x[n, 0] = x0
    x[n, 1] = x1
    x[n, 2] = _wrap(x2)
    # P − K P_vv Kᵀ = P − A H Aᵀ with H = G P_vv⁻¹ Gᵀ (eq. 29); V = A G (3 × 2), so
    # A H Aᵀ = V P_vv⁻¹ Vᵀ
    v0r = a00 * Gr0 + a01 * Gr1 + a02 * Gr2
    v1r = a10 * Gr0 + a11 * Gr1 + a12 * Gr2
    v2r = a20 * Gr0 + a21 * Gr1 + a22 * Gr2
    v0b = a00 * Gb0 + a01 * Gb1 + a02 * Gb2
    v1b = a10 * Gb0 + a11 * Gb1 + a12 * Gb2
    v2b = a20 * Gb0 + a21 * Gb1 + a22 * Gb2
    i00, i01, i11 = d / det, -b / det, a / det  # P_vv⁻¹
    w0r, w0b = v0r * i00 + v0b * i01, v0r * i01 + v0b * i11  # V P_vv⁻¹
    w1r, w1b = v1r * i00 + v1b * i01, v1r * i01 + v1b * i11
    w2r, w2b = v2r * i00 + v2b * i01, v2r * i01 + v2b * i11
    k00 = w0r * v0r + w0b * v0b
    k11 = w1r * v1r + w1b * v1b
    k22 = w2r * v2r + w2b * v2b
    k01 = 0.5 * ((w0r * v1r + w0b * v1b) + (w1r * v0r + w1b * v0b))
    k02 = 0.5 * ((w0r * v2r + w0b * v2b) + (w2r * v0r + w2b * v0b))
    k12 = 0.5 * ((w1r * v2r + w1b * v2b) + (w2r * v1r + w2b * v1b))
    p01 = 0.5 * (P[n, 0, 1] + P[n, 1, 0]) - k01  # symmetrised
    p02 = 0.5 * (P[n, 0, 2] + P[n, 2, 0]) - k02
    p12 = 0.5 * (P[n, 1, 2] + P[n, 2, 1]) - k12
    P[n, 0, 0] -= k00
    P[n, 1, 1] -= k11
    P[n, 2, 2] -= k22
    P[n, 0, 1] = P[n, 1, 0] = p01
    P[n, 0, 2] = P[n, 2, 0] = p02
    P[n, 1, 2] = P[n, 2, 1] = p12
    return logw


@_jit
def proposal_br(
    x: np.ndarray,
    P: np.ndarray,
    mu: np.ndarray,
    lm_root: np.ndarray,
    use_lm: bool,
    has: np.ndarray,
    z: np.ndarray,
    R: np.ndarray,
    offset: np.ndarray,
    use_offset: bool,
    wm: np.ndarray,
    wc: np.ndarray,
    gamma: float,
    iterations: int,
    jitter: float,
    tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """The sequential (iterated) UKF proposal of every particle over a step's observations
    (``ufastslam_updates.proposal`` with ``mode="sequential"`` for a bearing-range sensor).

    ``x (N, 3)``, ``P (N, 3, 3)``; per observation ``j`` in order: landmark means
    ``mu (N, J, 2)``, roots of their covariances ``lm_root (N, J, 2, 2)`` (joint points when
    ``use_lm``), which particles have it ``has (N, J)``, ``z (J, 2)``, ``R (J, 2, 2)``. ``wm``,
    ``wc``, ``gamma`` are the 3- or 5-dimensional sigma weights. Returns
    ``(x⁺, P⁺, Δ log w, bad particle, bad row)`` (``−1, −1`` when every root was finite)."""
    N, J = has.shape
    x = x.copy()
    P = P.copy()
    dlogw = np.zeros(N)
    A = np.empty((N, 3, 3))
    work = np.empty((12, wm.shape[0]))
    for j in range(J):  # the observations of one step, in order (eq. 27-29 repeated)
        anyh = False
        for n in range(N):
            if has[n, j]:
                anyh = True
                break
        if not anyh:
            continue
        bad = psd_roots(P, A, jitter, tol)  # the pose root of every particle, as one batch
        if bad >= 0:
            return x, P, dlogw, bad, j
        for n in range(N):  # particles, compiled
            if has[n, j]:
                dlogw[n] += _pose_update_one(
                    x,
                    P,
                    A,
                    mu,
                    lm_root,
                    n,
                    j,
                    use_lm,
                    z,
                    R,
                    offset,
                    use_offset,
                    wm,
                    wc,
                    gamma,
                    iterations,
                    work,
                )
    return x, P, dlogw, -1, -1


@_jit
def landmark_update_br(
    x: np.ndarray,
    mu: np.ndarray,
    Sigma: np.ndarray,
    z: np.ndarray,
    R: np.ndarray,
    offset: np.ndarray,
    use_offset: bool,
    wm: np.ndarray,
    wc: np.ndarray,
    gamma: float,
    iterations: int,
    jitter: float,
    tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """(Iterated) UKF update of landmarks ``N(μ, Σ)`` ``(N, J, 2)`` seen from poses ``x (N, 3)``
    by ``z (J, 2)``, ``R (J, 2, 2)`` (``ufastslam_updates.landmark_update``; eqs. 31-35, Yan et
    al. 2011, eq. 30). ``wm``, ``wc``, ``gamma``: the 2-dimensional sigma weights. Returns
    ``(μ⁺, Σ⁺, ν, S, bad)``: the innovation and its covariance at the prior mean, and −1 or the
    flat index ``n J + j`` of the first non-finite Σ."""
    N, J = mu.shape[0], mu.shape[1]
    mu_new = np.empty_like(mu)
    Sig_new = np.empty_like(Sigma)
    nu0 = np.empty((N, J, 2))
    S0 = np.empty((N, J, 2, 2))
    Bs = np.empty((N * J, 2, 2))
    bad = psd_roots(Sigma.reshape(N * J, 2, 2), Bs, jitter, tol)
    if bad >= 0:
        return mu_new, Sig_new, nu0, S0, bad
    g = gamma
    gw = g * wc[1]
    dr = np.empty(5)
    db = np.empty(5)
    for n in range(N):
        s0, s1, s2 = x[n, 0], x[n, 1], x[n, 2]
        if use_offset:
            s0, s1, s2 = _sensor_pose(s0, s1, s2, offset[0], offset[1], offset[2])
        cth, sth = math.cos(s2), math.sin(s2)
        for j in range(J):
            nj = n * J + j
            r00, r01, r11 = R[j, 0, 0], R[j, 0, 1], R[j, 1, 1]
            y0 = y1 = 0.0
            a = b = d = det = 1.0
            Gr0 = Gr1 = Gb0 = Gb1 = 0.0
            for it in range(iterations):  # IUKF iterations (Yan et al. 2011, eq. 30)
                mc0, mc1 = mu[n, j, 0], mu[n, j, 1]
                if it > 0:
                    mc0 = mc0 + (Bs[nj, 0, 0] * y0 + Bs[nj, 0, 1] * y1)
                    mc1 = mc1 + (Bs[nj, 1, 0] * y0 + Bs[nj, 1, 1] * y1)
                D00, D01 = mc0 - s0, mc1 - s1
                rh = ss = cs = 0.0
                for s in range(5):  # eq. 31: centre, +γB_k, −γB_k; eq. 32
                    e0, e1 = D00, D01
                    if s > 0:
                        k = (s - 1) % 2
                        sg = 1.0 if s < 3 else -1.0
                        e0 = D00 + sg * (g * Bs[nj, 0, k])
                        e1 = D01 + sg * (g * Bs[nj, 1, k])
                    r = math.hypot(e0, e1)
                    br = math.atan2(e1, e0) - s2
                    dr[s] = r
                    db[s] = br
                    rh += r * wm[s]
                    if r > 0.0:  # sin, cos of atan2(e1, e0) − θ
                        ss += ((e1 * cth - e0 * sth) / r) * wm[s]
                        cs += ((e0 * cth + e1 * sth) / r) * wm[s]
                    else:
                        ss += math.sin(br) * wm[s]
                        cs += math.cos(br) * wm[s]
                bh = math.atan2(ss, cs)
                pa = pb = pd = 0.0
                for s in range(5):
                    dr[s] = dr[s] - rh
                    db[s] = _wrap_residual(db[s] - bh)
                    pa += dr[s] * dr[s] * wc[s]
                    pb += dr[s] * db[s] * wc[s]
                    pd += db[s] * db[s] * wc[s]
                a = pa + r00  # S = P_zz + R (eq. 33)
                b = pb + r01
                d = pd + r11
                det = a * d - b * b
                Gr0 = gw * (dr[1] - dr[3])  # P_mz = B G (eq. 33)
                Gr1 = gw * (dr[2] - dr[4])
                Gb0 = gw * (db[1] - db[3])
                Gb1 = gw * (db[2] - db[4])
                er = z[j, 0] - rh
                eb = _wrap_residual(z[j, 1] - bh)
                if it == 0:
                    nu0[n, j, 0] = er
                    nu0[n, j, 1] = eb
                    S0[n, j, 0, 0] = a
                    S0[n, j, 1, 1] = d
                    S0[n, j, 0, 1] = b
                    S0[n, j, 1, 0] = b
                else:  # ν + Gᵀ y (Yan et al. 2011, eq. 30)
                    er = er + (Gr0 * y0 + Gr1 * y1)
                    eb = eb + (Gb0 * y0 + Gb1 * y1)
                sr = (d * er - b * eb) / det
                sb = (a * eb - b * er) / det
                y0 = Gr0 * sr + Gb0 * sb  # μ_{i+1} = μ + B y (eq. 34)
                y1 = Gr1 * sr + Gb1 * sb
            mu_new[n, j, 0] = mu[n, j, 0] + (Bs[nj, 0, 0] * y0 + Bs[nj, 0, 1] * y1)
            mu_new[n, j, 1] = mu[n, j, 1] + (Bs[nj, 1, 0] * y0 + Bs[nj, 1, 1] * y1)
            gir0 = (Gr0 * d - Gb0 * b) / det  # G S⁻¹
            gir1 = (Gr1 * d - Gb1 * b) / det
            gib0 = (Gb0 * a - Gr0 * b) / det
            gib1 = (Gb1 * a - Gr1 * b) / det
            H00 = gir0 * Gr0 + gib0 * Gb0
            H01 = gir0 * Gr1 + gib0 * Gb1
            H10 = gir1 * Gr0 + gib1 * Gb0
            H11 = gir1 * Gr1 + gib1 * Gb1
            # Σ − B H Bᵀ (eq. 35), symmetrised
            BH00 = Bs[nj, 0, 0] * H00 + Bs[nj, 0, 1] * H10
            BH01 = Bs[nj, 0, 0] * H01 + Bs[nj, 0, 1] * H11
            BH10 = Bs[nj, 1, 0] * H00 + Bs[nj, 1, 1] * H10
            BH11 = Bs[nj, 1, 0] * H01 + Bs[nj, 1, 1] * H11
            n00 = Sigma[n, j, 0, 0] - (BH00 * Bs[nj, 0, 0] + BH01 * Bs[nj, 0, 1])
            n01 = Sigma[n, j, 0, 1] - (BH00 * Bs[nj, 1, 0] + BH01 * Bs[nj, 1, 1])
            n10 = Sigma[n, j, 1, 0] - (BH10 * Bs[nj, 0, 0] + BH11 * Bs[nj, 0, 1])
            n11 = Sigma[n, j, 1, 1] - (BH10 * Bs[nj, 1, 0] + BH11 * Bs[nj, 1, 1])
            Sig_new[n, j, 0, 0] = n00
            Sig_new[n, j, 1, 1] = n11
            Sig_new[n, j, 0, 1] = 0.5 * (n01 + n10)
            Sig_new[n, j, 1, 0] = 0.5 * (n10 + n01)
    return mu_new, Sig_new, nu0, S0, -1
