"""UFastSLAM's and IUFastSLAM's per-step maths over a leading particle axis and the sigma-point
axis (Kim et al. 2008, as restated in the Hf SLAM paper §2.3; Yan et al. 2011): the
augmented-state UKF prediction, the (iterated) UKF proposal, the pose sampling, and the
(iterated) UKF landmark update and initialisation. The filter over a run is
:mod:`slamkit.filtering.ufastslam`, which documents the equations.

Every update has one numpy form for any sensor model, on stacked sigma points; the bearing-range
proposal and landmark update also run in the compiled kernels of
:mod:`slamkit.filtering._ukf_kernels` (``backend="numba"`` with ``sqrt_method="cholesky-psd"``),
which compute the same equations one particle at a time and are tested equal to the numpy form.

References: Kim et al. 2008 (UFastSLAM), Yan et al. 2011 (IUFastSLAM), in full in
:mod:`slamkit.filtering.ufastslam`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering import _ukf_kernels as kern
from slamkit.filtering.common import (
    LOG_2PI,
    gaussian_logpdf,
    inv2,
    symmetrize,
    unique_batches,
)
from slamkit.filtering.particle_core import LandmarkParticles, landmark_fields
from slamkit.filtering.unscented import (
    PSD_JITTER,
    PSD_PIVOT_TOL,
    SigmaWeights,
    SqrtMethod,
    cholesky_psd_fast,
    matrix_sqrt,
    sigma_weights,
    unscented_mean,
)
from slamkit.geometry import FloatArray, wrap
from slamkit.models import BearingRangeSensor, MotionModel
from slamkit.models.sensors import SensorModel

__all__ = [
    "BACKENDS",
    "Backend",
    "ProposalMode",
    "ProposalNoise",
    "StepInnovations",
    "UParticles",
    "UnscentedSet",
    "init_landmarks",
    "landmark_update",
    "observe_landmarks",
    "pose_update",
    "pose_update_joint",
    "predict",
    "proposal",
    "sample_poses",
    "ufastslam_correct",
    "ufastslam_step",
]

ProposalNoise = Literal["landmark", "R"]
ProposalMode = Literal["sequential", "joint"]
Backend = Literal["numba", "numpy"]
BACKENDS: tuple[str, ...] = ("numba", "numpy")


@dataclass(frozen=True)
class UParticles(LandmarkParticles):
    """UFastSLAM's particles: a pose mean ``x (N, 3)`` and covariance ``P (N, 3, 3)`` each (0
    right after sampling), and the landmark arrays (``mu``, ``Sigma``, ``seen``, ``log_w`` and
    the options' arrays, keyword arguments;
    :class:`~slamkit.filtering.particle_core.LandmarkParticles`)."""

    x: FloatArray  # (N, 3) pose means
    P: FloatArray  # (N, 3, 3) pose covariances

    @classmethod
    def initial(
        cls, pose: ArrayLike, n: int, n_landmarks: int, P0: ArrayLike | None = None
    ) -> UParticles:
        """``n`` particles at ``pose`` with covariance ``P0`` (default 0), ``n_landmarks`` empty
        slots and equal weights."""
        P = np.zeros((3, 3)) if P0 is None else np.asarray(P0, dtype=float)
        return cls(
            np.tile(np.asarray(pose, dtype=float), (n, 1)),
            np.tile(P, (n, 1, 1)),
            **landmark_fields(n, n_landmarks),
        )


@dataclass(frozen=True)
class UnscentedSet:
    """The sigma-point weights a filter needs: augmented prediction, pose, landmark/measurement."""

    aug: SigmaWeights
    pose: SigmaWeights
    joint: SigmaWeights
    lm: SigmaWeights
    method: SqrtMethod = "cholesky-psd"
    backend: Backend = "numba"

    @classmethod
    def create(
        cls,
        c: int,
        alpha: float,
        beta: float,
        kappa: float,
        method: SqrtMethod,
        backend: Backend = "numba",
    ) -> UnscentedSet:
        return cls(
            sigma_weights(3 + c, alpha, beta, kappa),
            sigma_weights(3, alpha, beta, kappa),
            sigma_weights(5, alpha, beta, kappa),
            sigma_weights(2, alpha, beta, kappa),
            method,
            backend,
        )

    @property
    def compiled(self) -> bool:
        """Whether the bearing-range updates run in the compiled kernels."""
        return self.backend == "numba" and self.method == "cholesky-psd"


# ----------------------------------------------------------------------------- small helpers


def _wsum_outer(w: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """``Σ_s w_s a_s b_sᵀ`` over the sigma axis (second to last): ``(..., S, p), (..., S, q)``."""
    return np.swapaxes(a * w[:, None], -1, -2) @ b


def _inv_small(S: FloatArray) -> FloatArray:
    """Inverse of ``(..., m, m)`` with m ≤ 2 in closed form (else ``np.linalg.inv``)."""
    m = S.shape[-1]
    if m == 1:
        return 1.0 / S
    if m == 2:
        return inv2(S)
    return np.asarray(np.linalg.inv(S), dtype=float)


def _logpdf(nu: FloatArray, S: FloatArray, Sinv: FloatArray) -> FloatArray:
    """``log N(ν; 0, S)`` with ``S⁻¹`` given (m ≤ 2)."""
    m = nu.shape[-1]
    q = np.einsum("...i,...ij,...j->...", nu, Sinv, nu)
    det = S[..., 0, 0] if m == 1 else S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    return -0.5 * (q + np.log(det) + m * LOG_2PI)


def _zdims(sensor: SensorModel) -> tuple[int, ...]:
    return (1,) if isinstance(sensor, BearingRangeSensor) else ()


def _z_stats(
    Z: FloatArray, w: SigmaWeights, sensor: SensorModel
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean ``ẑ``, residuals ``ζ_i − ẑ`` and covariance of predicted measurements ``(…, S, m)``."""
    zhat = unscented_mean(Z, w.wm, _zdims(sensor))
    dZ = sensor.residual(Z, zhat[..., None, :])
    return zhat, dZ, _wsum_outer(w.wc, dZ, dZ)


def predict(
    st: UParticles,
    model: MotionModel,
    u: ArrayLike,
    Q_root: FloatArray,
    dt: float,
    us: UnscentedSet,
) -> UParticles:
    """Augmented-state UKF prediction of every particle's pose (eqs. 21-25).

    ``Q_root (c, c)`` is a square root of the control noise Q; the augmented root is
    ``blockdiag(√P, √Q)`` (a zero ``P`` gives a zero block). ``u`` is one control ``(c,)`` or one
    per particle ``(N, c)`` (a control offset).
    """
    N = len(st.x)
    c = Q_root.shape[-1]
    w = us.aug
    root = np.zeros((N, 3 + c, 3 + c))
    if st.P.any():
        root[:, :3, :3] = matrix_sqrt(st.P, us.method, "UFastSLAM prediction: pose covariance")
    root[:, 3:, 3:] = Q_root
    cols = w.gamma * np.swapaxes(root, -1, -2)  # (N, n, n)
    xa = np.concatenate([st.x, np.zeros((N, c))], 1)[:, None, :]
    X = np.concatenate([xa, xa + cols, xa - cols], 1)  # (N, 2n+1, n): eq. 22
    u = np.asarray(u, dtype=float)
    Xp = model.predict(X[..., :3], (u[:, None] if u.ndim == 2 else u) + X[..., 3:], dt)  # eq. 24
    x = unscented_mean(Xp, w.wm, (2,))  # eq. 25
    d = Xp - x[:, None, :]
    d[..., 2] = wrap(d[..., 2])
    return replace(st, x=x, P=symmetrize(_wsum_outer(w.wc, d, d)))


def _iukf_pose_mean(
    x: FloatArray,
    xi: FloatArray,
    K: FloatArray,
    nu: FloatArray,
    Pxz: FloatArray,
    Pinv: FloatArray | None,
    first: bool,
) -> FloatArray:
    """The pose mean after one (I)UKF pass: eq. 29 on the first pass, then Yan et al.
    2011, eq. 29 ``x + K (ν − P_xzᵀ P⁻¹ (x − x_i))``."""
    if first:
        return x + (K @ nu[..., None])[..., 0]
    dx = x - xi
    dx[:, 2] = wrap(dx[:, 2])
    corr = np.swapaxes(Pxz, -1, -2) @ (Pinv @ dx[..., None])  # type: ignore[operator]
    return x + (K @ (nu[..., None] - corr))[..., 0]


def _pose_posterior(
    xi: FloatArray, P: FloatArray, K: FloatArray, Pvv: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The updated pose (heading wrapped) and ``P − K P_vv Kᵀ``, symmetrised."""
    xi = xi.copy()
    xi[:, 2] = wrap(xi[:, 2])
    return xi, symmetrize(P - K @ Pvv @ np.swapaxes(K, -1, -2))


def pose_update(
    x: FloatArray,
    P: FloatArray,
    mu: FloatArray,
    R: FloatArray,
    z: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int = 1,
    lm_root: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One (iterated) UKF update of pose means ``x (N, 3)``, covariances ``P (N, 3, 3)`` by one
    observation ``z (m,)`` of landmarks at ``mu (N, 2)`` with measurement covariance ``R (m, m)``
    (eqs. 27-29; Yan et al. 2011, eqs. 24-29 when ``iterations > 1``), for any sensor model, on
    stacked sigma points.

    With ``lm_root (N, 2, 2)``, a square root of the landmark covariance Σ, the sigma points are
    drawn jointly over ``[pose; landmark]`` with covariance ``blockdiag(P, Σ)`` (``n = 5``), so
    ``P_vv`` holds the landmark's uncertainty as well (``proposal_noise="landmark"``, Yan et al.
    2011, eq. 23); without it, over the pose alone with the landmark at its mean (``"R"``).

    Returns ``(x⁺, P⁺, log N(ν_0; 0, P_vv,0))``, the last being the weight factor (eq. 37). The
    compiled bearing-range proposal (:func:`~slamkit.filtering._ukf_kernels.proposal_br`) makes
    the same updates in explicit algebra and is tested equal to this.
    """
    N = len(x)
    A = matrix_sqrt(P, us.method, "UFastSLAM proposal: pose covariance")
    if lm_root is None:
        w = us.pose
        cols = w.gamma * np.swapaxes(A, -1, -2)  # (N, 3, 3)
        cols_m = np.zeros((N, 3, 2))
    else:
        w = us.joint
        cols = np.zeros((N, 5, 3))
        cols_m = np.zeros((N, 5, 2))
        cols[:, :3] = w.gamma * np.swapaxes(A, -1, -2)
        cols_m[:, 3:] = w.gamma * np.swapaxes(lm_root, -1, -2)
    m0 = mu[:, None, :]
    M = np.concatenate([m0, m0 + cols_m, m0 - cols_m], 1)
    dX = np.concatenate([np.zeros((N, 1, 3)), cols, -cols], 1)
    y: FloatArray | None = None  # the iterate x_i = x + A y
    logw = np.zeros(N)
    for it in range(iterations):  # IUKF iterations (a few), not a loop over particles
        xi = x if y is None else x + (A @ y[..., None])[..., 0]
        X = xi[:, None, :] + dX  # eq. 22 around x_i
        zhat, dZ, Pzz = _z_stats(sensor.h(X, M), w, sensor)  # eq. 27
        Pxz = _wsum_outer(w.wc, dX, dZ)  # eq. 28
        Pvv = Pzz + R
        Pvv_inv = _inv_small(Pvv)
        K = Pxz @ Pvv_inv
        e = sensor.residual(z, zhat)
        if it == 0:
            logw = _logpdf(e, Pvv, Pvv_inv)
        if iterations > 1:  # Yan et al. 2011, eq. 29, with P_xz = A G and x_i = x + A y:
            G = _root_gain(dZ, w, 3)  # ν − P_xzᵀ P⁻¹ (x − x_i) = ν + Gᵀ y, no inverse of P
            if y is not None:
                e = e + (np.swapaxes(G, -1, -2) @ y[..., None])[..., 0]
            y = (G @ (Pvv_inv @ e[..., None]))[..., 0]
    xi = x + (K @ e[..., None])[..., 0]  # = x + A y
    return (*_pose_posterior(xi, P, K, Pvv), logw)


def _root_gain(dZ: FloatArray, w: SigmaWeights, k: int) -> FloatArray:
    """``G (..., k, m)`` with ``P_xz = A G`` for the first ``k`` columns ``A_j`` of the root
    whose sigma points ``x ± γ A_j`` gave the residuals ``dZ (..., 2n+1, m)`` (centre, ``+``,
    ``−``; the other columns are the landmark's): ``G_j = γ w_c (Δζ_{+j} − Δζ_{−j})``. The IUKF
    correction ``P_xzᵀ P⁻¹ (x − x_i)`` of an iterate ``x_i = x + A y`` is then ``−Gᵀ y``, with no
    inverse of a possibly singular ``P`` (a zero column of ``A`` has a zero row of ``G``: the
    pseudo-inverse's answer)."""
    n = w.n
    return w.gamma * float(w.wc[1]) * (dZ[..., 1 : 1 + k, :] - dZ[..., 1 + n : 1 + n + k, :])


_TWO_PI = 2.0 * np.pi


def _wrap_residual(a: FloatArray) -> FloatArray:
    """``a`` wrapped to ``[−π, π]`` as ``a − 2π rint(a / 2π)`` (the same angle as
    :func:`~slamkit.geometry.wrap`, ±π aside; three times faster than its ``%``), for residuals
    that only enter squares and products."""
    return a - _TWO_PI * np.rint(a * (1.0 / _TWO_PI))


def _root(P: FloatArray, method: SqrtMethod, where: str) -> FloatArray:
    """A square root of covariances that are already symmetric (the filter symmetrises every
    covariance it produces)."""
    if method == "cholesky-psd":
        return cholesky_psd_fast(P, where=where)
    return matrix_sqrt(P, method, where)


def _c(a: ArrayLike) -> FloatArray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _w(a: ArrayLike) -> FloatArray:
    """A writable contiguous copy (small arrays: one compiled signature whatever their flags)."""
    return np.array(a, dtype=np.float64, order="C")


def _psd_roots(S: FloatArray, where: str) -> FloatArray:
    """The ``"cholesky-psd"`` roots of ``S (..., n, n)`` by :func:`~._ukf_kernels.psd_roots`
    (:func:`~slamkit.filtering.unscented.cholesky_psd_fast`'s semantics)."""
    shape = S.shape
    flat = _c(S).reshape(-1, shape[-1], shape[-1])
    out = np.empty_like(flat)
    bad = kern.psd_roots(flat, out, PSD_JITTER, PSD_PIVOT_TOL)
    if bad >= 0:
        idx = tuple(int(i) for i in np.unravel_index(bad, shape[:-2]))
        raise EstimatorError(f"{where}: matrix at index {idx} has non-finite entries")
    return out.reshape(shape)


def _proposal_kernel(
    st: UParticles,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: BearingRangeSensor,
    us: UnscentedSet,
    iterations: int,
    proposal_noise: ProposalNoise,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`proposal` (sequential, bearing-range) in the compiled kernel
    :func:`~._ukf_kernels.proposal_br`: the updates of :func:`pose_update` in the same order, one
    particle at a time in explicit algebra."""
    N, J = len(st.x), len(cols)
    mu = _c(st.mu[:, cols])
    use_lm = proposal_noise == "landmark"
    if use_lm:  # Σ does not change during the proposal: roots once
        roots = _psd_roots(st.Sigma[:, cols], "landmark covariance")
        w = us.joint
    else:
        roots = np.zeros((N, J, 2, 2))
        w = us.pose
    offset = _w(sensor.offset)
    x, P, dlogw, bad, row = kern.proposal_br(
        _c(st.x),
        _c(st.P),
        mu,
        roots,
        use_lm,
        np.ascontiguousarray(st.seen[:, cols]),
        _c(z),
        _c(R),
        offset,
        bool(offset.any()),
        _w(w.wm),
        _w(w.wc),
        float(w.gamma),
        int(iterations),
        PSD_JITTER,
        PSD_PIVOT_TOL,
    )
    if bad >= 0:
        raise EstimatorError(
            f"UFastSLAM proposal: pose covariance of particle {bad} has non-finite entries "
            f"(before the update by row {row})"
        )
    return x, P, dlogw


def _landmark_update_kernel(
    x: FloatArray,
    mu: FloatArray,
    Sigma: FloatArray,
    z: FloatArray,
    R: FloatArray,
    sensor: BearingRangeSensor,
    us: UnscentedSet,
    iterations: int = 1,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`landmark_update` (bearing-range) in the compiled kernel
    :func:`~._ukf_kernels.landmark_update_br`."""
    w = us.lm
    offset = _w(sensor.offset)
    Sigma = _c(Sigma)
    mu_new, Sig_new, nu0, S0, bad = kern.landmark_update_br(
        _c(x),
        _c(mu),
        Sigma,
        _c(z),
        _c(R),
        offset,
        bool(offset.any()),
        _w(w.wm),
        _w(w.wc),
        float(w.gamma),
        int(iterations),
        PSD_JITTER,
        PSD_PIVOT_TOL,
    )
    if bad >= 0:
        idx = tuple(int(i) for i in np.unravel_index(bad, Sigma.shape[:2]))
        raise EstimatorError(f"landmark covariance: matrix at index {idx} has non-finite entries")
    return mu_new, Sig_new, nu0, S0


def sample_poses(x: FloatArray, P: FloatArray, normal: FloatArray, us: UnscentedSet) -> FloatArray:
    """Draw ``x ~ N(x, P)`` from standard normals ``(N, 3)`` (eq. 30)."""
    A = matrix_sqrt(P, us.method, "UFastSLAM sampling: pose covariance")
    out = x + (A @ normal[..., None])[..., 0]
    out[:, 2] = wrap(out[:, 2])
    return out


def landmark_update(
    x: FloatArray,
    mu: FloatArray,
    Sigma: FloatArray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int = 1,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(Iterated) UKF update of landmarks ``N(μ, Σ)`` ``(N, J, 2)`` seen from poses ``x (N, 3)``
    by measurements ``z (J, m)`` with covariance ``R (J, m, m)`` (eqs. 31-35; Yan et al.
    2011, eq. 30), for any sensor model, on stacked sigma points. Returns ``(μ⁺, Σ⁺, ν, S)``, the
    innovation and its covariance at the prior mean. With the compiled backend a bearing-range
    sensor goes through :func:`~slamkit.filtering._ukf_kernels.landmark_update_br` (the same
    update in explicit algebra, tested equal)."""
    if isinstance(sensor, BearingRangeSensor) and us.compiled:
        return _landmark_update_kernel(x, mu, Sigma, z, R, sensor, us, iterations)
    w = us.lm
    B = matrix_sqrt(Sigma, us.method, "landmark covariance")
    cols = w.gamma * np.swapaxes(B, -1, -2)
    pose = x[:, None, None, :]
    y: FloatArray | None = None  # the iterate μ_i = μ + B y
    nu0 = S0 = None
    for it in range(iterations):  # IUKF iterations (a few)
        m0 = (mu if y is None else mu + (B @ y[..., None])[..., 0])[..., None, :]
        chi = np.concatenate([m0, m0 + cols, m0 - cols], -2)  # eq. 31: (N, J, 5, 2)
        zhat, dZ, Pzz = _z_stats(sensor.h(pose, chi), w, sensor)  # eq. 32
        dM = np.concatenate([np.zeros_like(m0), cols, -cols], -2)
        Pmz = _wsum_outer(w.wc, dM, dZ)  # eq. 33
        S = Pzz + R[None]
        S_inv = _inv_small(S)
        K = Pmz @ S_inv
        e = sensor.residual(z[None], zhat)
        if it == 0:
            nu0, S0 = e, S
        if iterations > 1:  # Yan et al. 2011, eq. 30: ν − P_mzᵀ Σ⁻¹ (μ − μ_i) = ν + Gᵀ y
            G = _root_gain(dZ, w, 2)
            if y is not None:
                e = e + (np.swapaxes(G, -1, -2) @ y[..., None])[..., 0]
            y = (G @ (S_inv @ e[..., None]))[..., 0]
    mi = mu + (K @ e[..., None])[..., 0]  # eq. 34 (= μ + B y)
    Sig_new = symmetrize(Sigma - K @ S @ np.swapaxes(K, -1, -2))  # eq. 35
    assert nu0 is not None and S0 is not None
    return mi, Sig_new, nu0, S0


def init_landmarks(
    x: FloatArray, z: FloatArray, R: FloatArray, sensor: BearingRangeSensor, us: UnscentedSet
) -> tuple[FloatArray, FloatArray]:
    """Landmarks from measurements ``z (J, 2)``, ``R (J, 2, 2)`` at poses ``x (N, 3)`` through the
    inverse model (eq. 36): means and covariances ``(N, J, 2)``, ``(N, J, 2, 2)``."""
    w = us.lm
    cols = w.gamma * np.swapaxes(matrix_sqrt(R, us.method, "measurement covariance R"), -1, -2)
    z0 = z[:, None, :]
    psi = np.concatenate([z0, z0 + cols, z0 - cols], 1)  # (J, 5, 2)
    M = sensor.inverse(x[:, None, None, :], psi[None])  # (N, J, 5, 2)
    mean = np.einsum("s,...sd->...d", w.wm, M)
    d = M - mean[..., None, :]
    return mean, symmetrize(_wsum_outer(w.wc, d, d))


@dataclass(frozen=True)
class StepInnovations:
    """What the landmark updates of one step saw, per batch: slots, rows, ``ν (N, J, m)``,
    ``S (N, J, m, m)`` and which particles had each landmark ``(N, J)``."""

    rows: list[np.ndarray] = field(default_factory=list)
    nu: list[FloatArray] = field(default_factory=list)
    S: list[FloatArray] = field(default_factory=list)
    had: list[np.ndarray] = field(default_factory=list)


def pose_update_joint(
    x: FloatArray,
    P: FloatArray,
    mu: FloatArray,
    Sigma: FloatArray,
    has: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int = 1,
    proposal_noise: ProposalNoise = "landmark",
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One (iterated) UKF pose update by the stacked observations ``z (J, m)`` of ``J`` distinct
    landmarks ``N(μ, Σ)`` ``(N, J, 2)`` at once (``proposal_mode="joint"``): pose sigma points,
    ``ẑ`` of all ``J``, ``P_vv = P_zz + blockdiag(R_v,j)`` with ``R_v,j`` the landmark-marginalised
    covariance of each (or ``R``). For a linear model this equals the sequential updates exactly;
    it costs one ``Jm × Jm`` solve instead of ``J`` small updates. Rows a particle has not mapped
    (``has`` false) get zero innovation, cross-covariance and unit noise, and do not count in the
    weight. Returns ``(x⁺, P⁺, Δ log w)``."""
    N, J = has.shape
    m = sensor.dim
    vals, vecs = np.linalg.eigh(symmetrize(P))
    vals = np.clip(vals, 0.0, None)
    if us.method == "cholesky":
        A = matrix_sqrt(P, "cholesky", "UFastSLAM proposal: pose covariance")
    else:
        A = vecs * np.sqrt(vals)[..., None, :]
    Pinv = None
    if iterations > 1:
        tol = 1e-12 * vals.max(-1, keepdims=True) + 1e-300
        inv = np.where(vals > tol, 1.0 / np.where(vals > tol, vals, 1.0), 0.0)
        Pinv = (vecs * inv[..., None, :]) @ np.swapaxes(vecs, -1, -2)
    w = us.pose
    cols = w.gamma * np.swapaxes(A, -1, -2)
    dX = np.concatenate([np.zeros((N, 1, 3)), cols, -cols], 1)  # (N, 7, 3)
    if proposal_noise == "landmark":
        wl = us.lm
        lc = wl.gamma * np.swapaxes(matrix_sqrt(Sigma, us.method, "landmark covariance"), -1, -2)
        m0 = mu[..., None, :]
        chi = np.concatenate([m0, m0 + lc, m0 - lc], -2)  # (N, J, 5, 2)
        _, _, Plm = _z_stats(sensor.h(x[:, None, None, :], chi), wl, sensor)
        noise = Plm + R[None]  # (N, J, m, m)
    else:
        noise = np.broadcast_to(R[None], (N, J, m, m))
    noise = np.where(has[..., None, None], noise, np.eye(m))
    Rb5 = np.zeros((N, J, m, J, m))
    Rb5[:, np.arange(J), :, np.arange(J), :] = np.moveaxis(noise, 1, 0)
    Rb = Rb5.reshape(N, J * m, J * m)
    rows = np.repeat(has, m, axis=1)  # (N, J m)
    xi = x
    logw = np.zeros(N)
    for it in range(iterations):  # IUKF iterations (a few), not a loop over particles
        X = xi[:, None, :] + dX
        Z = sensor.h(X[:, :, None, :], mu[:, None])  # (N, 7, J, m)
        zhat = unscented_mean(np.moveaxis(Z, 1, 2), w.wm, _zdims(sensor))  # (N, J, m)
        dZ = sensor.residual(Z, zhat[:, None]).reshape(N, 2 * 3 + 1, J * m) * rows[:, None, :]
        Pzz = _wsum_outer(w.wc, dZ, dZ)
        Pxz = _wsum_outer(w.wc, dX, dZ)  # (N, 3, J m)
        Pvv = symmetrize(Pzz + Rb)
        K = np.swapaxes(np.linalg.solve(Pvv, np.swapaxes(Pxz, -1, -2)), -1, -2)
        nu = sensor.residual(z[None], zhat).reshape(N, J * m) * rows
        if it == 0:
            logw = gaussian_logpdf(nu, Pvv) + 0.5 * (~rows).sum(1) * LOG_2PI
        xi = _iukf_pose_mean(x, xi, K, nu, Pxz, Pinv, first=it == 0)
    return (*_pose_posterior(xi, P, K, Pvv), logw)


def proposal(
    st: UParticles,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int,
    proposal_noise: ProposalNoise,
    mode: ProposalMode = "sequential",
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """UKF pose updates over the step's observations of mapped landmarks: one after the other
    (``"sequential"``, eqs. 27-29, "repeated per observed landmark") or stacked per batch of
    distinct landmarks (``"joint"``, :func:`pose_update_joint`). Returns ``(x, P, Δ log w)``."""
    x, P = st.x, st.P
    dlogw = np.zeros(len(x))
    if mode == "joint":
        for b in unique_batches(cols):
            c = cols[b]
            has = st.seen[:, c]
            if not has.any():
                continue
            xn, Pn, lw = pose_update_joint(
                x,
                P,
                st.mu[:, c],
                st.Sigma[:, c],
                has,
                z[b],
                R[b],
                sensor,
                us,
                iterations,
                proposal_noise,
            )
            anyh = np.asarray(has.any(1))
            x = np.where(anyh[:, None], xn, x)
            P = np.where(anyh[:, None, None], Pn, P)
            dlogw = dlogw + np.where(anyh, lw, 0.0)
        return x, P, dlogw
    if isinstance(sensor, BearingRangeSensor) and us.compiled:
        return _proposal_kernel(st, cols, z, R, sensor, us, iterations, proposal_noise)
    roots = None
    if proposal_noise == "landmark":  # Σ does not change during the proposal: roots once
        roots = _root(st.Sigma[:, cols], us.method, "landmark covariance")
    seen = st.seen[:, cols]
    every = np.asarray(seen.all(0))
    for j, c in enumerate(cols.tolist()):  # the observations of one step, in order
        has = seen[:, j]
        if not every[j] and not has.any():
            continue
        lm_root = None if roots is None else roots[:, j]
        xn, Pn, lw = pose_update(x, P, st.mu[:, c], R[j], z[j], sensor, us, iterations, lm_root)
        if every[j]:  # every particle has the landmark: no masking
            x, P, dlogw = xn, Pn, dlogw + lw
        else:
            x = np.where(has[:, None], xn, x)
            P = np.where(has[:, None, None], Pn, P)
            dlogw = dlogw + np.where(has, lw, 0.0)
    return x, P, dlogw


def observe_landmarks(
    st: UParticles,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    iterations: int,
) -> tuple[UParticles, StepInnovations]:
    """Update the mapped landmarks observed (eqs. 31-35) and initialise the new ones (eq. 36) at
    the particles' (sampled) poses ``st.x``, in batches of distinct landmarks."""
    inn = StepInnovations()
    for b in unique_batches(cols):
        c, zb, Rb = cols[b], z[b], R[b]
        had = st.seen[:, c]  # (N, J)
        mu, Sig = st.mu.copy(), st.Sigma.copy()
        every = bool(had.all())
        if every or had.any():
            m_new, S_new, nu, S = landmark_update(
                st.x, st.mu[:, c], st.Sigma[:, c], zb, Rb, sensor, us, iterations
            )
            if every:  # no masking needed
                mu[:, c], Sig[:, c] = m_new, S_new
            else:
                mu[:, c] = np.where(had[..., None], m_new, st.mu[:, c])
                Sig[:, c] = np.where(had[..., None, None], S_new, st.Sigma[:, c])
            inn.rows.append(b)
            inn.nu.append(nu)
            inn.S.append(S)
            inn.had.append(had)
        seen = st.seen
        if isinstance(sensor, BearingRangeSensor) and not every:
            m0, S0 = init_landmarks(st.x, zb, Rb, sensor, us)
            mu[:, c] = np.where(had[..., None], mu[:, c], m0)
            Sig[:, c] = np.where(had[..., None, None], Sig[:, c], S0)
            seen = st.seen.copy()
            seen[:, c] = True
        st = replace(st, mu=mu, Sigma=Sig, seen=seen)
    return st, inn


def ufastslam_step(
    st: UParticles,
    model: MotionModel,
    sensor: SensorModel,
    u: ArrayLike,
    Q_root: FloatArray,
    dt: float,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    us: UnscentedSet,
    normal: FloatArray,
    iterations_path: int = 1,
    iterations_landmark: int = 1,
    proposal_noise: ProposalNoise = "landmark",
    proposal_mode: ProposalMode = "sequential",
) -> UParticles:
    """One UFastSLAM/IUFastSLAM step without resampling: predict; with observations, propose,
    sample (``normal (N, 3)`` standard normals), weight and update the map."""
    st = predict(st, model, u, Q_root, dt, us)
    if len(cols) == 0:
        return st
    st, _ = ufastslam_correct(
        st,
        cols,
        z,
        R,
        sensor,
        us,
        normal,
        iterations_path,
        iterations_landmark,
        proposal_noise,
        proposal_mode,
    )
    return st


def ufastslam_correct(
    st: UParticles,
    cols: np.ndarray,
    z: FloatArray,
    R: FloatArray,
    sensor: SensorModel,
    us: UnscentedSet,
    normal: FloatArray,
    iterations_path: int = 1,
    iterations_landmark: int = 1,
    proposal_noise: ProposalNoise = "landmark",
    proposal_mode: ProposalMode = "sequential",
) -> tuple[UParticles, StepInnovations]:
    """The update half of a step on predicted particles: UKF proposal over the mapped landmarks
    ``cols`` (eqs. 27-29), sampling (eq. 30, ``normal (N, 3)``), weight (eq. 37), landmark update
    and initialisation (eqs. 31-36)."""
    x, P, dlogw = proposal(
        st, cols, z, R, sensor, us, iterations_path, proposal_noise, proposal_mode
    )
    xs = sample_poses(x, P, normal, us)
    st = replace(st, x=xs, P=np.zeros_like(P), log_w=st.log_w + dlogw)
    return observe_landmarks(st, cols, z, R, sensor, us, iterations_landmark)
