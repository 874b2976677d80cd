"""The scaled unscented transform, vectorised over leading axes (particles).

Sigma points of a Gaussian ``N(x, P)`` in ``n`` dimensions (the Hf SLAM paper, eq. 22; Julier 2002):

``χ_0 = x``, ``χ_i = x + (γ A)_i``, ``χ_{n+i} = x − (γ A)_i`` with ``A Aᵀ = P``,
``γ = √(n + λ)``, ``λ = α² (n + κ) − n``,

and the weights of the Hf SLAM paper, eq. 26:

``w_m^0 = λ / (n + λ)``, ``w_c^0 = λ / (n + λ) + (1 − α² + β)``,
``w_m^i = w_c^i = 1 / (2 (n + λ))``.

Angles are not vectors: the dimensions listed in ``angle_dims`` are averaged on the circle
(``atan2(Σ w sin, Σ w cos)``) and their residuals wrapped (docs/architecture.md, Conventions). With
negative ``w_m^0`` (α < 1) the circular mean is still well defined as long as the points are not
spread over half a turn.

Square roots (:func:`matrix_sqrt`): Cholesky. A matrix that is not positive definite either
raises :class:`~slamkit.errors.EstimatorError` naming the first offending leading index
(``method="cholesky"``); or every matrix is symmetrised and its root taken as ``V √max(Λ, 0)``
from its eigen-decomposition, negative eigenvalues clipped to zero (``method="clip"``); or the
Cholesky factor of ``P + 10⁻¹² max_i P_ii I`` is taken, which exists for a singular positive
semi-definite ``P`` too, and where even that fails the *semi-definite* Cholesky factor in explicit
column-by-column algebra, pivots at or below ``10⁻¹² · max diag`` set to zero with their columns
(``method="cholesky-psd"``: the Cholesky factor for a positive definite matrix, to within the
relative jitter, and a root of a singular positive semi-definite one). A positive semi-definite but singular covariance — e.g. the pose covariance ``G Q Gᵀ`` of
a two-input motion model after one prediction from a sampled pose — needs ``"clip"`` or
``"cholesky-psd"``. The Cholesky root is continuous in ``P``; the eigen root is not (the order and
signs of eigenvectors are LAPACK's), and a batched 3 × 3 ``eigh`` costs about three times the
explicit factor.

References
----------
S. J. Julier, "The scaled unscented transformation", ACC 2002.
R. van der Merwe, *Sigma-point Kalman filters for probabilistic inference in dynamic state-space
models*, PhD thesis, OGI 2004, §3.2.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, wrap

__all__ = [
    "PSD_JITTER",
    "PSD_PIVOT_TOL",
    "SQRT_METHODS",
    "SigmaWeights",
    "SqrtMethod",
    "cholesky_psd",
    "cholesky_psd_fast",
    "matrix_sqrt",
    "sigma_points",
    "sigma_weights",
    "unscented_mean",
    "unscented_residual",
    "unscented_transform",
]

SqrtMethod = Literal["cholesky", "clip", "cholesky-psd"]
SQRT_METHODS: tuple[str, ...] = ("cholesky", "clip", "cholesky-psd")
#: relative pivot tolerance of the semi-definite Cholesky factor
PSD_PIVOT_TOL = 1e-12
#: relative diagonal jitter of :func:`cholesky_psd_fast`
PSD_JITTER = 1e-12


@dataclass(frozen=True)
class SigmaWeights:
    """Weights and spread of a scaled sigma-point set in ``n`` dimensions (the Hf SLAM paper,
    eq. 26)."""

    n: int
    lam: float
    gamma: float
    wm: FloatArray  # (2n+1,)
    wc: FloatArray  # (2n+1,)


def sigma_weights(
    n: int, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0
) -> SigmaWeights:
    """The scaled-UT weights of the Hf SLAM paper, eq. 26 for an ``n``-dimensional state.

    ``λ = α² (n + κ) − n``; ``n + λ`` must be positive.
    """
    if n < 1:
        raise EstimatorError(f"sigma_weights: dimension must be ≥ 1, got {n}")
    if not 0.0 < alpha <= 1.0:
        raise EstimatorError(f"sigma_weights: alpha must be in (0, 1], got {alpha}")
    lam = alpha**2 * (n + kappa) - n
    if n + lam <= 0:
        raise EstimatorError(f"sigma_weights: n + λ = {n + lam} ≤ 0 (α={alpha}, κ={kappa})")
    wm = np.full(2 * n + 1, 0.5 / (n + lam))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = lam / (n + lam) + (1.0 - alpha**2 + beta)
    wm.flags.writeable = False
    wc.flags.writeable = False
    return SigmaWeights(n, float(lam), float(np.sqrt(n + lam)), wm, wc)


def cholesky_psd(S: FloatArray, tol: float = PSD_PIVOT_TOL) -> FloatArray:
    """Lower semi-definite Cholesky factor ``L (..., n, n)``, ``L Lᵀ = S``, of symmetric positive
    semi-definite matrices in explicit algebra, vectorised over the leading axes. A pivot
    ``S_jj − Σ_k L_jk²`` at or below ``tol · max_i S_ii`` is taken as zero and its column set to
    zero (exact for a semi-definite matrix, whose Schur complement column vanishes with its
    pivot); a direction of negative curvature is clipped the same way. For a positive definite
    matrix this is the Cholesky factor (to rounding)."""
    n = S.shape[-1]
    L = np.zeros_like(S)
    floor = tol * np.max(np.diagonal(S, axis1=-2, axis2=-1), axis=-1)
    for j in range(n):  # columns of the factor (n ≤ 5 here), not a loop over particles
        d = S[..., j, j]
        for k in range(j):
            d = d - L[..., j, k] * L[..., j, k]
        piv = np.sqrt(np.where(d > floor, d, 0.0))
        L[..., j, j] = piv
        if j + 1 < n:
            inv = np.divide(1.0, piv, out=np.zeros_like(piv), where=piv > 0.0)
            for i in range(j + 1, n):
                num = S[..., i, j]
                for k in range(j):
                    num = num - L[..., i, k] * L[..., j, k]
                L[..., i, j] = num * inv
    return L


def cholesky_psd_fast(S: FloatArray, jitter: float = PSD_JITTER, where: str = "") -> FloatArray:
    """The root ``"cholesky-psd"`` uses: LAPACK's batched Cholesky factor of
    ``S + jitter · max_i S_ii · I``, which exists for every positive semi-definite ``S`` (the
    jitter is ~10⁴ times the rounding noise of a rank-deficient covariance) and is a root of ``S``
    to within that relative jitter; where it fails for any matrix of the batch (a negative
    eigenvalue beyond rounding, or a zero matrix), :func:`cholesky_psd` of the whole batch. About
    four times faster than :func:`cholesky_psd` on (N, 3, 3).

    A matrix with a non-finite entry raises :class:`EstimatorError` naming ``where`` and its
    leading index (LAPACK returns NaN for it without failing; a non-finite entry always reaches
    the factor's diagonal, which is what is checked)."""
    n = S.shape[-1]
    scale = jitter * S.diagonal(0, -2, -1).max(-1)
    try:
        L = np.linalg.cholesky(S + scale[..., None, None] * np.eye(n))
    except np.linalg.LinAlgError:
        _check_finite(S, where)
        return cholesky_psd(S)
    if not np.isfinite(L.diagonal(0, -2, -1).sum()):
        _check_finite(S, where)
    return L


def _check_finite(S: FloatArray, where: str) -> None:
    """Raise :class:`EstimatorError` naming the first matrix of ``S (..., n, n)`` with a
    non-finite entry."""
    bad = ~np.isfinite(S).all(axis=(-1, -2))
    if bad.any():
        idx = np.unravel_index(int(np.argmax(bad)), bad.shape) if bad.ndim else ()
        raise EstimatorError(
            f"{where or 'cholesky_psd'}: matrix at index {tuple(int(i) for i in idx)} has "
            "non-finite entries"
        )


def matrix_sqrt(P: ArrayLike, method: SqrtMethod = "cholesky", where: str = "") -> FloatArray:
    """A square root ``A`` with ``A Aᵀ = P`` of matrices ``(..., n, n)``.

    ``"cholesky"``: the lower Cholesky factor; a matrix that is not positive definite raises
    :class:`EstimatorError` naming ``where`` and its leading index. ``"clip"``: ``V √max(Λ, 0)``
    of the symmetrised matrix's eigen-decomposition, for every matrix (positive definite or
    not), so the result does not switch between two kinds of root. ``"cholesky-psd"``:
    :func:`cholesky_psd` of the symmetrised matrix.
    """
    P = np.asarray(P, dtype=float)
    S = 0.5 * (P + np.swapaxes(P, -1, -2))
    if method == "cholesky-psd":
        return cholesky_psd_fast(S, where=where)
    if method == "clip" and S.shape[-1] == 2:  # closed-form symmetric 2×2 eigen-decomposition
        a, b, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
        half = 0.5 * (a + d)
        rad = np.hypot(0.5 * (a - d), b)
        phi = 0.5 * np.arctan2(2.0 * b, a - d)
        c, s = np.cos(phi), np.sin(phi)
        r1 = np.sqrt(np.clip(half + rad, 0.0, None))
        r2 = np.sqrt(np.clip(half - rad, 0.0, None))
        out2 = np.empty_like(S)
        out2[..., 0, 0], out2[..., 0, 1] = c * r1, -s * r2
        out2[..., 1, 0], out2[..., 1, 1] = s * r1, c * r2
        return out2
    if method == "clip":  # any root serves the sigma points: V sqrt(max(L, 0)) for every matrix
        vals, vecs = np.linalg.eigh(S)
        out: FloatArray = vecs * np.sqrt(np.clip(vals, 0.0, None))[..., None, :]
        return out
    if method != "cholesky":
        raise EstimatorError(
            f"matrix_sqrt: unknown method {method!r}; known: {', '.join(SQRT_METHODS)}"
        )
    try:
        return np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        pass
    # Find the first failing matrix (np.linalg.cholesky does not say which).
    vals = np.linalg.eigvalsh(S)
    scale = np.abs(S).max(axis=(-1, -2)) + 1e-300
    bad = vals.min(-1) <= 1e-12 * scale
    idx = np.unravel_index(int(np.argmax(bad)), bad.shape) if bad.ndim else ()
    smallest = float(vals[idx].min())
    raise EstimatorError(
        f"{where or 'matrix_sqrt'}: matrix at index {tuple(int(i) for i in idx)} is not "
        f"positive definite (smallest eigenvalue {smallest:.3g}); "
        "use sqrt_method='clip' to clip its eigenvalues instead"
    )


def sigma_points(
    x: ArrayLike,
    P: ArrayLike | None,
    w: SigmaWeights,
    method: SqrtMethod = "cholesky",
    *,
    root: ArrayLike | None = None,
    where: str = "",
) -> FloatArray:
    """Sigma points ``(..., 2n+1, n)`` of ``N(x, P)`` (the Hf SLAM paper, eq. 22).

    ``x (..., n)``; ``P (..., n, n)``, or pass its square root ``root`` directly (then ``P`` is
    ignored; a zero root gives ``2n+1`` copies of ``x``). Angles are left unwrapped: the models
    wrap what they return.
    """
    x = np.asarray(x, dtype=float)
    A = matrix_sqrt(P, method, where) if root is None else np.asarray(root, dtype=float)  # type: ignore[arg-type]
    cols = w.gamma * np.swapaxes(A, -1, -2)  # (..., n, n): row i = column i of γA
    cols = np.broadcast_to(cols, (*np.broadcast_shapes(x.shape[:-1], cols.shape[:-2]), w.n, w.n))
    xb = np.broadcast_to(x[..., None, :], cols.shape)
    return np.concatenate([xb[..., :1, :], xb + cols, xb - cols], axis=-2)


def unscented_mean(Y: ArrayLike, wm: ArrayLike, angle_dims: Sequence[int] = ()) -> FloatArray:
    """Weighted mean of sigma points ``Y (..., 2n+1, d)`` over the sigma axis (eq. 25); the
    ``angle_dims`` on the circle."""
    Y = np.asarray(Y, dtype=float)
    wm = np.asarray(wm, dtype=float)
    mean = np.einsum("s,...sd->...d", wm, Y)
    for d in angle_dims:
        mean[..., d] = np.arctan2(
            np.einsum("s,...s->...", wm, np.sin(Y[..., d])),
            np.einsum("s,...s->...", wm, np.cos(Y[..., d])),
        )
    return mean


def unscented_residual(Y: ArrayLike, mean: ArrayLike, angle_dims: Sequence[int] = ()) -> FloatArray:
    """``Y − mean`` with the ``angle_dims`` wrapped; ``mean`` broadcasts over the sigma axis."""
    d = np.asarray(Y, dtype=float) - np.asarray(mean, dtype=float)[..., None, :]
    for a in angle_dims:
        d[..., a] = wrap(d[..., a])
    return d


def unscented_transform(
    f: Callable[[FloatArray], FloatArray],
    x: ArrayLike,
    P: ArrayLike,
    w: SigmaWeights,
    *,
    angle_dims_in: Sequence[int] = (),
    angle_dims_out: Sequence[int] = (),
    method: SqrtMethod = "cholesky",
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mean ``(..., d)``, covariance ``(..., d, d)`` and cross-covariance ``(..., n, d)`` of
    ``y = f(x)`` for ``x ~ N(x, P)`` (the Hf SLAM paper, eqs. 22-28 without the additive noise).

    ``f`` maps sigma points ``(..., 2n+1, n)`` to ``(..., 2n+1, d)``.
    """
    X = sigma_points(x, P, w, method)
    Y = f(X)
    y = unscented_mean(Y, w.wm, angle_dims_out)
    dY = unscented_residual(Y, y, angle_dims_out)
    dX = unscented_residual(X, np.asarray(x, dtype=float), angle_dims_in)
    Pyy = np.einsum("s,...si,...sj->...ij", w.wc, dY, dY)
    Pxy = np.einsum("s,...si,...sj->...ij", w.wc, dX, dY)
    return y, Pyy, Pxy
