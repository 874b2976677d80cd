"""Compiled kernels of Hf SLAM's hot path (numba): the cuckoo search over a step's nests with the
bearing-range fitness of eq. 54 (the Hf SLAM paper) in one compiled call (:func:`cuckoo_br`),
the noise adaptation's rows of a step (:func:`adapt_rows`), eq. 56's likelihood
(:func:`rows_loglik`) and the corrected weight's prior-over-proposal ratio
(:func:`log_prior_over_proposal`).

The numpy :func:`slamkit.filtering.cuckoo.cuckoo_search` with
:func:`slamkit.filtering.hfslam_weights.br_log_fitness_numpy` is the reference: :func:`cuckoo_br` makes the
same moves from the same random numbers (:class:`~slamkit.filtering.cuckoo.CuckooDraws`, drawn in
numpy before the call), nest by nest in compiled loops, and is tested equal to it; likewise
:func:`adapt_rows` and ``hfslam_adaptation.NoiseAdaptation.rows`` (numpy), :func:`rows_loglik` and
``hfslam_weights.step_likelihood``. In numpy a
search of 10 iterations costs about forty array expressions on ``(P, J)`` arrays per iteration
(≈ 2 ms a step whatever ``P``); compiled, one fitness evaluation of one nest is ``J`` ``atan2``
and ``hypot``.

Compiled with ``cache=True`` on first use, as :mod:`slamkit.filtering._ukf_kernels` (whose
sensor-pose and residual helpers it calls); importing this module compiles nothing.
"""

from __future__ import annotations

import math

import numpy as np

from slamkit.filtering._ukf_kernels import _jit, _sensor_pose, _wrap, _wrap_residual

__all__ = [
    "adapt_rows",
    "cuckoo_br",
    "cuckoo_step_br",
    "ifls_output_stacked",
    "log_prior_over_proposal",
    "rows_loglik",
    "window_moments",
    "window_push",
]


@_jit
def _fitness(
    s0: float,
    s1: float,
    s2: float,
    k: int,
    lm: np.ndarray,
    rinv: np.ndarray,
    z: np.ndarray,
    offset: np.ndarray,
    use_offset: bool,
) -> float:
    """Eq. 54's log-fitness ``−½ Σ_j w_kj ν_kjᵀ R_j⁻¹ ν_kj`` of nest ``k`` at pose
    ``(s0, s1, s2)``: ``lm (P, J, 3)`` each particle's landmark ``(x, y)`` and ``w`` (1 where it
    has the landmark), ``rinv (J, 3)`` the entries ``(00, 01 + 10, 11)`` of ``R_j⁻¹``, ``z (J,
    2)`` the measurements (``_ukf_kernels.br_log_fitness`` for one nest)."""
    if use_offset:
        s0, s1, s2 = _sensor_pose(s0, s1, s2, offset[0], offset[1], offset[2])
    acc = 0.0
    for j in range(lm.shape[1]):
        w = lm[k, j, 2]
        if w == 0.0:
            continue
        dx, dy = lm[k, j, 0] - s0, lm[k, j, 1] - s1
        nr = z[j, 0] - math.sqrt(dx * dx + dy * dy)
        nb = _wrap_residual(z[j, 1] - math.atan2(dy, dx) + s2)
        acc += (nr * nr * rinv[j, 0] + nr * nb * rinv[j, 1] + nb * nb * rinv[j, 2]) * w
    return -0.5 * acc


@_jit
def cuckoo_br(
    x: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    levy: np.ndarray,
    r: np.ndarray,
    found: np.ndarray,
    r1: np.ndarray,
    perm_a: np.ndarray,
    perm_b: np.ndarray,
    c1: float,
    threshold: float,
    use_threshold: bool,
    lm: np.ndarray,
    rinv: np.ndarray,
    z: np.ndarray,
    offset: np.ndarray,
    use_offset: bool,
) -> tuple[np.ndarray, int]:
    """:func:`~slamkit.filtering.cuckoo.cuckoo_search` with eq. 54's bearing-range fitness:
    nests ``x (P, 3)`` are moved in place; returns their log-fitness and the iterations run.

    ``levy, r, found (I, P, 3)``, ``r1, perm_a, perm_b (I, P)`` are the search's random numbers
    (:class:`~slamkit.filtering.cuckoo.CuckooDraws`); ``lo, hi (3,)`` the bounds (eq. 17); the
    landmarks, ``R⁻¹`` and measurements as :func:`_fitness` takes them. Each half-iteration evaluates every
    candidate from the same population before any nest is replaced, as the numpy search does."""
    P, d = x.shape
    n_it = levy.shape[0]
    f = np.empty(P)
    for k in range(P):
        f[k] = _fitness(x[k, 0], x[k, 1], x[k, 2], k, lm, rinv, z, offset, use_offset)
    new = np.empty((P, d))
    fn = np.empty(P)
    done = 0
    for i in range(n_it):
        kb = 0
        for k in range(1, P):
            if f[k] > f[kb]:
                kb = k
        if use_threshold and f[kb] >= threshold:
            break
        done = i + 1
        # Lévy flight toward the best nest (eq. 15/55), bounds (eq. 17); the best nest and a
        # nest with no component discovered stay where they are (their fitness is known)
        for k in range(P):
            if k == kb:
                fn[k] = f[k]
                continue
            for c in range(d):
                v = x[k, c] + c1 * levy[i, k, c] * (x[k, c] - x[kb, c]) * r[i, k, c]
                new[k, c] = min(max(v, lo[c]), hi[c])
            fn[k] = _fitness(new[k, 0], new[k, 1], new[k, 2], k, lm, rinv, z, offset, use_offset)
        for k in range(P):
            if fn[k] > f[k]:
                f[k] = fn[k]
                for c in range(d):
                    x[k, c] = new[k, c]
        # abandonment of discovered nests (eq. 16)
        for k in range(P):
            a, b = perm_a[i, k], perm_b[i, k]
            moved = False
            for c in range(d):
                v = x[k, c]
                if found[i, k, c]:
                    v = v + r1[i, k] * (x[a, c] - x[b, c])
                    moved = True
                new[k, c] = min(max(v, lo[c]), hi[c])
            if not moved:
                fn[k] = f[k]
                continue
            fn[k] = _fitness(new[k, 0], new[k, 1], new[k, 2], k, lm, rinv, z, offset, use_offset)
        for k in range(P):
            if fn[k] > f[k]:
                f[k] = fn[k]
                for c in range(d):
                    x[k, c] = new[k, c]
    return f, done


@_jit
def _quad_logdet(d: np.ndarray, C: np.ndarray) -> tuple[float, float]:
    """``dᵀ C⁻¹ d`` and ``log det C`` for ``m`` = 1 or 2 (explicit inverse)."""
    if d.shape[0] == 1:
        return d[0] * d[0] / C[0, 0], math.log(C[0, 0])
    det = C[0, 0] * C[1, 1] - C[0, 1] * C[1, 0]
    q = (C[1, 1] * d[0] * d[0] - (C[0, 1] + C[1, 0]) * d[0] * d[1] + C[0, 0] * d[1] * d[1]) / det
    return q, math.log(det)


@_jit
def rows_loglik(nu: np.ndarray, S: np.ndarray, had: np.ndarray) -> np.ndarray:
    """``Σ_j log N(ν_nj; 0, S_nj)`` over the rows particle ``n`` has (``had``), ``(N,)``; ``ν (N,
    J, m)``, ``S (N, J, m, m)``, ``m`` = 1 or 2 (Hf SLAM's eq. 56 likelihood)."""
    N, J, m = nu.shape
    out = np.zeros(N)
    c = m * math.log(2.0 * math.pi)
    for n in range(N):
        for j in range(J):
            if had[n, j]:
                q, ld = _quad_logdet(nu[n, j], S[n, j])
                out[n] -= 0.5 * (q + ld + c)
    return out


@_jit
def adapt_rows(
    nu: np.ndarray,
    S: np.ndarray,
    had: np.ndarray,
    w: np.ndarray,
    r: np.ndarray,
    gate: float,
    paired: bool,
    slot: np.ndarray,
    ident: np.ndarray,
    t: float,
    gap: float,
    p_nu: np.ndarray,
    p_S: np.ndarray,
    p_r: np.ndarray,
    p_t: np.ndarray,
    p_id: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int]:
    """``hfslam_adaptation.NoiseAdaptation.rows`` compiled: the rows of a batch of landmark updates (``ν (N, J,
    m)``, ``S (N, J, m, m)``, ``had (N, J)``; weights ``w (N,)``, R's diagonal ``r (m,)``, the
    gate ``gate`` (``inf``: none)). ``paired``: the differences from each particle's last
    innovation of the same landmark (slot ``slot``, id ``ident`` ``(N, J)``) within ``gap`` of
    ``t``, read from and written to ``p_*`` (each particle's last innovation, its covariance,
    its R, time and id per slot). Returns ``ν² (J', m)``, ``a (J', m)`` (the theoretical
    covariance without R, in units of R) in the first ``J'`` rows, and ``J'``."""
    N, J, m = nu.shape
    rr = np.zeros((J, m))
    aa = np.zeros((J, m))
    d = np.empty(m)
    C = np.empty((m, m))
    a_n = np.empty(m)
    count = 0
    for j in range(J):
        tot = 0.0
        acc_r = np.zeros(m)
        acc_a = np.zeros(m)
        for n in range(N):
            if not had[n, j]:
                continue
            ok = True
            if paired:
                s = slot[n, j]
                ok = p_t[n, s] >= t - gap and p_id[n, s] == ident[n, j]
                if ok:
                    for i in range(m):
                        d[i] = nu[n, j, i] - p_nu[n, s, i]
                        a_n[i] = (S[n, j, i, i] - r[i]) / r[i] + (
                            p_S[n, s, i, i] - p_r[n, s, i]
                        ) / p_r[n, s, i]
                        for k in range(m):
                            C[i, k] = S[n, j, i, k] + p_S[n, s, i, k]
                for i in range(m):  # this innovation becomes the particle's last one
                    p_nu[n, s, i] = nu[n, j, i]
                    p_r[n, s, i] = r[i]
                    for k in range(m):
                        p_S[n, s, i, k] = S[n, j, i, k]
                p_t[n, s] = t
                p_id[n, s] = ident[n, j]
            else:
                for i in range(m):
                    d[i] = nu[n, j, i]
                    a_n[i] = (S[n, j, i, i] - r[i]) / r[i]
                    for k in range(m):
                        C[i, k] = S[n, j, i, k]
            if not ok:
                continue
            if gate < math.inf:
                q, _ = _quad_logdet(d, C)
                if not q <= gate:
                    continue
            tot += w[n]
            for i in range(m):
                acc_r[i] += w[n] * d[i] * d[i]
                acc_a[i] += w[n] * a_n[i]
        if tot > 0.0:
            for i in range(m):
                rr[count, i] = acc_r[i] / tot
                aa[count, i] = acc_a[i] / tot
            count += 1
    return rr, aa, count


@_jit
def cuckoo_step_br(
    xs: np.ndarray,
    mu: np.ndarray,
    seen: np.ndarray,
    cols: np.ndarray,
    z: np.ndarray,
    R: np.ndarray,
    g: np.ndarray,
    u: np.ndarray,
    pa: float,
    sigma_u: float,
    inv_beta: float,
    c1: float,
    threshold: float,
    use_threshold: bool,
    offset: np.ndarray,
    use_offset: bool,
) -> tuple[np.ndarray, int]:
    """Hf SLAM's cuckoo search of one step (``hfslam.HfSLAMRunner._cuckoo`` with a
    bearing-range sensor) in one call: the sampled poses ``xs (N, 3)`` as nests in a chart with
    headings unwrapped around their circular mean, bounds the box they span (eq. 17), the
    fitness of eq. 54 against each particle's landmarks ``mu, seen (N, L, ·)`` of the step's
    slots ``cols (J,)`` with ``z (J, 2)``, ``R (J, 2, 2)``; the search's random numbers from
    :func:`~slamkit.filtering.cuckoo.raw_cuckoo_draws`' ``g (3, I, N, 3)`` and ``u (I, 6, N)``
    (transformed as :func:`~slamkit.filtering.cuckoo.cuckoo_draws_from` does). Returns the
    moved poses (headings wrapped) and the iterations run."""
    N = xs.shape[0]
    J = cols.shape[0]
    n_it = g.shape[1]
    lm = np.zeros((N, J, 3))
    anyseen = False
    for k in range(N):
        for j in range(J):
            c = cols[j]
            lm[k, j, 0] = mu[k, c, 0]
            lm[k, j, 1] = mu[k, c, 1]
            if seen[k, c]:
                lm[k, j, 2] = 1.0
                anyseen = True
    if not anyseen:
        return xs.copy(), 0
    rinv = np.empty((J, 3))
    for j in range(J):
        det = R[j, 0, 0] * R[j, 1, 1] - R[j, 0, 1] * R[j, 1, 0]
        rinv[j, 0] = R[j, 1, 1] / det
        rinv[j, 1] = -(R[j, 0, 1] + R[j, 1, 0]) / det
        rinv[j, 2] = R[j, 0, 0] / det
    sn, cs = 0.0, 0.0
    for k in range(N):
        sn += math.sin(xs[k, 2])
        cs += math.cos(xs[k, 2])
    ref = math.atan2(sn, cs)
    x = np.empty((N, 3))
    lo = np.full(3, math.inf)
    hi = np.full(3, -math.inf)
    for k in range(N):
        x[k, 0] = xs[k, 0]
        x[k, 1] = xs[k, 1]
        x[k, 2] = ref + _wrap(xs[k, 2] - ref)
        for c in range(3):
            lo[c] = min(lo[c], x[k, c])
            hi[c] = max(hi[c], x[k, c])
    levy = np.empty((n_it, N, 3))
    found = np.empty((n_it, N, 3), np.bool_)
    for i in range(n_it):
        for k in range(N):
            for c in range(3):
                levy[i, k, c] = sigma_u * g[0, i, k, c] / abs(g[1, i, k, c]) ** inv_beta
                found[i, k, c] = u[i, c, k] < pa
    perm_a = np.empty((n_it, N), np.int64)
    perm_b = np.empty((n_it, N), np.int64)
    for i in range(n_it):
        perm_a[i] = np.argsort(u[i, 4])
        perm_b[i] = np.argsort(u[i, 5])
    _, done = cuckoo_br(
        x,
        lo,
        hi,
        levy,
        g[2],
        found,
        u[:, 3],
        perm_a,
        perm_b,
        c1,
        threshold,
        use_threshold,
        lm,
        rinv,
        z,
        offset,
        use_offset,
    )
    for k in range(N):
        x[k, 2] = _wrap(x[k, 2])
    return x, done


@_jit
def ifls_output_stacked(
    X: np.ndarray,
    m_mu: np.ndarray,
    s_mu_up: np.ndarray,
    s_mu_lo: np.ndarray,
    m_nu: np.ndarray,
    s_nu_up: np.ndarray,
    s_nu_lo: np.ndarray,
    w_mu: np.ndarray,
    b_mu: np.ndarray,
    w_nu: np.ndarray,
    b_nu: np.ndarray,
    beta: np.ndarray,
    h: np.ndarray,
) -> np.ndarray:
    """The output (eq. 48) of ``m`` stacked IFLS (rules ``(m, K, n)``) at inputs ``X (m, n)``:
    ``ifls.IFLSStack.output`` compiled."""
    m, K, n = m_mu.shape
    out = np.empty(m)
    for i in range(m):
        hn = h[i] ** n
        A_mu = A_nu = Y_mu = Y_nu = 0.0
        for k in range(K):
            g_up = g_lo = v_up = v_lo = 1.0
            F_mu, F_nu = b_mu[i, k], b_nu[i, k]
            for q in range(n):
                x = X[i, q]
                g_up *= math.exp(-0.5 * ((x - m_mu[i, k, q]) / s_mu_up[i, k, q]) ** 2)
                g_lo *= math.exp(-0.5 * ((x - m_mu[i, k, q]) / s_mu_lo[i, k, q]) ** 2)
                v_up *= 1.0 - math.exp(-0.5 * ((x - m_nu[i, k, q]) / s_nu_up[i, k, q]) ** 2)
                v_lo *= 1.0 - math.exp(-0.5 * ((x - m_nu[i, k, q]) / s_nu_lo[i, k, q]) ** 2)
                F_mu += w_mu[i, k, q] * x
                F_nu += w_nu[i, k, q] * x
            a_mu = hn * (g_up + g_lo)
            a_nu = hn * (v_up + v_lo)
            A_mu += a_mu
            A_nu += a_nu
            Y_mu += a_mu * F_mu
            Y_nu += a_nu * F_nu
        out[i] = (1.0 - beta[i]) * Y_mu / (A_mu + 1e-300) + beta[i] * Y_nu / (A_nu + 1e-300)
    return out


@_jit
def window_push(
    rr: np.ndarray,
    a: np.ndarray,
    omega: np.ndarray,
    pos: int,
    size: int,
    kappa: float,
    new_rr: np.ndarray,
    new_a: np.ndarray,
    n_new: int,
) -> tuple[int, int]:
    """``hfslam_adaptation.NoiseAdaptation.push`` compiled: the first ``n_new`` rows of ``new_rr, new_a`` into
    the ring buffers ``rr, a, omega (W, m)`` (weights ``(κ / (a + κ))²``); returns the new
    position and size."""
    W, m = rr.shape
    first = max(0, n_new - W)
    for j in range(first, n_new):
        for i in range(m):
            rr[pos, i] = new_rr[j, i]
            a[pos, i] = new_a[j, i]
            v = kappa / (new_a[j, i] + kappa)
            omega[pos, i] = v * v
        pos = (pos + 1) % W
    return pos, min(size + n_new - first, W)


@_jit
def window_moments(
    rr: np.ndarray,
    a: np.ndarray,
    omega: np.ndarray,
    size: int,
    scale: float,
    r: np.ndarray,
    kappa: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``hfslam_adaptation.NoiseAdaptation.moments_now`` compiled: ``Ĉ`` and ``X`` over the first ``size`` rows
    of the window."""
    m = rr.shape[1]
    C = np.zeros(m)
    X = np.zeros(m)
    for i in range(m):
        tw = sc = sa = 0.0
        for j in range(size):
            tw += omega[j, i]
            sc += omega[j, i] * rr[j, i]
            sa += omega[j, i] * a[j, i]
        C[i] = sc / tw * scale
        X[i] = r[i] * (sa / tw + kappa)
    return C, X


@_jit
def _jacobi_eigh3(A: np.ndarray, vals: np.ndarray, V: np.ndarray) -> None:
    """Eigenvalues ``vals (3,)`` and eigenvectors (the columns of ``V``) of the symmetric 3 × 3
    ``A`` by cyclic Jacobi rotations (``A`` is overwritten)."""
    for i in range(3):
        for j in range(3):
            V[i, j] = 1.0 if i == j else 0.0
    for _ in range(50):
        off = abs(A[0, 1]) + abs(A[0, 2]) + abs(A[1, 2])
        scale = abs(A[0, 0]) + abs(A[1, 1]) + abs(A[2, 2])
        if off <= 1e-18 * scale or off == 0.0:
            break
        for p in range(2):
            for q in range(p + 1, 3):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(3):  # A ← Jᵀ A J
                    akp, akq = A[k, p], A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(3):
                    apk, aqk = A[p, k], A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
                for k in range(3):
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p] = c * vkp - s * vkq
                    V[k, q] = s * vkp + c * vkq
    for i in range(3):
        vals[i] = A[i, i]


@_jit
def log_prior_over_proposal(
    x: np.ndarray, x_prior: np.ndarray, P_prior: np.ndarray, x_prop: np.ndarray, P_prop: np.ndarray
) -> np.ndarray:
    """``hfslam_weights.log_prior_over_proposal`` compiled: ``log N(x; x̄⁻, P⁻) − log N(x; x̂⁺, P⁺)`` per
    particle on the range of ``P⁻`` (its eigenvalues above ``10⁻⁹`` of the largest), the
    eigendecomposition by Jacobi rotations instead of LAPACK's."""
    N = x.shape[0]
    out = np.empty(N)
    A = np.empty((3, 3))
    V = np.empty((3, 3))
    vals = np.empty(3)
    s = np.empty(3)
    y = np.empty(3)
    r = np.empty(3)
    C = np.empty((3, 3))
    W = np.empty((3, 3))
    L = np.zeros((3, 3))
    d = np.empty(3)
    e = np.empty(3)
    for n in range(N):
        for i in range(3):
            d[i] = x[n, i] - x_prior[n, i]
            e[i] = x_prop[n, i] - x_prior[n, i]
            for j in range(3):
                A[i, j] = 0.5 * (P_prior[n, i, j] + P_prior[n, j, i])
        d[2] = _wrap_residual(d[2])
        e[2] = _wrap_residual(e[2])
        _jacobi_eigh3(A, vals, V)
        top = max(vals[0], vals[1], vals[2])
        thr = 1e-9 * max(top, 1e-300)
        for i in range(3):
            s[i] = 1.0 / math.sqrt(vals[i]) if vals[i] > thr else 0.0
        for i in range(3):  # y = s Vᵀ d, r = y − s Vᵀ e
            vd = ve = 0.0
            for k in range(3):
                vd += V[k, i] * d[k]
                ve += V[k, i] * e[k]
            y[i] = s[i] * vd
            r[i] = y[i] - s[i] * ve
        for i in range(3):  # W = P⁺ V
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += P_prop[n, i, k] * V[k, j]
                W[i, j] = acc
        for i in range(3):  # C = s Vᵀ P⁺ V s on the kept block, 1 on the others' diagonal
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += V[k, i] * W[k, j]
                C[i, j] = s[i] * acc * s[j]
        for i in range(3):
            for j in range(3):
                if s[i] == 0.0 or s[j] == 0.0:
                    C[i, j] = 1.0 if i == j else 0.0
        for i in range(3):  # symmetrise
            for j in range(i + 1, 3):
                m = 0.5 * (C[i, j] + C[j, i])
                C[i, j] = C[j, i] = m
        logdet = 0.0
        for j in range(3):  # Cholesky
            acc = C[j, j]
            for k in range(j):
                acc -= L[j, k] * L[j, k]
            L[j, j] = math.sqrt(acc)
            logdet += 2.0 * math.log(L[j, j])
            for i in range(j + 1, 3):
                acc = C[i, j]
                for k in range(j):
                    acc -= L[i, k] * L[j, k]
                L[i, j] = acc / L[j, j]
        vv = yy = 0.0
        for i in range(3):  # v = L⁻¹ r
            acc = r[i]
            for k in range(i):
                acc -= L[i, k] * r[k]
            r[i] = acc / L[i, i]
            vv += r[i] * r[i]
            yy += y[i] * y[i]
        out[n] = -0.5 * yy + 0.5 * vv + 0.5 * logdet
    return out
