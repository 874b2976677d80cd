"""The numpy references of Hf SLAM's weighting (the Hf SLAM paper, eqs. 54-56): the bearing-range
log-fitness of the cuckoo search's nests (:func:`br_log_fitness_numpy`, eq. 54), the
landmark-marginalised likelihood of a step's updates (:func:`step_likelihood`, eq. 56) and the
prior-over-proposal ratio of the importance-correct weight (:func:`log_prior_over_proposal`);
:mod:`slamkit.filtering._hfslam_kernels` compiles each, tested equal to these."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from slamkit.filtering.ufastslam_updates import StepInnovations, _inv_small, _logpdf, _wrap_residual
from slamkit.geometry import FloatArray, compose

__all__ = ["br_log_fitness_numpy", "log_prior_over_proposal", "step_likelihood"]


def log_prior_over_proposal(
    x: FloatArray, x_prior: FloatArray, P_prior: FloatArray, x_prop: FloatArray, P_prop: FloatArray
) -> FloatArray:
    """``log N(x; x̄⁻, P⁻) − log N(x; x̂⁺, P⁺)`` per particle ``(N,)`` for poses ``x (N, 3)``,
    the predicted Gaussians ``(x̄⁻, P⁻)`` and the proposals ``(x̂⁺, P⁺)`` (headings wrapped in
    the differences).

    Both densities are taken on the range of ``P⁻`` (which contains ``P⁺``'s: an update only
    shrinks ``P⁻``): whitened by ``P⁻ = V Λ Vᵀ`` on its eigenvalues above ``10⁻⁹`` of the largest,
    ``y = Λ^{−½} Vᵀ (x − x̄⁻)``, ``ŷ = Λ^{−½} Vᵀ (x̂⁺ − x̄⁻)``, ``C = Λ^{−½} Vᵀ P⁺ V Λ^{−½}``, the
    ratio is ``−½ |y|² + ½ (y − ŷ)ᵀ C⁻¹ (y − ŷ) + ½ log det C`` (the pseudo-determinants'
    ``log pdet P⁺ − log pdet P⁻ = log det C``). Zero where the proposal is the prediction."""
    d = x - x_prior
    d[:, 2] = _wrap_residual(d[:, 2])
    e = x_prop - x_prior
    e[:, 2] = _wrap_residual(e[:, 2])
    vals, vecs = np.linalg.eigh(0.5 * (P_prior + np.swapaxes(P_prior, -1, -2)))
    keep = vals > 1e-9 * np.maximum(vals[:, -1:], 1e-300)
    s = np.where(keep, 1.0 / np.sqrt(np.where(keep, vals, 1.0)), 0.0)  # (N, 3)
    Vt = np.swapaxes(vecs, -1, -2)
    y = s * (Vt @ d[..., None])[..., 0]
    yh = s * (Vt @ e[..., None])[..., 0]
    C = s[:, :, None] * (Vt @ P_prop @ vecs) * s[:, None, :]
    C = np.where(keep[:, :, None] & keep[:, None, :], C, 0.0) + np.eye(3) * ~keep[:, None, :]
    L = np.linalg.cholesky(0.5 * (C + np.swapaxes(C, -1, -2)))
    v = np.linalg.solve(L, (y - yh)[..., None])[..., 0]
    logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)
    return np.asarray(-0.5 * (y * y).sum(-1) + 0.5 * (v * v).sum(-1) + 0.5 * logdet)


def _br_arrays(
    mu: FloatArray, seen: np.ndarray, Rinv: FloatArray, z: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eq. 54's bearing-range fitness data, contiguous: ``(P, J, 3)`` each particle's landmark
    ``(x, y)`` and 1 where it has it, ``(J, 3)`` the entries ``(00, 01 + 10, 11)`` of R⁻¹, and
    the measurements ``(J, 2)``."""
    lm = np.empty((*seen.shape, 3))
    lm[..., :2] = mu
    lm[..., 2] = seen
    rinv = np.stack([Rinv[:, 0, 0], Rinv[:, 0, 1] + Rinv[:, 1, 0], Rinv[:, 1, 1]], -1)
    return lm, rinv, np.ascontiguousarray(z, dtype=float)


def br_log_fitness_numpy(
    mu: FloatArray,
    seen: np.ndarray,
    Rinv: FloatArray,
    z: FloatArray,
    offset: FloatArray,
) -> Callable[[FloatArray], FloatArray]:
    """Eq. 54's log-fitness ``−½ Σ_j ν_jᵀ R_j⁻¹ ν_j`` of nests ``(N, 3)`` (nest ``k`` against
    particle ``k``'s landmarks ``mu (N, J, 2)`` where ``seen``) for a bearing-range sensor, in
    explicit 2 × 2 algebra (the reference of the compiled
    :func:`~slamkit.filtering._hfslam_kernels.cuckoo_br` and
    :func:`~slamkit.filtering._ukf_kernels.br_log_fitness`)."""
    lm, rinv, zc = _br_arrays(mu, seen, Rinv, z)
    mx, my, w = lm[..., 0], lm[..., 1], lm[..., 2]
    i00, i01, i11 = rinv.T
    zr, zb = zc.T
    off_or_none = offset if np.any(offset) else None

    def log_f(poses: FloatArray) -> FloatArray:
        sp = poses if off_or_none is None else compose(poses, off_or_none)
        dx, dy = mx - sp[:, None, 0], my - sp[:, None, 1]
        nr = zr - np.sqrt(dx * dx + dy * dy)
        nb = _wrap_residual(zb - np.arctan2(dy, dx) + sp[:, None, 2])
        q = nr * nr * i00 + nr * nb * i01 + nb * nb * i11
        return -0.5 * (q * w).sum(-1)

    return log_f


def step_likelihood(inn: StepInnovations, n: int, backend: str = "numpy") -> FloatArray:
    """``Σ_j log N(ν_j; 0, S_j)`` per particle over the landmark updates of a step (with
    ``backend="numba"`` by :func:`~slamkit.filtering._hfslam_kernels.rows_loglik`)."""
    out = np.zeros(n)
    for nu, S, had in zip(inn.nu, inn.S, inn.had, strict=True):
        if backend == "numba" and nu.shape[-1] <= 2:
            from slamkit.filtering import _hfslam_kernels as hk

            c = np.ascontiguousarray
            out = out + hk.rows_loglik(c(nu), c(S), c(had))
        else:
            out = out + np.where(had, _logpdf(nu, S, _inv_small(S)), 0.0).sum(-1)
    return out
