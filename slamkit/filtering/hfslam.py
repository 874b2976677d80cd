"""Hf SLAM (the Hf SLAM paper, §3 and Algorithm 1): UFastSLAM with measurement-noise adaptation by
interval type-2 intuitionistic fuzzy systems (:mod:`slamkit.filtering.ifls`) and cuckoo search
moving the particles toward high likelihood before weighting (:mod:`slamkit.filtering.cuckoo`).

One step (Algorithm 1):

1. UFastSLAM prediction and proposal (:mod:`slamkit.filtering.ufastslam`) with the current,
   adapted R; sample the poses (eq. 30).
2. **Cuckoo search** (``cso``, eqs. 54-55): the sampled poses are the nests; fitness
   ``exp(−½ Σ_j ν_jᵀ R⁻¹ ν_j)`` (eq. 54 over the step's observations of mapped landmarks, each
   particle with its own map); bounds (eq. 17) the box spanned by the sampled poses; stop after
   ``cso_iterations`` or when the best ``−2 log f`` is below ``cso_threshold``. With
   ``backend="numba"`` the bearing-range fitness is the compiled
   :func:`~slamkit.filtering._ukf_kernels.br_log_fitness` (tested equal to the numpy one).
3. Landmark update and initialisation at the (moved) poses (eqs. 31-36).
4. **Weight**: with ``cso`` the weight is ``w_{t−1} p(z | x)`` (eq. 56) with ``p(z | x)`` the
   landmark-marginalised likelihood ``Π_j N(ν_j; 0, S_j)`` of the landmark update (``S_j`` is eq.
   33's innovation covariance); eq. 56's cancellation of ``p(x | x_{t−1}) / q`` is the paper's. Without
   ``cso``, UFastSLAM's weight. Normalise (57), resample.
5. **Noise adaptation** (``ifls``, eqs. 38-41): over a moving window of the last ``ifls_window``
   landmark-update innovations ``r`` (weighted over particles), ``Ĉ = mean(r rᵀ)`` (eq. 38), the
   theoretical ``X`` = the particle-weighted innovation covariance ``S`` of the step (eq. 33),
   mismatch ``M = X − Ĉ`` (39), ``ΔM`` (40); one IFLS per diagonal element gives ``ΔR_ii``
   and ``R_ii ← max(R_ii + ΔR_ii, floor)`` (41) with ``floor = ifls_floor · R_ii(0)``.
   With ``ifls_bounds = (lo, hi)`` (a design addition, not in the Hf SLAM paper, which only keeps R
   positive) ``R_ii`` is then clipped to ``[lo · R_ii(0), hi · R_ii(0)]``: inside a χ²-gated
   filter with unknown association covariance matching has no restoring force (R runs away
   upward or downward, ``docs/methods/hfslam.md``), and the trained systems only saw R in the span
   they were trained on (``collect_ifls_samples``' scales, 0.25-4 × R(0)).

The IFLS parameters are trained offline (:func:`collect_ifls_samples`, :func:`train_hfslam_ifls`)
on a run that is not the evaluation run and read from a ``.npz`` (``ifls_params``; default the
file shipped in ``slamkit/filtering/data``, written by ``benchmarks/bench_unscented.py
--train-ifls``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering import _ukf_kernels as kern
from slamkit.filtering.cuckoo import CuckooConfig, cuckoo_search
from slamkit.filtering.ifls import IFLSParams, ifls_output, load_ifls, train_ifls
from slamkit.filtering.particle_filter import run_particle_filter
from slamkit.filtering.resampling import normalize_log_weights
from slamkit.filtering.ufastslam import UFastSLAMConfig, UFastSLAMRunner, make_runner, prepare
from slamkit.filtering.ufastslam_updates import (
    Backend,
    StepInnovations,
    UParticles,
    _inv_small,
    _logpdf,
    _wrap_residual,
    observe_landmarks,
    predict,
    proposal,
    sample_poses,
)
from slamkit.geometry import FloatArray, compose
from slamkit.models import BearingRangeSensor
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds

__all__ = [
    "DEFAULT_IFLS_FILE",
    "VICTORIA_SIM_IFLS_FILE",
    "HfSLAMConfig",
    "HfSLAMRunner",
    "HfSLAMTrace",
    "collect_ifls_samples",
    "run_hfslam",
    "run_hfslam_traced",
    "train_hfslam_ifls",
]

DEFAULT_IFLS_FILE = Path(__file__).parent / "data" / "ifls_sim_floor.npz"
#: Trained on a simulated Victoria Park (the real run's controls through a tree map from a
#: truth-free UFastSLAM run on its detections; ``benchmarks/bench_hfslam_victoria.py --part
#: train``); pass as ``ifls_params``.
VICTORIA_SIM_IFLS_FILE = Path(__file__).parent / "data" / "ifls_victoria_sim.npz"


@dataclass(frozen=True)
class HfSLAMConfig(UFastSLAMConfig):
    """Options of :func:`run_hfslam` (plus every UFastSLAM option).

    ifls, cso : bool
        Switch the noise adaptation and the cuckoo search (ablation).
    ifls_params : str, optional
        ``.npz`` of trained IFLS parameters (default :data:`DEFAULT_IFLS_FILE`).
    ifls_window : int
        Innovations in the moving window of eq. 38.
    ifls_min_rows : int
        Innovations needed before the first adaptation.
    ifls_floor : float
        R is kept ≥ ``ifls_floor`` times its initial value (positive).
    ifls_bounds : (float, float), optional
        ``(lo, hi)``: after each update (eq. 41) clip R's diagonal to ``[lo, hi]`` times its
        initial value (not in the Hf SLAM paper; ``(0.25, 4.0)`` is the span the IFLS is trained
        on). None: only the floor.
    cso_iterations, cso_pa, cso_c1, cso_levy_beta : cuckoo search options (eqs. 11-16).
    cso_threshold : float, optional
        Stop when the best nest's ``Σ νᵀ R⁻¹ ν`` falls below this.
    """

    ifls: bool = True
    cso: bool = True
    ifls_params: str | None = None
    ifls_window: int = 100
    ifls_min_rows: int = 20
    ifls_floor: float = 1e-3
    ifls_bounds: tuple[float, float] | None = None
    cso_iterations: int = 10
    cso_pa: float = 0.25
    cso_c1: float = 0.01
    cso_levy_beta: float = 1.5
    cso_threshold: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_bounds(self, {"ifls_window": "count", "ifls_min_rows": "count",
                            "ifls_floor": "positive", "cso_iterations": "count0",
                            "cso_pa": "fraction", "cso_c1": "positive",
                            "cso_levy_beta": "positive", "cso_threshold": "nonnegative"})  # fmt: skip
        b = self.ifls_bounds
        if b is None:
            return
        try:  # a sequence, or "lo,hi" from the command line (--set ifls_bounds=0.25,4)
            lo, hi = (float(v) for v in (b.split(",") if isinstance(b, str) else b))
        except (TypeError, ValueError):
            lo = hi = float("nan")
        if not 0.0 <= lo <= 1.0 <= hi:
            raise EstimatorError(
                f"Hf SLAM: ifls_bounds {b!r} must be (lo, hi) with 0 ≤ lo ≤ 1 ≤ hi (multiples "
                "of the initial R, which must lie inside)"
            )
        object.__setattr__(self, "ifls_bounds", (lo, hi))


@dataclass
class _Adaptation:
    """State of the noise adaptation: R's diagonal, the innovation window and the last M."""

    R: FloatArray  # (m, m) the adapted R
    R0: FloatArray
    window: deque[FloatArray] = field(default_factory=deque)
    M_prev: FloatArray | None = None
    history: list[list[float]] = field(default_factory=list)
    samples: list[tuple[FloatArray, FloatArray]] = field(default_factory=list)
    sample_steps: list[int] = field(default_factory=list)  # len(history) at each sample
    means: list[FloatArray] = field(default_factory=list)  # the step's mean signed innovation


@dataclass
class HfSLAMRunner(UFastSLAMRunner):
    """Online Hf SLAM (see the module docstring)."""

    NAME: ClassVar[str] = "Hf SLAM"

    systems: list[IFLSParams] = field(default_factory=list)
    adapt: _Adaptation | None = None
    cso_iterations_run: int = 0

    def _R_rows(self, R: FloatArray) -> FloatArray:
        cfg = self.config
        assert isinstance(cfg, HfSLAMConfig)
        if not cfg.ifls or self.adapt is None:
            return R
        return np.broadcast_to(self.adapt.R, R.shape)

    def prepare_R(self, R: FloatArray) -> FloatArray:
        """Start the adaptation from the first rows' R; the adapted R for every row."""
        if self.adapt is None and len(R):
            self.adapt = _Adaptation(np.diag(np.diag(R[0])).copy(), np.diag(np.diag(R[0])).copy())
        return self._R_rows(R)

    def after_step(self) -> None:
        self._record()

    def update(
        self, u: ArrayLike, Q_root: FloatArray, dt: float, cols: np.ndarray, z: FloatArray,
        R: FloatArray,
    ) -> UParticles:  # fmt: skip
        R = self.prepare_R(R)
        st = predict(self.particles, self.motion, u, Q_root, dt, self.us)
        if len(cols):
            st, _ = self.correct(st, cols, z, R)
        self._record()
        return st

    def correct(
        self, st: UParticles, cols: np.ndarray, z: FloatArray, R: FloatArray
    ) -> tuple[UParticles, StepInnovations]:
        """Algorithm 1 after the prediction: proposal, sampling, cuckoo search, landmark
        update, weight (eq. 56 with ``cso``), noise adaptation (eqs. 38-41)."""
        cfg = self.config
        assert isinstance(cfg, HfSLAMConfig)
        x, P, dlogw = proposal(st, cols, z, R, self.sensor, self.us, self.iterations_path,
                               cfg.proposal_noise, cfg.proposal_mode)  # fmt: skip
        normal = self.rng.standard_normal((len(x), 3))
        xs = sample_poses(x, P, normal, self.us)
        if cfg.cso:
            xs = self._cuckoo(st, xs, cols, z, R)
            st = replace(st, x=xs, P=np.zeros_like(P))
        else:
            st = replace(st, x=xs, P=np.zeros_like(P), log_w=st.log_w + dlogw)
        st, inn = observe_landmarks(st, cols, z, R, self.sensor, self.us,
                                    self.iterations_landmark)  # fmt: skip
        if cfg.cso:  # eq. 56 with the landmark-marginalised likelihood
            st = replace(st, log_w=st.log_w + _likelihood(inn, len(st.x)))
        if self.adapt is not None and inn.rows:
            self._adapt(st, inn)
        return st, inn

    def _record(self) -> None:
        if self.adapt is not None:
            self.adapt.history.append([float(v) for v in np.diag(self.adapt.R)])

    def _cuckoo(
        self, st: UParticles, xs: FloatArray, cols: np.ndarray, z: FloatArray, R: FloatArray
    ) -> FloatArray:
        """Cuckoo search over the sampled poses with the fitness of eq. 54."""
        cfg = self.config
        assert isinstance(cfg, HfSLAMConfig)
        seen = st.seen[:, cols]  # (N, J)
        if not seen.any():
            return xs
        mu = st.mu[:, cols]  # (N, J, 2)
        Rinv = _inv_small(R)  # (J, m, m)
        sensor = self.sensor
        log_f: Callable[[FloatArray], FloatArray]
        if isinstance(sensor, BearingRangeSensor):
            log_f = _br_log_fitness(mu, seen, Rinv, z, sensor.offset, cfg.backend)
        else:

            def log_f(poses: FloatArray) -> FloatArray:
                nu = sensor.residual(z[None], sensor.h(poses[:, None, :], mu))  # (N, J, m)
                q = np.einsum("nji,jik,njk->nj", nu, Rinv, nu)
                return -0.5 * np.where(seen, q, 0.0).sum(-1)

        thr = None if cfg.cso_threshold is None else -0.5 * cfg.cso_threshold
        cc = CuckooConfig(cfg.cso_iterations, cfg.cso_pa, cfg.cso_c1, cfg.cso_levy_beta, thr)
        res = cuckoo_search(log_f, xs, self.rng, cc, xs.min(0), xs.max(0))
        self.cso_iterations_run += res.iterations
        return res.nests

    def _adapt(self, st: UParticles, inn: StepInnovations) -> None:
        """Eqs. 38-41 on the step's innovations (weighted over the particles)."""
        cfg = self.config
        assert isinstance(cfg, HfSLAMConfig) and self.adapt is not None
        a = self.adapt
        w = np.exp(normalize_log_weights(st.log_w))  # (N,)
        X_rows, mean_rows = [], []
        for nu, S, had in zip(inn.nu, inn.S, inn.had, strict=True):
            wj = w[:, None] * had  # (N, J)
            wj = wj / np.maximum(wj.sum(0, keepdims=True), 1e-300)
            rr = np.einsum("nj,nji->ji", wj, nu**2)  # diag(r rᵀ) per row
            X_rows.append(np.einsum("nj,njii->ji", wj, S))
            mean_rows.append(np.einsum("nj,nji->ji", wj, nu)[had.any(0)])
            for row in rr[had.any(0)]:
                a.window.append(row)
        while len(a.window) > cfg.ifls_window:
            a.window.popleft()
        if len(a.window) < cfg.ifls_min_rows:
            return
        C_hat = np.mean(np.asarray(a.window), 0)  # eq. 38 (diagonal)
        X = np.concatenate(X_rows, 0).mean(0)  # theoretical innovation covariance (diagonal)
        M = X - C_hat  # eq. 39
        dM = np.zeros_like(M) if a.M_prev is None else M - a.M_prev  # eq. 40
        a.M_prev = M
        r = np.diag(a.R).copy()
        inputs = np.stack([M / r, dM / r], -1)  # (m, 2), relative (see ifls module)
        a.samples.append((inputs, M / r))
        a.sample_steps.append(len(a.history))
        a.means.append(np.concatenate(mean_rows, 0).mean(0))
        if not self.systems:
            return
        dR = np.array([r[i] * float(ifls_output(p, inputs[i])) for i, p in enumerate(self.systems)])
        r0 = np.diag(a.R0)
        r_new = np.maximum(r + dR, cfg.ifls_floor * r0)  # eq. 41, kept positive
        if cfg.ifls_bounds is not None:  # ours: stay in the span the systems were trained on
            r_new = np.clip(r_new, cfg.ifls_bounds[0] * r0, cfg.ifls_bounds[1] * r0)
        a.R = np.diag(r_new)


def _br_log_fitness(
    mu: FloatArray,
    seen: np.ndarray,
    Rinv: FloatArray,
    z: FloatArray,
    offset: FloatArray,
    backend: Backend,
) -> Callable[[FloatArray], FloatArray]:
    """Eq. 54's log-fitness ``−½ Σ_j ν_jᵀ R_j⁻¹ ν_j`` of nests ``(N, 3)`` (nest ``k`` against
    particle ``k``'s landmarks ``mu (N, J, 2)`` where ``seen``) for a bearing-range sensor, in
    explicit 2 × 2 algebra: the numpy expression, or for ``backend="numba"`` the compiled
    :func:`~._ukf_kernels.br_log_fitness` (tested equal)."""
    mx, my, w = mu[..., 0], mu[..., 1], seen.astype(float)
    i00, i01, i11 = Rinv[:, 0, 0], Rinv[:, 0, 1] + Rinv[:, 1, 0], Rinv[:, 1, 1]
    zr, zb = z[:, 0], z[:, 1]
    if backend == "numba":
        c = [np.ascontiguousarray(v, dtype=float) for v in (mx, my, w, i00, i01, i11, zr, zb)]
        off = np.ascontiguousarray(offset, dtype=float)
        use_offset = bool(off.any())

        def log_f_compiled(poses: FloatArray) -> FloatArray:
            p = np.ascontiguousarray(poses, dtype=float)
            return np.asarray(kern.br_log_fitness(p, *c, off, use_offset))

        return log_f_compiled
    off_or_none = offset if np.any(offset) else None

    def log_f(poses: FloatArray) -> FloatArray:
        sp = poses if off_or_none is None else compose(poses, off_or_none)
        dx, dy = mx - sp[:, None, 0], my - sp[:, None, 1]
        nr = zr - np.hypot(dx, dy)
        nb = _wrap_residual(zb - np.arctan2(dy, dx) + sp[:, None, 2])
        q = nr * nr * i00 + nr * nb * i01 + nb * nb * i11
        return -0.5 * (q * w).sum(-1)

    return log_f


def _likelihood(inn: StepInnovations, n: int) -> FloatArray:
    """``Σ_j log N(ν_j; 0, S_j)`` per particle over the landmark updates of a step."""
    out = np.zeros(n)
    for nu, S, had in zip(inn.nu, inn.S, inn.had, strict=True):
        out = out + np.where(had, _logpdf(nu, S, _inv_small(S)), 0.0).sum(-1)
    return out


def _systems(config: HfSLAMConfig, m: int) -> list[IFLSParams]:
    if not config.ifls:
        return []
    path = Path(config.ifls_params) if config.ifls_params else DEFAULT_IFLS_FILE
    if not path.exists():
        raise EstimatorError(
            f"Hf SLAM: IFLS parameter file {path} not found; train one with "
            "'python benchmarks/bench_unscented.py --train-ifls' or set ifls_params"
        )
    systems = load_ifls(path)
    if len(systems) != m:
        raise EstimatorError(f"{path}: {len(systems)} IFLS systems for an R with {m} diagonals")
    return systems


def _make_runner(
    log: Log, rng: np.random.Generator, config: HfSLAMConfig, systems: list[IFLSParams]
) -> tuple[HfSLAMRunner, FloatArray, FloatArray, FloatArray]:
    sensor, Qr, zall, R = prepare(log, config)
    base = make_runner(log, rng, config, sensor)
    runner = HfSLAMRunner(base.motion, base.sensor, config, rng, base.particles, base.index,
                          systems=systems)  # fmt: skip
    return runner, Qr, zall, R


@dataclass(frozen=True)
class HfSLAMTrace:
    """What the noise adaptation saw over a run (for diagnosis).

    R_diag : (T, m)
        R's diagonal after every step (``T`` = steps recorded, one per pose after the first).
    inputs : (A, m, 2)
        The IFLS inputs ``(M/R_ii, ΔM/R_ii)`` at each of the ``A`` adaptation steps (eqs. 39-40,
        relative as in :mod:`slamkit.filtering.ifls`), whether or not a system was applied.
    mismatch : (A, m)
        ``M/R_ii`` (the training target ``e`` of :func:`train_hfslam_ifls`).
    steps : (A,)
        Index into ``R_diag`` of the step at which each adaptation happened.
    mean_innovation : (A, m)
        The step's innovations' signed mean (weighted over the particles, averaged over its
        rows). Eq. 38's ``Ĉ`` is a second moment about zero, where a bias counts as spread; this
        separates the two.
    """

    R_diag: FloatArray
    inputs: FloatArray
    mismatch: FloatArray
    steps: np.ndarray
    mean_innovation: FloatArray


def run_hfslam_traced(
    log: Log,
    rng: np.random.Generator,
    config: HfSLAMConfig | None = None,
    *,
    monitor_only: bool = False,
) -> tuple[Estimate, HfSLAMTrace]:
    """:func:`run_hfslam` that also returns the adaptation's :class:`HfSLAMTrace`; with
    ``monitor_only`` the inputs of eqs. 38-40 are recorded but no IFLS is applied (R stays the
    Log's, as with ``ifls=False``)."""
    config = config or HfSLAMConfig()
    if monitor_only:
        config = replace(config, ifls=True)
    systems = [] if monitor_only else _systems(config, 2)
    runner, Qr, zall, R = _make_runner(log, rng, config, systems)
    est = run_particle_filter(log, runner, zall, R, Qr, "hfslam", dict(config.__dict__))
    params = dict(est.params)
    a = runner.adapt
    if a is not None:
        params["R_final"] = [float(v) for v in np.diag(a.R)]
        params["R_diag_history"] = a.history
    params["cso_iterations_run"] = runner.cso_iterations_run
    m = 2
    trace = HfSLAMTrace(
        R_diag=np.asarray(a.history if a is not None else [], dtype=float).reshape(-1, m),
        inputs=np.asarray([x for x, _ in a.samples] if a else [], dtype=float).reshape(-1, m, 2),
        mismatch=np.asarray([e for _, e in a.samples] if a else [], dtype=float).reshape(-1, m),
        steps=np.asarray(a.sample_steps if a else [], dtype=np.int64),
        mean_innovation=np.asarray(a.means if a else [], dtype=float).reshape(-1, m),
    )
    return replace(est, params=params), trace


def run_hfslam(log: Log, rng: np.random.Generator, config: HfSLAMConfig | None = None) -> Estimate:
    """Run Hf SLAM over a whole log; ``params`` carry ``R_diag_history`` (per step) and
    ``R_final``."""
    return run_hfslam_traced(log, rng, config)[0]


def collect_ifls_samples(
    log: Log, rng: np.random.Generator, config: HfSLAMConfig, scales: tuple[float, ...]
) -> tuple[FloatArray, FloatArray]:
    """Training data for the IFLS from a (training) log: UFastSLAM with R scaled by each of
    ``scales`` (no adaptation), recording the relative inputs ``(M/R, ΔM/R)`` and mismatches
    ``e = M/R`` per adaptation step and diagonal element. Returns ``X (B, m, 2)``, ``e (B, m)``."""
    Xs, es = [], []
    for s in scales:
        cfg = replace(config, ifls=True, cso=False, meas_cov_scale=config.meas_cov_scale * s)
        runner, Qr, zall, R = _make_runner(log, rng, cfg, systems=[])
        run_particle_filter(log, runner, zall, R, Qr, "hfslam-train", {})
        assert runner.adapt is not None
        for inputs, e in runner.adapt.samples:
            Xs.append(inputs)
            es.append(e)
    if not Xs:
        raise EstimatorError(f"IFLS training on '{log.name}': no landmark re-observations")
    return np.asarray(Xs), np.asarray(es)


def train_hfslam_ifls(
    logs: list[Log],
    rng: np.random.Generator,
    config: HfSLAMConfig | None = None,
    scales: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0),
    epochs: int = 500,
    eta: float = 0.05,
) -> tuple[list[IFLSParams], list[FloatArray]]:
    """Train one IFLS per diagonal of R on training logs (eqs. 49-53); returns the systems and
    their cost per epoch."""
    config = config or HfSLAMConfig()
    X_all, e_all = [], []
    for log in logs:
        X, e = collect_ifls_samples(log, rng, config, scales)
        X_all.append(X)
        e_all.append(e)
    X = np.concatenate(X_all)
    e = np.concatenate(e_all)
    out, costs = [], []
    for i in range(X.shape[1]):
        res = train_ifls(IFLSParams.grid(), X[:, i], e[:, i], epochs=epochs, eta=eta)
        out.append(res.params)
        costs.append(res.cost)
    return out, costs
