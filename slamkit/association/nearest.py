"""Nearest neighbour and joint compatibility: one map's association by Mahalanobis gates.

- :func:`nearest_neighbour` — NN with a Mahalanobis gate: a measurement within ``accept`` of a
  landmark is paired with it, one farther than ``new`` from every landmark starts a new landmark
  (:data:`~slamkit.association.NEW`), anything in between is rejected
  (:data:`~slamkit.association.REJECT`) as ambiguous (Bailey's ``gate_reject``/``gate_augment``).
  The two tests may use different R (:attr:`~slamkit.association.AssociationConfig.accept_scale`):
  pairing at a tighter R than the new-landmark test rejects a near miss instead of pairing it
  with a neighbouring landmark or starting a duplicate.
- :func:`greedy_assign` — exclusive assignment (each landmark at most once per scan) by best
  score first, vectorised over a leading particle axis.
- :func:`jcbb` — joint compatibility branch and bound (Neira & Tardós 2001) on the joint
  innovation covariance of an EKF-style state.

References
----------
J. Neira, J. D. Tardós, "Data association in stochastic mapping using the joint compatibility
test", IEEE T-RA 17(6), 2001. T. Bailey, SLAM simulator (``data_associate.m``: ``gate_reject``,
``gate_augment``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from slamkit.association.gating import gates, innovations, like_d2, mahalanobis2, new_or_reject
from slamkit.errors import EstimatorError
from slamkit.lazy import chi2  # scipy.stats.chi2, imported at first use
from slamkit.types import IntArray

__all__ = ["best_allowed", "greedy_assign", "jcbb", "nearest_neighbour"]


def greedy_assign(score: ArrayLike, allowed: ArrayLike) -> IntArray:
    """Exclusive assignment, best score first: each measurement gets at most one landmark and each
    landmark at most one measurement.

    ``score`` (..., M, L), lower is better; ``allowed`` (..., M, L) bool. Returns (..., M) landmark
    indices or −1 (unassigned). Vectorised over the leading axes; the loop runs M times.
    """
    s = np.array(score, dtype=float)
    ok = np.asarray(allowed, dtype=bool)
    lead, (M, L) = s.shape[:-2], s.shape[-2:]
    s = np.where(ok, s, np.inf).reshape(-1, M, L)
    out = np.full((s.shape[0], M), -1, np.int64)
    if L == 0 or M == 0:
        return out.reshape(*lead, M)
    rows = np.arange(s.shape[0])
    for _ in range(M):  # at most M pairs per particle
        flat = s.reshape(len(s), -1)
        best = flat.argmin(1)
        live = np.isfinite(flat[rows, best])
        if not live.any():
            break
        i, j = best // L, best % L
        r = rows[live]
        out[r, i[live]] = j[live]
        s[r, i[live], :] = np.inf
        s[r, :, j[live]] = np.inf
    return out.reshape(*lead, M)


def best_allowed(score: ArrayLike, allowed: ArrayLike, exclusive: bool) -> IntArray:
    """Each measurement's landmark by ``score`` (..., M, L), lower is better, among the
    ``allowed`` ones: with ``exclusive`` by :func:`greedy_assign`; otherwise each measurement's
    lowest score, kept where it is allowed. Returns (..., M) landmark indices or −1."""
    s = np.asarray(score, dtype=float)
    ok = np.asarray(allowed, dtype=bool)
    if exclusive:
        return greedy_assign(s, ok)
    if s.shape[-1] == 0:
        return np.full(s.shape[:-1], -1, np.int64)
    j = s.argmin(-1)
    return np.where(np.take_along_axis(ok, j[..., None], -1)[..., 0], j, -1)


def nearest_neighbour(
    D2: ArrayLike,
    accept: float | ArrayLike,
    new: float | ArrayLike,
    exclusive: bool = True,
    D2_new: ArrayLike | None = None,
    score: ArrayLike | None = None,
) -> IntArray:
    """Nearest neighbour with a Mahalanobis gate and new-landmark creation.

    ``D2`` (..., M, L) from :func:`mahalanobis2`. Returns (..., M): landmark index, :data:`NEW`
    or :data:`REJECT`. With ``exclusive``, a landmark goes to its closest measurement and the
    others fall back to their next candidate (greedy by D²). ``D2_new`` (same shape): the D²
    the new-landmark test uses, when it is made at another R than the pairing
    (:attr:`AssociationConfig.accept_scale`); ``None``: ``D2``. ``accept`` and ``new`` are
    scalars or broadcast against ``D2`` (per-pair gates, :func:`descriptor_gates`). ``score``
    (same shape, lower is better): the ranking of the candidates inside the gate, when it is not
    ``D2`` (:attr:`NNTests.score`).
    """
    D2 = np.asarray(D2, dtype=float)
    D2n, rank = like_d2("nearest_neighbour", D2, D2_new=D2_new, score=score)
    allowed = np.asarray(accept) >= D2
    return new_or_reject(best_allowed(rank, allowed, exclusive), D2n, new)


def jcbb(
    z: ArrayLike,
    z_hat: ArrayLike,
    C_joint: ArrayLike,
    R: ArrayLike,
    accept_prob: float = 0.999,
    new_prob: float = 0.99999,
    max_nodes: int = 100_000,
    R_new: ArrayLike | None = None,
) -> IntArray:
    """Joint compatibility branch and bound (Neira & Tardós 2001).

    Finds the hypothesis ``H = (j_1 … j_M)`` (landmark or none per measurement) with the most
    pairings — ties broken by the smallest joint D² — whose joint innovation passes
    ``D²_H = ν_Hᵀ S_H⁻¹ ν_H ≤ χ²_{2k}(accept_prob)`` (k pairings), with
    ``S_H = C_joint[J, J] + blockdiag(R_i)``: the joint test sees the correlation every
    prediction shares through the robot pose, which individual gating ignores.

    Parameters
    ----------
    z : (M, 2)
    z_hat : (L, 2)
    C_joint : (2L, 2L)
        Joint covariance of the predicted measurements without R (``H P Hᵀ`` of the EKF, rows
        ``2j, 2j+1`` for landmark j).
    R : (2, 2) or (M, 2, 2)
    max_nodes : int
        Bound on the nodes visited; beyond it the best hypothesis so far is returned.
    R_new : (2, 2) or (M, 2, 2), optional
        The R of the individual new-landmark test when it differs from the pairing's ``R``
        (:attr:`AssociationConfig.accept_scale`); ``None``: ``R``.

    Returns
    -------
    (M,) landmark index, :data:`NEW` or :data:`REJECT` (unpaired measurements: NEW when outside the
    individual new-landmark gate of every landmark).
    """
    z = np.asarray(z, dtype=float)
    zh = np.asarray(z_hat, dtype=float)
    C = np.asarray(C_joint, dtype=float)
    M, L = len(z), len(zh)
    Rm = np.broadcast_to(np.asarray(R, dtype=float), (M, 2, 2))
    if C.shape != (2 * L, 2 * L):
        raise EstimatorError(f"jcbb: C_joint has shape {C.shape}, expected {(2 * L, 2 * L)}")
    if M == 0:
        return np.zeros(0, np.int64)
    diag = (
        np.stack([C[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] for j in range(L)])
        if L
        else (np.zeros((0, 2, 2)))
    )
    S_ind = diag[None, :, :, :] + Rm[:, None, :, :]  # (M, L, 2, 2)
    D2, _ = mahalanobis2(z, zh, S_ind) if L else (np.zeros((M, 0)), None)
    acc1, new1 = gates(2, accept_prob, new_prob)
    nu_all = innovations(z, zh)  # (M, L, 2)
    thresholds = [0.0] + [float(chi2.ppf(accept_prob, 2 * k)) for k in range(1, M + 1)]
    order = np.argsort(D2, axis=1)
    cands = [[int(j) for j in order[i] if D2[i, j] <= acc1] for i in range(M)]

    best: dict[str, object] = {"pairs": 0, "d2": np.inf, "H": [-1] * M}
    nodes = 0

    def joint_d2(H: Sequence[int]) -> float:
        idx = [(i, j) for i, j in enumerate(H) if j >= 0]
        if not idx:
            return 0.0
        rows = np.concatenate([[2 * j, 2 * j + 1] for _, j in idx])
        S = C[np.ix_(rows, rows)].copy()
        for k, (i, _) in enumerate(idx):
            S[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] += Rm[i]
        nu = np.concatenate([nu_all[i, j] for i, j in idx])
        try:
            cf = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            return np.inf
        y = np.linalg.solve(cf, nu)
        return float(y @ y)

    def recurse(H: list[int], i: int, pairs: int) -> None:
        nonlocal nodes
        nodes += 1
        if nodes > max_nodes:
            return
        if i == M:
            d2 = joint_d2(H)
            if pairs > best["pairs"] or (pairs == best["pairs"] and d2 < best["d2"]):  # type: ignore[operator]
                best.update(pairs=pairs, d2=d2, H=list(H))
            return
        used = {j for j in H if j >= 0}
        for j in cands[i]:
            if j in used:
                continue
            H[i] = int(j)
            if joint_d2(H) <= thresholds[pairs + 1]:
                recurse(H, i + 1, pairs + 1)
            H[i] = -1
        if pairs + (M - i - 1) >= best["pairs"]:  # type: ignore[operator]
            recurse(H, i + 1, pairs)

    recurse([-1] * M, 0, 0)
    H = np.asarray(best["H"], dtype=np.int64)
    if R_new is not None and L:
        Rn = np.broadcast_to(np.asarray(R_new, dtype=float), (M, 2, 2))
        D2, _ = mahalanobis2(z, zh, diag[None, :, :, :] + Rn[:, None, :, :])
    return new_or_reject(H, D2, new1)
