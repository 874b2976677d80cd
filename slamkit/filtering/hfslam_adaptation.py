"""Hf SLAM's measurement-noise adaptation (the Hf SLAM paper §3, eqs. 38-41), as
:mod:`slamkit.filtering.hfslam` describes it: the rows of a step's landmark updates that some
particle had mapped (:func:`innovation_rows`), differenced per particle and landmark
(:class:`InnovationPairs`), gated with the truncated-Gaussian rescale (:func:`gate_factor`), and the
moving window of them with R's adapted diagonal (:class:`NoiseAdaptation`); the compiled rows and
window are :mod:`slamkit.filtering._hfslam_kernels`'."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.ufastslam_updates import _inv_small
from slamkit.geometry import FloatArray

__all__ = [
    "AdaptationOptions",
    "InnovationPairs",
    "NoiseAdaptation",
    "gate_factor",
    "innovation_rows",
]


class AdaptationOptions(Protocol):
    """The options the adaptation's window is made from (:class:`~slamkit.filtering.hfslam.HfSLAMConfig`'s)."""

    @property
    def ifls_gate(self) -> float | None: ...
    @property
    def ifls_innovations(self) -> str: ...
    @property
    def ifls_window(self) -> int: ...


def _chi2_cdf(x: float, k: int) -> float:
    """``P(χ²_k ≤ x)`` for ``k`` in 1-4 (closed forms)."""
    if x <= 0.0:
        return 0.0
    if k % 2 == 0:  # 1 − e^{−x/2} Σ_{i<k/2} (x/2)^i / i!
        h = 0.5 * x
        return 1.0 - math.exp(-h) * sum(h**i / math.factorial(i) for i in range(k // 2))
    p = math.erf(math.sqrt(0.5 * x))
    if k == 3:
        p -= math.sqrt(2.0 * x / math.pi) * math.exp(-0.5 * x)
    elif k != 1:
        raise EstimatorError(f"χ² CDF with {k} degrees of freedom is not needed here")
    return p


def _chi2_quantile(p: float, k: int) -> float:
    """The χ²_k quantile ``p`` by bisection on :func:`_chi2_cdf` (k ≤ 2)."""
    if k == 2:
        return -2.0 * math.log1p(-p)
    lo, hi = 0.0, 200.0
    for _ in range(200):  # bisection to machine precision
        mid = 0.5 * (lo + hi)
        if _chi2_cdf(mid, k) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def gate_factor(p: float, m: int) -> tuple[float, float]:
    """The χ²_m quantile ``g`` of ``p`` and the truncated-Gaussian factor
    ``c = P(χ²_{m+2} ≤ g) / P(χ²_m ≤ g)``: for ``ν ~ N(0, S)`` in ``m`` dimensions,
    ``E[ν νᵀ | νᵀ S⁻¹ ν ≤ g] = c S``."""
    g = _chi2_quantile(p, m)
    return g, _chi2_cdf(g, m + 2) / _chi2_cdf(g, m)


def innovation_rows(
    nu: FloatArray,
    S: FloatArray,
    had: np.ndarray,
    w: FloatArray,
    a: FloatArray,
    gate: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The rows a batch of landmark updates adds to the adaptation's window.

    ``nu (N, J, m)`` and ``S (N, J, m, m)`` are the particles' innovations and their covariances
    (eq. 33; or their differences and the covariance of the difference), ``had (N, J)`` which
    particles have the row, ``w (N,)`` the particles' normalised weights, ``a (N, J, m)`` the part
    of ``diag S`` that is not R, in units of R. A row counts where some particle has it and,
    with ``gate``, that particle's ``νᵀ S⁻¹ ν ≤ gate``; its particles are weighted by ``w``
    renormalised over those that count. Returns, per row that counts, ``ν²`` (the diagonal of
    eq. 38's ``r rᵀ``) and ``a``, both ``(J', m)``.
    """
    ok = np.asarray(had, dtype=bool)
    if gate is not None:
        d2 = np.einsum("nji,njik,njk->nj", nu, _inv_small(S), nu)
        ok = ok & (d2 <= gate)
    wj = w[:, None] * ok  # (N, J)
    tot = wj.sum(0)
    keep = tot > 0
    wj = wj[:, keep] / tot[keep]
    rr = np.einsum("nj,nji->ji", wj, nu[:, keep] ** 2)
    return rr, np.einsum("nj,nji->ji", wj, a[:, keep])


def _relative(S: FloatArray, r: ArrayLike) -> FloatArray:
    """``(diag S − r) / r``: the part of eq. 33's innovation covariance that is not R, in units
    of the R it was made with."""
    r = np.asarray(r, dtype=float)
    return np.asarray((np.diagonal(S, axis1=-2, axis2=-1) - r) / r)


@dataclass
class InnovationPairs:
    """Each particle's last innovation of each landmark slot, for ``"differenced"``: ``ν (N, L,
    m)``, its covariance ``S (N, L, m, m)`` and the R it was made with ``(N, L, m)``, its time
    ``(N, L)`` (−∞: none) and the slot's landmark id then ``(N, L)`` (a slot can be reused)."""

    nu: FloatArray
    S: FloatArray
    r: FloatArray
    t: FloatArray
    ident: np.ndarray

    @classmethod
    def empty(cls, N: int, L: int, m: int) -> InnovationPairs:
        return cls(
            np.zeros((N, L, m)),
            np.tile(np.eye(m), (N, L, 1, 1)),
            np.ones((N, L, m)),
            np.full((N, L), -np.inf),
            np.full((N, L), -1, np.int64),
        )

    def ensure(self, L: int) -> None:
        """At least ``L`` slots."""
        have = self.t.shape[1]
        if have >= L:
            return
        N, _, m = self.nu.shape
        more = InnovationPairs.empty(N, max(L, 2 * have) - have, m)
        for name in ("nu", "S", "r", "t", "ident"):
            setattr(self, name, np.concatenate([getattr(self, name), getattr(more, name)], 1))

    def take(self, idx: np.ndarray) -> None:
        """Follow a resampling: particle ``i`` becomes a copy of ``idx[i]``."""
        for name in ("nu", "S", "r", "t", "ident"):
            setattr(self, name, getattr(self, name)[idx])


@dataclass
class NoiseAdaptation:
    """State of the noise adaptation: R's diagonal, the window of rows (a ring buffer of ``ν²``,
    their theoretical covariance without R in units of R, and their weights), ``κ`` (how many R
    a row's theoretical covariance holds: 1, or 2 for a difference of two innovations) and the
    last M."""

    r: FloatArray  # (m,) the adapted diagonal of R
    r0: FloatArray
    rr: FloatArray  # (W, m) the rows' ν²
    a: FloatArray  # (W, m) the rows' theoretical covariance without R, in units of R
    omega: FloatArray  # (W, m) the rows' weights (R / their variance)²
    kappa: float
    gate: float | None
    scale: float  # 1 / the gate's truncation factor
    compiled: bool  # the rows by :func:`~slamkit.filtering._hfslam_kernels.adapt_rows`
    size: int = 0
    pos: int = 0
    M_prev: FloatArray | None = None
    pairs: InnovationPairs | None = None
    history: list[FloatArray] = field(default_factory=list)
    samples: list[tuple[FloatArray, FloatArray]] = field(default_factory=list)
    sample_steps: list[int] = field(default_factory=list)  # len(history) at each sample
    moments: list[FloatArray] = field(default_factory=list)  # (Ĉ, X) at each sample

    @classmethod
    def start(
        cls, r0: FloatArray, config: AdaptationOptions, N: int, L: int, compiled: bool
    ) -> NoiseAdaptation:
        m = len(r0)
        gate = config.ifls_gate
        g, c = gate_factor(gate, m) if gate is not None else (None, 1.0)
        diff = config.ifls_innovations == "differenced"
        W = config.ifls_window
        return cls(
            r0.copy(),
            r0.copy(),
            np.zeros((W, m)),
            np.zeros((W, m)),
            np.zeros((W, m)),
            2.0 if diff else 1.0,
            g,
            1.0 / c,
            compiled,
            pairs=InnovationPairs.empty(N, L, m) if diff else None,
        )

    def push(self, rr: FloatArray, a: FloatArray) -> None:
        """Append rows ``(J, m)``, dropping the oldest beyond the window."""
        if self.compiled:
            from slamkit.filtering import _hfslam_kernels as hk

            self.pos, self.size = hk.window_push(
                self.rr, self.a, self.omega, self.pos, self.size, self.kappa, rr, a, len(rr)
            )
            return
        W = len(self.rr)
        n = min(len(rr), W)
        idx = (self.pos + np.arange(n)) % W
        self.rr[idx] = rr[len(rr) - n :]
        self.a[idx] = a[len(rr) - n :]
        self.omega[idx] = (self.kappa / (self.a[idx] + self.kappa)) ** 2
        self.pos = (self.pos + n) % W
        self.size = min(self.size + n, W)

    def moments_now(self) -> tuple[FloatArray, FloatArray]:
        """``Ĉ`` (eq. 38, rescaled by the gate) and ``X`` (eq. 39) over the window, the rows
        weighted by ``ω`` and ``X`` at the current R (it is proportional to R)."""
        n = self.size
        if self.compiled:
            from slamkit.filtering import _hfslam_kernels as hk

            C, X = hk.window_moments(self.rr, self.a, self.omega, n, self.scale, self.r, self.kappa)
            return C, X
        w = self.omega[:n] / self.omega[:n].sum(0)
        C_hat = (w * self.rr[:n]).sum(0) * self.scale
        return C_hat, self.r * ((w * self.a[:n]).sum(0) + self.kappa)

    def rows(
        self,
        nu: FloatArray,
        S: FloatArray,
        had: np.ndarray,
        w: FloatArray,
        slot: np.ndarray,
        ident: np.ndarray,
        t: float,
        gap: float,
    ) -> tuple[FloatArray, FloatArray]:
        """A batch's rows (:func:`innovation_rows`): the innovations themselves, or with
        :attr:`pairs` the differences from each particle's last innovation of the same landmark
        within ``gap`` seconds (whose covariance is the sum, with R twice), recording the new
        ones. ``slot, ident (N, J)``: each row's landmark slot and id per particle."""
        p = self.pairs
        if self.compiled:
            return self._rows_compiled(nu, S, had, w, slot, ident, t, gap)
        a = _relative(S, self.r)
        if p is None:
            return innovation_rows(nu, S, had, w, a, self.gate)
        n = np.arange(len(nu))[:, None]
        p.ensure(int(slot.max()) + 1)
        ok = had & (p.t[n, slot] >= t - gap) & (p.ident[n, slot] == ident)
        a_prev = _relative(p.S[n, slot], p.r[n, slot])
        out = innovation_rows(nu - p.nu[n, slot], S + p.S[n, slot], ok, w, a + a_prev, self.gate)
        sel = np.asarray(had, dtype=bool)
        ns, ss = np.broadcast_to(n, slot.shape)[sel], slot[sel]
        p.nu[ns, ss], p.S[ns, ss], p.r[ns, ss] = nu[sel], S[sel], self.r
        p.t[ns, ss], p.ident[ns, ss] = t, ident[sel]
        return out

    def _rows_compiled(
        self,
        nu: FloatArray,
        S: FloatArray,
        had: np.ndarray,
        w: FloatArray,
        slot: np.ndarray,
        ident: np.ndarray,
        t: float,
        gap: float,
    ) -> tuple[FloatArray, FloatArray]:
        from slamkit.filtering import _hfslam_kernels as hk

        p = self.pairs
        c = np.ascontiguousarray
        if p is None:  # the kernel's pair arrays go unused
            N, m = len(nu), nu.shape[-1]
            p = InnovationPairs.empty(N, 1, m)
            slot = ident = np.zeros((N, nu.shape[1]), np.int64)
        else:
            p.ensure(int(slot.max()) + 1)
        rr, a, n = hk.adapt_rows(
            c(nu),
            c(S),
            c(had),
            c(w),
            self.r,
            np.inf if self.gate is None else self.gate,
            self.pairs is not None,
            c(slot, dtype=np.int64),
            c(ident, dtype=np.int64),
            t,
            gap,
            p.nu,
            p.S,
            p.r,
            p.t,
            p.ident,
        )
        return rr[:n], a[:n]
