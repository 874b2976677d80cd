"""Does SAM's minimum carry a certificate of global optimality? A lower bound on SAM's global
minimum for range-only graphs by Lagrangian duality: the verification step of CORA (Papalia et
al. 2024) on a convex-relaxable surrogate of SAM's cost.

**The surrogate.** Write every pose as a rotation ``R_i`` (2×2) and a translation ``t_i``, every
range ``k`` (pose ``i``, beacon ``l``, distance ``z``, σ) with a unit vector ``r_k``, and stack them
as the columns of ``X = [R_1 … R_n, t_1 … t_n, l_1 … l_m, r_1 … r_K]`` (2 × N). The cost

    f(X) = ½ Σ_odometry s (τ ‖t_j − t_i − R_i t̃‖² + κ ‖R_j − R_i R̃‖²_F)
         + ½ Σ_ranges ‖l − t_i − z r_k‖² / σ²

is ``tr(Q XᵀX)`` with a sparse PSD ``Q``, under ``R_iᵀR_i = I`` and ``‖r_k‖ = 1`` (CORA's
formulation). With ``τ = λ_min(Ω_tt)``, ``κ = Ω_θθ / 2`` and ``s`` the largest factor with
``Ω ⪰ s·diag(τ, τ, Ω_θθ)`` (``Ω`` the odometry factor's information), ``f`` is at most SAM's total
error at every point: GTSAM's Pose2 between error has a translation part ``V(δθ)⁻¹ δt`` with
``‖V(δθ)⁻¹ δt‖ ≥ ‖δt‖ = ‖t_j − t_i − R_i t̃‖``, its rotation part ``δθ`` costs
``Ω_θθ δθ² ≥ κ ‖R(δθ) − I‖²_F = 8κ sin²(δθ/2)``, a range's ``(‖l − t‖ − z)²`` is the minimum
over ``r`` of ``‖l − t − z r‖²``, and the prior on ``x₀`` costs ≥ 0. So ``min f`` ≤ SAM's global
minimum.

**The bound.** For any block-diagonal symmetric ``Λ`` on the constrained columns,
``f(X) = tr((Q − Λ) XᵀX) + tr(Λ)`` on the feasible set. ``f`` does not change when every
translation and beacon moves by one vector, so ``t_1 = 0`` loses nothing; if
``S = Q − Λ`` with that column removed satisfies ``S + ηD ⪰ 0`` (``D`` the identity on the
constrained columns), then ``f ≥ tr(Λ) − η (2n + K)`` everywhere: a lower bound on SAM's global
minimum that needs no start and no convergence. ``Λ`` is taken from the first-order conditions
at a local minimum of ``f`` reached from SAM's solution (:func:`surrogate_minimum`), and
``S + ηD ⪰ 0`` is checked exactly up to rounding by the inertia of an ``LDLᵀ`` factorisation
(Sylvester's law; SuperLU with symmetric ordering and diagonal pivots). When the bound is within
a small gap of SAM's minimum, no other minimum of SAM's cost can be lower than that gap.

Range-only graphs only: zero sensor offset, no range-bias or scale variable, no robust kernel,
no per-pass variables (the surrogate does not bound those). Dense eigenvalues are never needed.

**A necessary condition.** A beacon's column ``l`` meets only its own ranges' columns ``r_k`` in
``S``, so the principal block of ``S`` on ``(l, r_1 … r_K)`` must be PSD; with the first-order
multipliers ``λ_k = −½ w_k z_k (d_k − z_k)`` (``d_k = ‖l − t_k‖`` at the solution) its Schur
complement is ``½ Σ_k w_k (1 − z_k / d_k)``. When a beacon's ranges read longer than the solved
distances in that weighted mean, no certificate exists at rank 2: the relaxation gains by lifting
the beacon off the plane (a range longer than the planar distance, like a slant range). The
script prints that sum per beacon next to the inertia of ``S``.

Checks run before any figure is printed: the surrogate is below SAM's total error at SAM's
solution and at random starts, and ``tr(Q XᵀX)`` equals it.

Run: ``nice -n 10 .venv/bin/python benchmarks/bench_sam_certificate.py [--datasets ...]
> benchmarks/results/sam-certificate.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import scipy.sparse as sp
from gtsam.symbol_shorthand import L
from scipy.sparse.linalg import splu, spsolve

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray, rotation
from slamkit.smoothing.problem import GraphProblem
from slamkit.smoothing.solution import read_poses


@dataclass
class Surrogate:
    """The data of the surrogate cost (see the module docstring)."""

    n: int  # kept poses
    m: int  # beacons
    pose_of: FloatArray  # (K,) kept-pose index of each range
    beacon_of: FloatArray  # (K,) beacon index of each range
    z: FloatArray  # (K,) ranges (divided by the range scale)
    w_range: FloatArray  # (K,) 1/σ²
    delta: FloatArray  # (n−1, 3) odometry increments
    tau: FloatArray  # (n−1,) s·τ
    kappa: FloatArray  # (n−1,) s·κ
    ids: list[int]  # beacon ids, in column order

    @property
    def size(self) -> int:
        return 3 * self.n + self.m + len(self.z)


def surrogate(problem: GraphProblem) -> Surrogate:
    """The surrogate of ``problem``'s cost; an EstimatorError where it is not a lower bound."""
    opts, log = problem.options, problem.log
    if not problem.range_only.all() or np.any(log.sensor_offset):
        raise EstimatorError("certificate: range-only rows from a sensor at the pose only")
    if opts.range_bias != "none" or opts.robust != "none" or problem.row_pass is not None:
        raise EstimatorError("certificate: no range bias, robust kernel or per-pass variables")
    ids = problem.landmark_ids
    col = {lid: i for i, lid in enumerate(ids)}
    pos = {int(k): i for i, k in enumerate(problem.kept)}
    lids = log.measurements.landmark_id[problem.rows]
    s = float(opts.range_scale)
    z = log.measurements.range[problem.rows] / s
    w = s**2 / problem.R[:, 0, 0]
    info = np.linalg.inv(problem.odometry.cov)
    tau = np.linalg.eigvalsh(info[:, :2, :2])[:, 0]
    wtt = info[:, 2, 2]
    d = np.sqrt(np.stack([tau, tau, wtt], 1))
    scaled = info / d[:, :, None] / d[:, None, :]
    shrink = np.minimum(np.linalg.eigvalsh(scaled)[:, 0], 1.0)
    return Surrogate(
        n=len(problem.kept),
        m=len(ids),
        pose_of=np.array([pos[int(k)] for k in problem.row_pose]),
        beacon_of=np.array([col[int(i)] for i in lids]),
        z=z,
        w_range=w,
        delta=problem.odometry.delta,
        tau=shrink * tau,
        kappa=shrink * wtt / 2.0,
        ids=ids,
    )


def _residuals(
    sg: Surrogate, th: FloatArray, t: FloatArray, lm: FloatArray
) -> tuple[FloatArray, ...]:
    """Residual blocks ``(translation, rotation, range)`` with ``½ Σ r² = f`` (unit vectors at
    their optimum ``r = (l − t)/‖l − t‖``)."""
    dt = t[1:] - t[:-1] - np.einsum("nij,nj->ni", rotation(th[:-1]), sg.delta[:, :2])
    phi = th[:-1] + sg.delta[:, 2]
    dr = np.stack([np.cos(th[1:]) - np.cos(phi), np.sin(th[1:]) - np.sin(phi)], 1)
    diff = lm[sg.beacon_of] - t[sg.pose_of]
    dist = np.linalg.norm(diff, axis=1)
    return (
        np.sqrt(sg.tau)[:, None] * dt,
        np.sqrt(2 * sg.kappa)[:, None] * dr,
        np.sqrt(sg.w_range) * (dist - sg.z),
    )


def surrogate_cost(sg: Surrogate, th: FloatArray, t: FloatArray, lm: FloatArray) -> float:
    return 0.5 * float(sum((r**2).sum() for r in _residuals(sg, th, t, lm)))


def surrogate_minimum(
    sg: Surrogate, th: FloatArray, t: FloatArray, lm: FloatArray, iterations: int = 30
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Gauss-Newton on the surrogate from ``(θ, t, l)`` (SAM's solution), pose 0 held fixed (the
    cost is invariant to a rigid motion), with step halving; sparse normal equations."""
    n, m = sg.n, sg.m
    N = 3 * n + 2 * m  # θ (n), t (2n), l (2m)
    th, t, lm = th.copy(), t.copy(), lm.copy()
    cost = surrogate_cost(sg, th, t, lm)
    for _ in range(iterations):
        rt, rr, rz = _residuals(sg, th, t, lm)
        i = np.arange(n - 1)
        Rot = rotation(th[:-1])
        dRd = np.einsum("nij,nj->ni", Rot @ np.array([[0.0, -1.0], [1.0, 0.0]]), sg.delta[:, :2])
        st, sk = np.sqrt(sg.tau), np.sqrt(2 * sg.kappa)
        phi = th[:-1] + sg.delta[:, 2]
        diff = lm[sg.beacon_of] - t[sg.pose_of]
        u = diff / np.maximum(np.linalg.norm(diff, axis=1), 1e-12)[:, None]
        sw = np.sqrt(sg.w_range)
        K = len(sg.z)
        r_all: list[FloatArray] = []
        c_all: list[FloatArray] = []
        v_all: list[FloatArray] = []

        def put(
            r: FloatArray,
            c: FloatArray,
            v: FloatArray,
            out: tuple[list, ...] = (r_all, c_all, v_all),
        ) -> None:
            for lst, x in zip(out, (r, c, v), strict=True):
                lst.append(x)

        for a in range(2):  # translation residual rows 2i + a
            ra = 2 * i + a
            put(ra, n + 2 * (i + 1) + a, st)
            put(ra, n + 2 * i + a, -st)
            put(ra, i, -st * dRd[:, a])
        base = 2 * (n - 1)
        put(base + 2 * i, i + 1, -sk * np.sin(th[1:]))
        put(base + 2 * i, i, sk * np.sin(phi))
        put(base + 2 * i + 1, i + 1, sk * np.cos(th[1:]))
        put(base + 2 * i + 1, i, -sk * np.cos(phi))
        base += 2 * (n - 1)
        k = np.arange(K)
        for a in range(2):
            put(base + k, n + 2 * sg.pose_of + a, -sw * u[:, a])
            put(base + k, 3 * n + 2 * sg.beacon_of + a, sw * u[:, a])
        J = sp.csr_matrix(
            (np.concatenate(v_all), (np.concatenate(r_all), np.concatenate(c_all))),
            shape=(base + K, N),
        )
        res = np.concatenate([rt.ravel(), rr.ravel(), rz])
        free = np.r_[np.arange(1, n), np.arange(n + 2, N)]  # θ₀, t₀ held
        Jf = J[:, free]
        step = np.zeros(N)
        step[free] = spsolve((Jf.T @ Jf).tocsc(), -(Jf.T @ res))
        s = 1.0
        while s > 1e-6:
            cand = (
                th + s * step[:n],
                t + s * step[n : 3 * n].reshape(n, 2),
                lm + s * step[3 * n :].reshape(m, 2),
            )
            c = surrogate_cost(sg, *cand)
            if c <= cost:
                break
            s /= 2
        else:
            break
        th, t, lm = cand
        done = cost - c <= 1e-13 * max(cost, 1.0)
        cost = c
        if done:
            break
    return th, t, lm


@dataclass
class Bound:
    """What :func:`certify` found (costs in GTSAM's units, ``Σ ½‖e‖²``)."""

    sam_error: float  # SAM's total error at its solution
    surrogate_at_sam: float  # the surrogate at SAM's solution (≤ sam_error)
    surrogate_local: float  # the surrogate's local minimum reached from there
    lower_bound: float | None  # on SAM's global minimum (None: the certificate failed)
    eta: float | None  # the shift that made S + ηD positive definite
    stationarity: float  # largest |∂f/∂(t, l)| left at the surrogate minimum
    negative_pivots: int | None  # of S + 1e-9·max|S_ii|·D: S's clearly negative eigenvalues

    @property
    def gap(self) -> float | None:
        """``sam_error − lower_bound``: no minimum of SAM's cost is lower than SAM's by more."""
        return None if self.lower_bound is None else self.sam_error - self.lower_bound


def _data_matrix(sg: Surrogate) -> sp.csr_matrix:
    """``Q`` (N × N, sparse) with ``f(X) = tr(Q XᵀX)``, columns ``[R (2n), t (n), l (m), r (K)]``."""
    n, m, K = sg.n, sg.m, len(sg.z)
    Rc = lambda i, a: 2 * i + a  # noqa: E731
    tc = lambda i: 2 * n + i  # noqa: E731
    lc = lambda j: 3 * n + j  # noqa: E731
    rc = lambda k: 3 * n + m + k  # noqa: E731
    ents: list[tuple[FloatArray, FloatArray, FloatArray]] = []

    def outer(idx: list[FloatArray], vals: list[FloatArray], w: FloatArray) -> None:
        """Add ``½ w a aᵀ`` for the vectors ``a`` with entries ``vals`` at ``idx`` (per factor)."""
        for p, vp in zip(idx, vals, strict=True):
            for q, vq in zip(idx, vals, strict=True):
                ents.append((p, q, 0.5 * w * vp * vq))

    i = np.arange(n - 1)
    one = np.ones(n - 1)
    dx, dy, dth = sg.delta[:, 0], sg.delta[:, 1], sg.delta[:, 2]
    # translation: t_j − t_i − R_i t̃ = X a, a = e_tj − e_ti − t̃x e_Ri0 − t̃y e_Ri1
    outer([tc(i + 1), tc(i), Rc(i, 0), Rc(i, 1)], [one, -one, -dx, -dy], sg.tau)
    # rotation: R_j − R_i R̃ = X B, columns b_a = e_Rj,a − Σ_b R̃_ba e_Ri,b (‖·‖²_F = Σ_a ‖X b_a‖²)
    c, s = np.cos(dth), np.sin(dth)
    outer([Rc(i + 1, 0), Rc(i, 0), Rc(i, 1)], [one, -c, -s], sg.kappa)
    outer([Rc(i + 1, 1), Rc(i, 0), Rc(i, 1)], [one, s, -c], sg.kappa)
    # range: l − t − z r = X c
    k = np.arange(K)
    onek = np.ones(K)
    outer([lc(sg.beacon_of), tc(sg.pose_of), rc(k)], [onek, -onek, -sg.z], sg.w_range)
    r = np.concatenate([e[0] for e in ents])
    cc = np.concatenate([e[1] for e in ents])
    v = np.concatenate([e[2] for e in ents])
    N = sg.size
    return sp.csr_matrix((v, (r, cc)), shape=(N, N))


def _lifted(sg: Surrogate, th: FloatArray, t: FloatArray, lm: FloatArray) -> FloatArray:
    """``X`` (2 × N) of the point ``(θ, t, l)``, unit vectors at their optimum."""
    n = sg.n
    Rm = rotation(th)  # (n, 2, 2): columns (cos, sin), (−sin, cos)
    R = np.concatenate([Rm[i] for i in range(n)], axis=1) if n else np.zeros((2, 0))
    diff = lm[sg.beacon_of] - t[sg.pose_of]
    u = diff / np.maximum(np.linalg.norm(diff, axis=1), 1e-12)[:, None]
    return np.concatenate([R, t.T, lm.T, u.T], axis=1)


def _negative_pivots(A: sp.spmatrix) -> int | None:
    """Negative eigenvalues of the symmetric sparse ``A`` by the inertia of ``P A Pᵀ = L D Lᵀ``
    (None when SuperLU had to pivot off the diagonal or the factorisation failed)."""
    try:
        lu = splu(
            A.tocsc(),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError:
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    return int((lu.U.diagonal() < 0).sum())


def certify(problem: GraphProblem, values: gtsam.Values, sam_error: float) -> Bound:
    """The lower bound of the module docstring at SAM's solution ``values`` (total error
    ``sam_error``)."""
    sg = surrogate(problem)
    poses = read_poses(values, problem.kept)
    lm = np.array([np.asarray(values.atPoint2(L(i)), dtype=float) for i in sg.ids]).reshape(-1, 2)
    th, t = poses[:, 2], poses[:, :2]
    at_sam = surrogate_cost(sg, th, t, lm)
    th, t, lm = surrogate_minimum(sg, th, t, lm)
    t, lm = t - t[0], lm - t[0]  # t₀ = 0: the column removed below
    local = surrogate_cost(sg, th, t, lm)
    Q = _data_matrix(sg)
    X = _lifted(sg, th, t, lm)
    XQ = np.asarray((Q @ X.T).T)  # 2 × N
    n, m, K = sg.n, sg.m, len(sg.z)
    stat = float(np.abs(XQ[:, 2 * n : 3 * n + m]).max())
    # Λ from X Q = X Λ on the constrained columns, symmetrised
    Rx = X[:, : 2 * n].reshape(2, n, 2).transpose(1, 0, 2)  # R_i
    Gx = XQ[:, : 2 * n].reshape(2, n, 2).transpose(1, 0, 2)  # (X Q) on R_i's columns
    blocks = np.einsum("pij,pik->pjk", Rx, Gx)
    blocks = 0.5 * (blocks + blocks.transpose(0, 2, 1))
    lam_r = np.einsum("ak,ak->k", X[:, 3 * n + m :], XQ[:, 3 * n + m :])
    i = np.arange(n)
    rr = np.concatenate([2 * i, 2 * i, 2 * i + 1, 2 * i + 1, 3 * n + m + np.arange(K)])
    cc = np.concatenate([2 * i, 2 * i + 1, 2 * i, 2 * i + 1, 3 * n + m + np.arange(K)])
    vv = np.concatenate([blocks[:, 0, 0], blocks[:, 0, 1], blocks[:, 1, 0], blocks[:, 1, 1], lam_r])
    N = sg.size
    Lam = sp.csr_matrix((vv, (rr, cc)), shape=(N, N))
    trace = float(blocks[:, 0, 0].sum() + blocks[:, 1, 1].sum() + lam_r.sum())
    S = (Q - Lam).tocsr()
    keep = np.r_[np.arange(2 * n), np.arange(2 * n + 1, N)]  # t₀ removed
    S = S[keep][:, keep]
    d = np.zeros(N)
    d[: 2 * n] = 1.0
    d[3 * n + m :] = 1.0
    D = sp.diags(d[keep])
    scale = float(np.abs(S.diagonal()).max())

    def psd(eta: float) -> bool:
        return _negative_pivots(S + eta * D) == 0

    neg = _negative_pivots(S + 1e-9 * scale * D)
    grid = [rel * scale for rel in 10.0 ** np.arange(-12, 1)]
    ok = next((e for e in grid if psd(e)), None)
    if ok is None:
        return Bound(sam_error, at_sam, local, None, None, stat, neg)
    lo = 0.0 if ok == grid[0] else ok / 10  # fails (or the grid's floor), ``ok`` passes
    for _ in range(12 if ok > grid[0] else 0):  # bisection on a log scale: the bound's η
        mid = np.sqrt(lo * ok) if lo > 0 else ok / 10
        if psd(mid):
            ok = mid
        else:
            lo = mid
    return Bound(sam_error, at_sam, local, trace - ok * (2 * n + K), ok, stat, neg)


def beacon_criterion(sg: Surrogate, t: FloatArray, lm: FloatArray) -> list[float]:
    """``½ Σ_k w_k (1 − z_k/d_k)`` per beacon (the necessary condition above)."""
    d = np.linalg.norm(lm[sg.beacon_of] - t[sg.pose_of], axis=1)
    c = 0.5 * sg.w_range * (1.0 - sg.z / d)
    return [float(c[sg.beacon_of == j].sum()) for j in range(sg.m)]


def checks(problem: GraphProblem, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
    """The surrogate is below SAM's cost (at ``values`` and at random starts) and is ``tr(Q XᵀX)``."""
    from slamkit.smoothing.global_start import random_values

    sg = surrogate(problem)
    Q = _data_matrix(sg)
    rng = np.random.default_rng(0)
    for v in [values] + [random_values(problem, values, rng) for _ in range(3)]:
        poses = read_poses(v, problem.kept)
        lm = np.array([np.asarray(v.atPoint2(L(i)), dtype=float) for i in sg.ids]).reshape(-1, 2)
        f = surrogate_cost(sg, poses[:, 2], poses[:, :2], lm)
        assert f <= graph.error(v) * (1 + 1e-12), (f, graph.error(v))
        X = _lifted(sg, poses[:, 2], poses[:, :2], lm)
        assert abs(np.trace(X @ (Q @ X.T)) - f) <= 1e-9 * max(f, 1.0)


def main() -> None:
    import argparse
    import sys

    from slamkit.datasets import load
    from slamkit.experiments.benchstamp import stamp
    from slamkit.smoothing import SamConfig
    from slamkit.smoothing.graph import build_graph
    from slamkit.smoothing.problem import build_problem
    from slamkit.smoothing.sam import solve_batch

    ap = argparse.ArgumentParser(description="the dual certificate at SAM's default minimum")
    ap.add_argument("--datasets", default="goats16,goats15,plaza1")
    args = ap.parse_args()
    print(stamp(sys.argv).header() + "\n")
    print("# A certificate for SAM's minimum? The dual bound of CORA's relaxation\n")
    print(
        "SAM at its defaults; the surrogate's local minimum by Gauss-Newton from SAM's solution; "
        "`S = Q − Λ` with Λ from its first-order conditions; the smallest shift η with "
        "`S + ηD ⪰ 0` (LDLᵀ inertia, bisection) gives the bound `tr(Λ) − η (2n + K)`.\n"
    )
    print(
        "| dataset | F (SAM) | surrogate at SAM | surrogate minimum | |∂f/∂(t,l)| | "
        "negative pivots of S + 1e-9·max|S_ii|·D | η | lower bound | ½Σ w(1 − z/d) per beacon |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for name in [n for n in args.datasets.split(",") if n]:
        log = load(name)
        cfg = SamConfig(covariances="none")
        problem = build_problem(log, cfg)
        graph, values = build_graph(problem)
        result, _ = solve_batch(graph, values, cfg, name)
        F = float(graph.error(result))
        checks(problem, graph, result)
        b = certify(problem, result, F)
        sg = surrogate(problem)
        poses = read_poses(result, problem.kept)
        lm = np.array([np.asarray(result.atPoint2(L(i)), dtype=float) for i in sg.ids])
        _, t, lm = surrogate_minimum(sg, poses[:, 2], poses[:, :2], lm)
        crit = ", ".join(f"{c:+.2f}" for c in beacon_criterion(sg, t, lm))
        lb = "–" if b.lower_bound is None else f"{b.lower_bound:.4g}"
        eta = "–" if b.eta is None else f"{b.eta:.3g}"
        print(
            f"| {name} | {F:.6g} | {b.surrogate_at_sam:.6g} | {b.surrogate_local:.6g} | "
            f"{b.stationarity:.1e} | {b.negative_pivots} | {eta} | {lb} | {crit} |"
        )


if __name__ == "__main__":
    main()
