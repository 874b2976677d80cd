"""Interval type-2 intuitionistic fuzzy logic system (IT2-IFLS) for measurement-noise adaptation,
with analytic gradients and offline gradient-descent training (the Hf SLAM paper, §3.1, eqs.
38-53).

One system has two inputs ``x = (M_t, ΔM_t)`` (mismatch, eq. 39, and its change, eq. 40) and one
output ``ΔR`` (eq. 41); Hf SLAM uses one per diagonal element of R. ``K`` rules (eq. 42-44), each
with, per input ``i``:

- upper and lower Gaussian **membership** functions with a common centre ``m^μ`` and widths
  ``σ̄^μ ≥ σ^μ``: ``μ̄ = h g(x; m^μ, σ̄^μ)``, ``μ = h g(x; m^μ, σ^μ)``, ``g = exp(−(x − m)²/2σ²)``;
- upper and lower **non-membership** functions ``ν̄ = h (1 − g(x; m^ν, σ^ν_a))``,
  ``ν = h (1 − g(x; m^ν, σ^ν_b))`` with ``σ^ν_a ≤ σ^ν_b`` (so ``ν̄ ≥ ν``);

``h = 1 − π`` with a fixed hesitation index ``π`` (eqs. 7-9). With equal MF and NMF centres and
widths, ``μ + ν = h ≤ 1`` (Definition 4); training may move them apart and the constraint is then
not enforced. Firing strengths by the product t-norm (eqs. 45-46), linear TSK consequents
``F_k^μ = w_k^μ · x + b_k^μ``, ``F_k^ν = w_k^ν · x + b_k^ν`` (eqs. 43-44), output (eq. 48)

``F = (1 − β) Σ_k (f_k^μ + f̄_k^μ) F_k^μ / Σ_k (f_k^μ + f̄_k^μ)
    + β Σ_k (f_k^ν + f̄_k^ν) F_k^ν / Σ_k (f_k^ν + f̄_k^ν)``.

**Scaling (ours; the paper does not give one):** the inputs are the mismatch relative to the
current diagonal element, ``x = (M_t / R_ii, ΔM_t / R_ii)``, and the output is relative too,
``ΔR_ii = R_ii F(x)``, so one system serves range [m²] and bearing [rad²] alike.

**Training** (eqs. 49-53): ``E = ½ tr(e²)`` with ``e = X_t − Ĉ_t``. After the adjustment the
theoretical covariance is ``X_t + ΔR`` (R enters X additively), so the error to minimise is
``e⁺ = e + ΔR`` and ``∂E/∂W = e⁺ ∂ΔR/∂W`` (eq. 52 writes ``−e``, i.e. ``e`` taken as ``Ĉ − X``).
Plain batch gradient descent ``W ← W − η ∂E/∂W`` (eq. 51, 53) over recorded samples; widths are
kept ≥ ``min_width``. Parameters save to / load from ``.npz`` (no pickles).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.geometry import FloatArray

__all__ = [
    "IFLSParams",
    "IFLSStack",
    "TrainResult",
    "ifls_gradients",
    "ifls_output",
    "load_ifls",
    "save_ifls",
    "train_ifls",
]

IFLS_FORMAT = "slamkit-ifls-1"
_ARRAYS = (
    "m_mu",
    "s_mu_up",
    "s_mu_lo",
    "m_nu",
    "s_nu_up",
    "s_nu_lo",
    "w_mu",
    "b_mu",
    "w_nu",
    "b_nu",
)


@dataclass(frozen=True)
class IFLSParams:
    """Parameters of one IT2-IFLS with ``K`` rules and ``n`` inputs (arrays ``(K, n)`` or
    ``(K,)``); ``beta`` mixes membership and non-membership (eq. 48), ``pi`` the hesitation."""

    m_mu: FloatArray
    s_mu_up: FloatArray
    s_mu_lo: FloatArray
    m_nu: FloatArray
    s_nu_up: FloatArray
    s_nu_lo: FloatArray
    w_mu: FloatArray
    b_mu: FloatArray
    w_nu: FloatArray
    b_nu: FloatArray
    beta: float = 0.5
    pi: float = 0.1

    @classmethod
    def grid(
        cls,
        centres: tuple[ArrayLike, ...] = ((-3.0, -1.0, 1.0), (-1.0, 0.0, 1.0)),
        width: float = 1.0,
        spread: float = 1.5,
        beta: float = 0.5,
        pi: float = 0.1,
    ) -> IFLSParams:
        """Rules on the grid of per-input centres; lower width ``width``, upper ``spread·width``;
        NMFs on the same centres and widths; consequents zero (``F = 0`` until trained)."""
        axes = [np.asarray(c, dtype=float) for c in centres]
        m = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], -1)  # (K, n)
        K, n = m.shape
        s_lo = np.full((K, n), float(width))
        s_up = spread * s_lo
        z = np.zeros((K, n))
        return cls(
            m,
            s_up,
            s_lo,
            m.copy(),
            s_lo.copy(),
            s_up.copy(),
            z,
            np.zeros(K),
            z.copy(),
            np.zeros(K),
            beta,
            pi,
        )

    @classmethod
    def covariance_matching(cls, gain: float = 1.0, **grid: object) -> IFLSParams:
        """The untrained system of Hf SLAM's default: the rules of :meth:`grid` with every
        consequent ``F_k^μ = F_k^ν = −gain · x₁`` (eqs. 43-44 with ``w = (−gain, 0)``, ``b = 0``),
        so that the output (eq. 48), a weighted mean of equal consequents, is ``−gain · x₁``
        whatever the memberships: ``ΔR = −gain · M`` (covariance matching). Training by eqs.
        49-53 converges toward ``gain = 1`` (the cost ``½ (e + F)²`` with ``e = x₁``)."""
        p = cls.grid(**grid)  # type: ignore[arg-type]
        w = np.zeros_like(p.w_mu)
        w[:, 0] = -float(gain)
        return replace(p, w_mu=w, w_nu=w.copy())

    @property
    def size(self) -> int:
        return sum(np.size(getattr(self, a)) for a in _ARRAYS)

    def to_vector(self) -> FloatArray:
        return np.concatenate([np.ravel(getattr(self, a)) for a in _ARRAYS])

    def from_vector(self, v: ArrayLike) -> IFLSParams:
        v = np.asarray(v, dtype=float)
        out: dict[str, FloatArray] = {}
        i = 0
        for a in _ARRAYS:
            shape = np.shape(getattr(self, a))
            k = int(np.prod(shape))
            out[a] = v[i : i + k].reshape(shape)
            i += k
        return replace(self, **out)  # type: ignore[arg-type]


def _g(x: FloatArray, m: FloatArray, s: FloatArray) -> FloatArray:
    return np.exp(-0.5 * ((x - m) / s) ** 2)


def _forward(p: IFLSParams, X: FloatArray) -> dict[str, FloatArray]:
    """All intermediate quantities for inputs ``X (B, n)``."""
    h = 1.0 - p.pi
    x = X[:, None, :]  # (B, 1, n)
    g_mu_up = _g(x, p.m_mu, p.s_mu_up)  # (B, K, n)
    g_mu_lo = _g(x, p.m_mu, p.s_mu_lo)
    g_nu_up = _g(x, p.m_nu, p.s_nu_up)
    g_nu_lo = _g(x, p.m_nu, p.s_nu_lo)
    mu_up, mu_lo = h * g_mu_up, h * g_mu_lo
    nu_up, nu_lo = h * (1.0 - g_nu_up), h * (1.0 - g_nu_lo)
    f = {  # eqs. 45-46: product t-norm over the inputs
        "fu_mu": mu_up.prod(-1),
        "fl_mu": mu_lo.prod(-1),
        "fu_nu": nu_up.prod(-1),
        "fl_nu": nu_lo.prod(-1),
    }
    F_mu = (p.w_mu[None] * X[:, None, :]).sum(-1) + p.b_mu  # eq. 43: (B, K)
    F_nu = (p.w_nu[None] * X[:, None, :]).sum(-1) + p.b_nu  # eq. 44
    a_mu = f["fl_mu"] + f["fu_mu"]
    a_nu = f["fl_nu"] + f["fu_nu"]
    A_mu = a_mu.sum(-1) + 1e-300
    A_nu = a_nu.sum(-1) + 1e-300
    Y_mu = (a_mu * F_mu).sum(-1) / A_mu
    Y_nu = (a_nu * F_nu).sum(-1) / A_nu
    out = (1.0 - p.beta) * Y_mu + p.beta * Y_nu  # eq. 48
    return dict(
        f,
        mu_up=mu_up,
        mu_lo=mu_lo,
        nu_up=nu_up,
        nu_lo=nu_lo,
        g_nu_up=g_nu_up,
        g_nu_lo=g_nu_lo,
        F_mu=F_mu,
        F_nu=F_nu,
        a_mu=a_mu,
        a_nu=a_nu,
        A_mu=A_mu,
        A_nu=A_nu,
        Y_mu=Y_mu,
        Y_nu=Y_nu,
        out=out,
    )


def ifls_output(p: IFLSParams, X: ArrayLike) -> FloatArray:
    """The output ``F`` (eq. 48) for inputs ``X (B, n)`` (or ``(n,)``)."""
    X = np.asarray(X, dtype=float)
    one = X.ndim == 1
    out = _forward(p, np.atleast_2d(X))["out"]
    return out[0] if one else out


class IFLSStack:
    """One IFLS per diagonal element of R, evaluated together: :meth:`output` maps the inputs
    ``X (m, n)`` (row ``i`` for system ``i``) to ``F (m,)`` (eq. 48), one numpy expression over
    the stacked rules when every system has the same rules' shape (the case for systems made by
    :meth:`IFLSParams.grid`, trained or not), else system by system."""

    def __init__(self, systems: list[IFLSParams]) -> None:
        if not systems:
            raise EstimatorError("IFLSStack needs at least one system")
        self.systems = list(systems)
        shapes = {np.shape(p.m_mu) for p in systems}
        self._stacked: dict[str, FloatArray] | None = None
        if len(shapes) == 1:
            st = {
                a: np.stack([np.asarray(getattr(p, a), dtype=float) for p in systems])
                for a in _ARRAYS
            }
            st["beta"] = np.array([p.beta for p in systems])
            st["h"] = np.array([1.0 - p.pi for p in systems])
            self._stacked = st

    def __len__(self) -> int:
        return len(self.systems)

    @property
    def stacked(self) -> tuple[FloatArray, ...]:
        """The stacked rules ``(m, K, n)`` / ``(m, K)`` in :data:`_ARRAYS` order, then ``β`` and
        ``h = 1 − π`` per system (what a compiled evaluation takes); systems of different
        shapes are stacked after padding with rules that never fire."""
        st = self._stacked
        if st is None:
            raise EstimatorError("IFLSStack: the systems have different numbers of rules")
        return (*(st[a] for a in _ARRAYS), st["beta"], st["h"])

    def output(self, X: ArrayLike) -> FloatArray:
        """``F_i(X_i)`` for every system ``i`` (eq. 48), ``X (m, n)``."""
        X = np.asarray(X, dtype=float)
        st = self._stacked
        if st is None:
            return np.array([float(ifls_output(p, X[i])) for i, p in enumerate(self.systems)])
        x = X[:, None, :]  # (m, 1, n)
        h = st["h"][:, None]
        g = np.exp(-0.5 * ((x - st["m_mu"]) / st["s_mu_up"]) ** 2).prod(-1)  # (m, K)
        a_mu = h ** x.shape[-1] * (
            g + np.exp(-0.5 * ((x - st["m_mu"]) / st["s_mu_lo"]) ** 2).prod(-1)
        )
        nu_up = (1.0 - np.exp(-0.5 * ((x - st["m_nu"]) / st["s_nu_up"]) ** 2)).prod(-1)
        nu_lo = (1.0 - np.exp(-0.5 * ((x - st["m_nu"]) / st["s_nu_lo"]) ** 2)).prod(-1)
        a_nu = h ** x.shape[-1] * (nu_up + nu_lo)
        F_mu = (st["w_mu"] * x).sum(-1) + st["b_mu"]  # eqs. 43-44: (m, K)
        F_nu = (st["w_nu"] * x).sum(-1) + st["b_nu"]
        Y_mu = (a_mu * F_mu).sum(-1) / (a_mu.sum(-1) + 1e-300)
        Y_nu = (a_nu * F_nu).sum(-1) / (a_nu.sum(-1) + 1e-300)
        return np.asarray((1.0 - st["beta"]) * Y_mu + st["beta"] * Y_nu)  # eq. 48


def _prod_except(v: FloatArray) -> FloatArray:
    """``Π_{j≠i} v_j`` along the last axis (no division, so zeros are fine)."""
    n = v.shape[-1]
    out = np.ones_like(v)
    for i in range(n):  # the inputs (2), not data
        for j in range(n):
            if j != i:
                out[..., i] *= v[..., j]
    return out


def ifls_gradients(p: IFLSParams, X: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Output ``F (B,)`` and its gradient ``∂F/∂W (B, size)`` in :meth:`IFLSParams.to_vector`
    order, by the chain rule through eqs. 48 → 43-46 → the membership functions."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    q = _forward(p, X)
    x = X[:, None, :]
    # ∂F/∂a_k (a = lower + upper firing) and the consequents' gradients.
    dY_da_mu = (1.0 - p.beta) * (q["F_mu"] - q["Y_mu"][:, None]) / q["A_mu"][:, None]
    dY_da_nu = p.beta * (q["F_nu"] - q["Y_nu"][:, None]) / q["A_nu"][:, None]
    c_mu = (1.0 - p.beta) * q["a_mu"] / q["A_mu"][:, None]  # ∂F/∂F_k^μ  (B, K)
    c_nu = p.beta * q["a_nu"] / q["A_nu"][:, None]
    grads: dict[str, FloatArray] = {
        "w_mu": c_mu[..., None] * x,
        "b_mu": c_mu,
        "w_nu": c_nu[..., None] * x,
        "b_nu": c_nu,
    }
    # Membership: ∂f/∂(m, σ) of each Gaussian factor times the product of the other inputs.
    for up, s_name in ((True, "s_mu_up"), (False, "s_mu_lo")):
        mf = q["mu_up"] if up else q["mu_lo"]
        s = getattr(p, s_name)
        others = _prod_except(mf)  # (B, K, n)
        base = dY_da_mu[..., None] * others * mf  # ∂F/∂ log-factor
        grads.setdefault("m_mu", np.zeros_like(base))
        grads["m_mu"] = grads["m_mu"] + base * (x - p.m_mu) / s**2
        grads[s_name] = base * (x - p.m_mu) ** 2 / s**3
    # Non-membership: ν = h (1 − g) → ∂ν/∂m = −h g (x − m)/σ², ∂ν/∂σ = −h g (x − m)²/σ³.
    h = 1.0 - p.pi
    for up, s_name in ((True, "s_nu_up"), (False, "s_nu_lo")):
        nf = q["nu_up"] if up else q["nu_lo"]
        g = q["g_nu_up"] if up else q["g_nu_lo"]
        s = getattr(p, s_name)
        others = _prod_except(nf)
        base = dY_da_nu[..., None] * others * (-h * g)
        grads.setdefault("m_nu", np.zeros_like(base))
        grads["m_nu"] = grads["m_nu"] + base * (x - p.m_nu) / s**2
        grads[s_name] = base * (x - p.m_nu) ** 2 / s**3
    B = len(X)
    J = np.concatenate([grads[a].reshape(B, -1) for a in _ARRAYS], 1)
    return q["out"], J


@dataclass(frozen=True)
class TrainResult:
    """Trained parameters and the cost ``E`` (eq. 49, mean over samples) per epoch."""

    params: IFLSParams
    cost: FloatArray


def train_ifls(
    p: IFLSParams,
    X: ArrayLike,
    e: ArrayLike,
    epochs: int = 500,
    eta: float = 0.05,
    min_width: float = 0.05,
    tol: float = 0.0,
) -> TrainResult:
    """Batch gradient descent (eqs. 51, 53) on ``E = mean ½ (e + F(x))²`` (eqs. 49-50, 52) over
    samples ``X (B, n)`` with recorded relative mismatches ``e (B,)``; stops early when ``E``
    falls below ``tol``."""
    X = np.asarray(X, dtype=float)
    e = np.asarray(e, dtype=float)
    if X.ndim != 2 or len(X) != len(e) or len(X) == 0:
        raise EstimatorError(f"train_ifls: need X (B, n) and e (B,), got {X.shape}, {e.shape}")
    w = p.to_vector()
    costs = []
    width_mask = np.zeros_like(w, dtype=bool)
    i = 0
    for a in _ARRAYS:
        k = int(np.size(getattr(p, a)))
        width_mask[i : i + k] = a.startswith("s_")
        i += k
    for _ in range(epochs):
        F, J = ifls_gradients(p, X)
        err = e + F  # e⁺ = e + ΔR (relative units)
        costs.append(0.5 * float(np.mean(err**2)))
        if costs[-1] < tol:
            break
        w = w - eta * (err[:, None] * J).mean(0)  # eq. 51
        w[width_mask] = np.maximum(w[width_mask], min_width)
        p = p.from_vector(w)
    return TrainResult(p, np.asarray(costs))


def save_ifls(params: list[IFLSParams], path: str | Path) -> Path:
    """Write one system per diagonal element of R to ``.npz`` (no pickles)."""
    path = Path(path)
    data: dict[str, np.ndarray] = {"format": np.array(IFLS_FORMAT), "count": np.array(len(params))}
    for i, p in enumerate(params):
        for f in fields(p):
            data[f"{i}.{f.name}"] = np.asarray(getattr(p, f.name))
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **data)  # type: ignore[arg-type]
    return path


def load_ifls(path: str | Path) -> list[IFLSParams]:
    """Read what :func:`save_ifls` wrote; errors name the file and the missing field."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as d:
            if str(d["format"]) != IFLS_FORMAT:
                raise EstimatorError(f"{path}: not an IFLS parameter file ({d['format']})")
            n = int(d["count"])
            out = []
            for i in range(n):
                kw = {f.name: d[f"{i}.{f.name}"] for f in fields(IFLSParams)}
                kw["beta"] = float(kw["beta"])
                kw["pi"] = float(kw["pi"])
                out.append(IFLSParams(**kw))
    except FileNotFoundError:
        raise EstimatorError(f"IFLS parameter file {path} not found") from None
    except KeyError as exc:
        raise EstimatorError(f"{path}: missing field {exc}") from None
    return out
