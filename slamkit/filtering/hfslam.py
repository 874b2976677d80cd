"""Hf SLAM (the Hf SLAM paper, §3 and Algorithm 1): UFastSLAM with measurement-noise adaptation by
interval type-2 intuitionistic fuzzy systems (:mod:`slamkit.filtering.ifls`) and cuckoo search
moving the particles toward high likelihood before weighting (:mod:`slamkit.filtering.cuckoo`).

One step (Algorithm 1):

1. UFastSLAM prediction and proposal (:mod:`slamkit.filtering.ufastslam`) with the current,
   adapted R; sample the poses (eq. 30).
2. **Cuckoo search** (``cso``, eqs. 54-55): the sampled poses are the nests; fitness
   ``exp(−½ Σ_j ν_jᵀ R⁻¹ ν_j)`` (eq. 54 over the step's observations of mapped landmarks, each
   particle with its own map); bounds (eq. 17) the box spanned by the sampled poses; stop after
   ``cso_iterations`` or when the best ``−2 log f`` is below ``cso_threshold``. Headings are
   moved in a chart around their circular mean (differences of headings wrapped), so nests on
   either side of ±π are not 2π apart. With ``backend="numba"`` the bearing-range search is the
   compiled :func:`~slamkit.filtering._hfslam_kernels.cuckoo_br` (tested equal to the numpy one).
3. Landmark update and initialisation at the (moved) poses (eqs. 31-36).
4. **Weight** (``cso_weight``). Without ``cso``, UFastSLAM's weight (eq. 37). With it:

   - ``"paper"``: eq. 56 as printed, ``w_{t−1} p(z | x')`` at the moved pose ``x'``, with
     ``p(z | x') = Π_j N(ν_j; 0, S_j)`` the landmark-marginalised likelihood of the landmark
     update (``S_j`` eq. 33's innovation covariance). Eq. 56 cancels ``p(x' | x_{t−1}) / q(x')``,
     which holds for the bootstrap proposal ``q = p(x | x_{t−1})`` but not for UFastSLAM's, whose
     ``q`` already contains ``z``: the observation is counted twice.
   - ``"corrected"``: ``w_{t−1} p(z | x') p(x' | x_{t−1}) / q(x')`` with ``p(x' | x_{t−1}) =
     N(x̄⁻, P⁻)`` the particle's predicted pose (eq. 25) and ``q(x') = N(x̂⁺, P⁺)`` its UKF proposal
     (eqs. 27-29), both evaluated at the moved pose (:func:`~slamkit.filtering.hfslam_weights.log_prior_over_proposal`). The
     density of a nest after the search is not computable: greedy acceptance (a move is kept
     only where it raises the fitness) and the moves toward the best nest and between random
     pairs of nests make each nest's end point depend on every other nest and on ``z``, and
     its density a sum over the 2^(2 × iterations) accept/reject branches. The approximation
     used is the density of the Gaussian the particle was drawn from, at the point where it
     ended: exact for a nest the search did not move, close for the many moves of a few
     percent of the population's spread (``c₁ = 0.01``), and, for a linear-Gaussian model, it
     makes the weight the marginal likelihood ``N(ν⁻; 0, L)`` of eq. 37 wherever the nest moved,
     so the search moves particles without also rewarding the move. ``P⁻`` is singular right
     after a sampled pose (a 2-D control noise moves a 3-D pose on a surface): both densities
     are taken on ``P⁻``'s range, which contains ``P⁺``'s.

   The default is ``"corrected"``: measured on sim-floor (10 seeds, 30 particles) the two give
   the same ATE RMSE and the corrected one a lower ANEES (92 against 128).

   Normalise (57), resample.
5. **Noise adaptation** (``ifls``, eqs. 38-41), on the landmark-update innovations of the step
   (:func:`~slamkit.filtering.hfslam_adaptation.innovation_rows`). Each row some particle had mapped gives, weighted over those
   particles by their weights, the second moment ``ν²`` and ``a = (diag S − R) / R`` (the part
   of eq. 33's innovation covariance that is not R, in units of R); rows of landmarks no
   particle had mapped carry no innovation and are left out (counting them as zero rows biased
   the theoretical covariance low and pushed R up). Over a moving window of the last
   ``ifls_window`` rows, each weighted by ``ω = (κ / (a + κ))²`` (rows whose spread is mostly R
   say most about R): ``Ĉ`` the weighted mean second moment (eq. 38) and ``X = R (ā + κ)``
   (eq. 39's theoretical covariance of the same rows, at the R the next step uses; ``S``'s
   other part is taken proportional to R, the landmarks' covariances being made from R),
   ``M = X − Ĉ``, ``ΔM`` (eq. 40); one IFLS per diagonal element, on the relative inputs
   ``(M/X, ΔM/X)``, gives ``F`` and ``R_ii ← max(R_ii (1 + F_i), floor)`` (41) with
   ``floor = ifls_floor · R_ii(0)``.

   **Differenced innovations** (``ifls_innovations="differenced"``, ours, the default): a row is
   the difference of a particle's innovation of a landmark and its previous one of the same
   landmark at most ``ifls_pair_gap`` seconds before (``κ = 2``: the difference holds R twice;
   ``S`` is the sum of the two, a consistent filter's innovations being white). In a particle
   filter ``S`` holds no pose uncertainty: each particle's pose error is a bias common to its
   innovations of consecutive steps, which eq. 38 as printed (``"plain"``, ``κ = 1``) counts as
   sensor noise; the difference cancels it.

   **Gate** (``ifls_gate``, ours): a particle's row enters only where its normalised innovation
   ``νᵀ S⁻¹ ν`` is inside the χ²_m quantile ``ifls_gate``, and ``Ĉ`` is divided by the
   truncated-Gaussian factor ``c = P(χ²_{m+2} ≤ g) / P(χ²_m ≤ g)`` (``E[ν νᵀ | νᵀS⁻¹ν ≤ g] =
   c S``), so a consistent filter still gives ``E[M] = 0``. Covariance matching blames R for
   every innovation larger than S predicts; a loop closure, where a particle's old map meets its
   drifted pose, gives innovations tens of σ out that say nothing about the sensor and drove R
   up 50-2000 × (sim-large). With the gate those rows are left out, while an R too small still
   shows (its rows' spread inside the gate is still above S) and one too large too.
   ``ifls_bounds = (lo, hi)`` (ours) clips R's diagonal to ``[lo · R_ii(0), hi · R_ii(0)]``.

**The IFLS parameters** (``ifls_params``): default (None) the untrained covariance-matching
systems :meth:`~slamkit.filtering.ifls.IFLSParams.covariance_matching` (every rule's consequent
``F = −M/X``, so ``R ← R Ĉ / X``: the R at which the window's theoretical covariance equals its
sample one, Mehra's covariance matching), which is what training by eqs. 49-53 converges to
(``e⁺ = e + F`` is minimised by ``F = −e``). Measured over 10 seeds each of sim-floor,
sim-large and sim-webmap from R × 0.25 and × 4 (30 particles): final R 0.72-1.28 × the true
one. The Hf SLAM paper trains its systems offline; a trained file (``.npz``, written by
:func:`~slamkit.filtering.ifls.save_ifls` from :func:`train_hfslam_ifls` on runs from the
environment the filter will run in, not the evaluation run) is read through ``ifls_params``.

**Algorithm 1's "Add new particles to X_t"** is the last line of the resampling, as in the
FastSLAM pseudo-code it follows (Thrun, Burgard & Fox 2005, Table 13.1: ``Y_t = ∅``; draw ``M``
times ``k ∝ w^[k]``; add particle ``k`` to ``Y_t``): Algorithm 1 starts from ``X_t = φ``, the
resampling draws the particles and the new set is made of the copies drawn. It injects no
particles from elsewhere: the paper gives no distribution, number or weight for any, and its
only source of new positions is the cuckoo search's abandonment step (eq. 16), which is step 2.

References
----------
The Hf SLAM paper ("A Novel Approach for the Navigation Issues using Soft Computing"), §3.
R. K. Mehra, "On the identification of variances and adaptive Kalman filtering", IEEE TAC 15(2),
1970 (covariance matching).
S. Thrun, W. Burgard, D. Fox, "Probabilistic Robotics", MIT Press, 2005, Table 13.1.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit.errors import EstimatorError
from slamkit.filtering.common import noise_overrides
from slamkit.filtering.cuckoo import (
    CuckooConfig,
    cuckoo_draws_from,
    cuckoo_search,
    mantegna_sigma,
    raw_cuckoo_draws,
)
from slamkit.filtering.hfslam_adaptation import NoiseAdaptation
from slamkit.filtering.hfslam_weights import (
    br_log_fitness_numpy,
    log_prior_over_proposal,
    step_likelihood,
)
from slamkit.filtering.ifls import IFLSParams, IFLSStack, load_ifls, train_ifls
from slamkit.filtering.particle_filter import run_particle_filter
from slamkit.filtering.resampling import normalize_log_weights
from slamkit.filtering.ufastslam import UFastSLAMConfig, UFastSLAMRunner, make_runner, prepare
from slamkit.filtering.ufastslam_updates import (
    StepInnovations,
    UParticles,
    _inv_small,
    observe_landmarks,
    predict,
    proposal,
    sample_poses,
)
from slamkit.geometry import FloatArray, circular_mean, wrap
from slamkit.models import BearingRangeSensor
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds

__all__ = [
    "CSO_WEIGHTS",
    "IFLS_INNOVATIONS",
    "CSOWeight",
    "HfSLAMConfig",
    "HfSLAMRunner",
    "HfSLAMTrace",
    "IFLSInnovations",
    "collect_ifls_samples",
    "run_hfslam",
    "run_hfslam_traced",
    "train_hfslam_ifls",
]

CSOWeight = Literal["paper", "corrected"]
CSO_WEIGHTS: tuple[str, ...] = ("paper", "corrected")
IFLSInnovations = Literal["differenced", "plain"]
IFLS_INNOVATIONS: tuple[str, ...] = ("differenced", "plain")


@dataclass(frozen=True)
class HfSLAMConfig(UFastSLAMConfig):
    """Options of :func:`run_hfslam` (plus every UFastSLAM option).

    ifls, cso : bool
        Switch the noise adaptation and the cuckoo search (ablation).
    ifls_params : str, optional
        ``.npz`` of trained IFLS parameters (:func:`train_hfslam_ifls`, written by
        :func:`~slamkit.filtering.ifls.save_ifls`); None: the untrained covariance-matching
        systems (module docstring).
    ifls_window : int
        Innovation rows in the moving window of eq. 38.
    ifls_min_rows : int
        Rows needed before the first adaptation.
    ifls_innovations : {"differenced", "plain"}
        What eq. 38 averages: the difference of consecutive innovations of the same landmark by
        the same particle (default; its white part, module docstring), or the innovations
        themselves (eq. 38 as printed).
    ifls_pair_gap : float
        ``"differenced"``: two observations of a landmark pair when at most this many seconds
        apart.
    ifls_gate : float, optional
        χ²_m probability of the gate on a particle's normalised innovation for its row to enter
        the window (module docstring); None: every row enters and ``Ĉ`` is not rescaled.
    ifls_floor : float
        R is kept ≥ ``ifls_floor`` times its initial value (positive).
    ifls_bounds : (float, float), optional
        ``(lo, hi)``: after each update (eq. 41) clip R's diagonal to ``[lo, hi]`` times its
        initial value (not in the Hf SLAM paper). None: only the floor.
    cso_weight : {"paper", "corrected"}
        The weight after the cuckoo search: eq. 56 as printed, or the importance weight of the
        moved particle (default; module docstring). Measured on sim-floor over 10 seeds (30
        particles): the same ATE RMSE (0.0200 m both), ANEES 92 against 128 (lower on 7 of 10
        seeds; both filters are overconfident there).
    cso_iterations, cso_pa, cso_c1, cso_levy_beta : cuckoo search options (eqs. 11-16).
    cso_threshold : float, optional
        Stop when the best nest's ``Σ νᵀ R⁻¹ ν`` falls below this.
    """

    ifls: bool = True
    cso: bool = True
    ifls_params: str | None = None
    ifls_window: int = 200
    ifls_min_rows: int = 20
    ifls_innovations: IFLSInnovations = "differenced"
    ifls_pair_gap: float = 1.0
    ifls_gate: float | None = 0.999
    ifls_floor: float = 1e-3
    ifls_bounds: tuple[float, float] | None = None
    cso_weight: CSOWeight = "corrected"
    cso_iterations: int = 10
    cso_pa: float = 0.25
    cso_c1: float = 0.01
    cso_levy_beta: float = 1.5
    cso_threshold: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_bounds(
            self,
            {
                "ifls_window": "count",
                "ifls_min_rows": "count",
                "ifls_gate": "probability",
                "ifls_floor": "positive",
                "ifls_pair_gap": "positive",
                "cso_iterations": "count0",
                "cso_pa": "fraction",
                "cso_c1": "positive",
                "cso_levy_beta": "positive",
                "cso_threshold": "nonnegative",
            },
        )
        if self.ifls_innovations not in IFLS_INNOVATIONS:
            raise EstimatorError(
                f"Hf SLAM: unknown ifls_innovations {self.ifls_innovations!r}; known: "
                f"{', '.join(IFLS_INNOVATIONS)}"
            )
        if self.cso_weight not in CSO_WEIGHTS:
            raise EstimatorError(
                f"Hf SLAM: unknown cso_weight {self.cso_weight!r}; known: {', '.join(CSO_WEIGHTS)}"
            )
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
class HfSLAMRunner(UFastSLAMRunner):
    """Online Hf SLAM (see the module docstring)."""

    NAME: ClassVar[str] = "Hf SLAM"

    systems: IFLSStack | None = None
    adapt: NoiseAdaptation | None = None
    cso_iterations_run: int = 0
    #: the Log's pose times (the pairing of ``"differenced"`` innovations)
    times: FloatArray | None = None
    #: with ML association: the step's innovations, adapted on once the rows' ids are known
    pending: StepInnovations | None = None

    def _R_rows(self, R: FloatArray) -> FloatArray:
        cfg = self.config
        assert isinstance(cfg, HfSLAMConfig)
        if not cfg.ifls or self.adapt is None:
            return R
        return np.broadcast_to(np.diag(self.adapt.r), R.shape)

    def prepare_R(self, R: FloatArray) -> FloatArray:
        """Start the adaptation from the first rows' R; the adapted R for every row."""
        cfg = self.config
        assert isinstance(cfg, HfSLAMConfig)
        if self.adapt is None and len(R) and cfg.ifls:
            N, L = self.particles.seen.shape
            compiled = self.us.backend == "numba"
            self.adapt = NoiseAdaptation.start(np.diag(R[0]).copy(), cfg, N, L, compiled)
        return self._R_rows(R)

    def after_step(self) -> None:
        self._record()

    def finish(self, resample_now: bool = True) -> UParticles:
        out = super().finish(resample_now)
        a = self.adapt
        if a is not None and a.pairs is not None and self.last_resample is not None:
            a.pairs.take(self.last_resample)
        return out

    def associated(self, st: UParticles, rows: np.ndarray) -> None:
        """After an ML step: adapt on the step's innovations, each row's landmark being the id
        the particle gave it (``rows (N, M)``) in the slot that holds it now."""
        inn, self.pending = self.pending, None
        if inn is None or self.adapt is None:
            return
        assert st.ids is not None
        ident = np.where(rows >= 0, rows, -2)
        slot = np.argmax(st.ids[:, None, :] == ident[:, :, None], axis=-1)  # (N, M)
        self._adapt(np.exp(normalize_log_weights(st.log_w)), inn, slot, ident)

    def update(
        self,
        u: ArrayLike,
        Q_root: FloatArray,
        dt: float,
        cols: np.ndarray,
        z: FloatArray,
        R: FloatArray,
    ) -> UParticles:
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
        update, weight (``cso_weight``), noise adaptation (eqs. 38-41)."""
        cfg = self.config
        assert isinstance(cfg, HfSLAMConfig)
        prior = st
        x, P, dlogw = proposal(
            st,
            cols,
            z,
            R,
            self.sensor,
            self.us,
            self.iterations_path,
            cfg.proposal_noise,
            cfg.proposal_mode,
        )
        normal = self.rng.standard_normal((len(x), 3))
        xs = sample_poses(x, P, normal, self.us)
        if cfg.cso:
            xs = self._cuckoo(st, xs, cols, z, R)
            st = replace(st, x=xs, P=np.zeros_like(P))
        else:
            st = replace(st, x=xs, P=np.zeros_like(P), log_w=st.log_w + dlogw)
        st, inn = observe_landmarks(st, cols, z, R, self.sensor, self.us, self.iterations_landmark)
        if cfg.cso:
            inc = step_likelihood(inn, len(st.x), self.us.backend)  # eq. 56: p(z | x')
            if cfg.cso_weight == "corrected":  # × p(x' | x_{t−1}) / q(x')
                ratio = log_prior_over_proposal
                if self.us.backend == "numba":
                    from slamkit.filtering import _hfslam_kernels as hk

                    ratio = hk.log_prior_over_proposal
                c = np.ascontiguousarray
                inc = inc + ratio(c(xs), c(prior.x), c(prior.P), c(x), c(P))
            st = replace(st, log_w=st.log_w + inc)
        if self.adapt is not None and inn.rows:
            if self.unknown:  # the rows' landmarks are known once the association is done
                self.pending = inn
            else:
                N = len(st.x)
                slot = np.broadcast_to(cols, (N, len(cols)))
                self._adapt(np.exp(normalize_log_weights(st.log_w)), inn, slot, slot)
        return st, inn

    def _record(self) -> None:
        if self.adapt is not None:
            self.adapt.history.append(self.adapt.r.copy())

    def _cuckoo(
        self, st: UParticles, xs: FloatArray, cols: np.ndarray, z: FloatArray, R: FloatArray
    ) -> FloatArray:
        """Cuckoo search over the sampled poses with the fitness of eq. 54, in a chart where
        the headings are unwrapped around their circular mean (bearing-range with the numba
        backend: :func:`~slamkit.filtering._hfslam_kernels.cuckoo_step_br`)."""
        cfg = self.config
        assert isinstance(cfg, HfSLAMConfig)
        thr = None if cfg.cso_threshold is None else -0.5 * cfg.cso_threshold
        cc = CuckooConfig(cfg.cso_iterations, cfg.cso_pa, cfg.cso_c1, cfg.cso_levy_beta, thr)
        N = len(xs)
        sensor = self.sensor
        if isinstance(sensor, BearingRangeSensor) and self.us.backend == "numba":
            from slamkit.filtering import _hfslam_kernels as hk

            if not st.seen[:, cols].any():
                return xs
            g, u = raw_cuckoo_draws(self.rng, cc.iterations, N, 3)
            off = np.ascontiguousarray(sensor.offset, dtype=float)
            nests, done = hk.cuckoo_step_br(
                np.ascontiguousarray(xs),
                st.mu,
                st.seen,
                np.ascontiguousarray(cols, np.int64),
                np.ascontiguousarray(z, dtype=float),
                np.ascontiguousarray(R, dtype=float),
                g,
                u,
                float(cc.pa),
                mantegna_sigma(cc.levy_beta),
                1.0 / cc.levy_beta,
                float(cc.c1),
                -np.inf if thr is None else float(thr),
                thr is not None,
                off,
                bool(off.any()),
            )
            self.cso_iterations_run += done
            return np.asarray(nests)
        seen = st.seen[:, cols]  # (N, J)
        if not seen.any():
            return xs
        nests = xs.copy()
        ref = float(circular_mean(xs[:, 2]))
        nests[:, 2] = ref + wrap(xs[:, 2] - ref)
        lo, hi = nests.min(0), nests.max(0)
        draws = cuckoo_draws_from(*raw_cuckoo_draws(self.rng, cc.iterations, N, 3), cc)
        mu = st.mu[:, cols]  # (N, J, 2)
        Rinv = _inv_small(R)  # (J, m, m)
        log_f: Callable[[FloatArray], FloatArray]
        if isinstance(sensor, BearingRangeSensor):
            log_f = br_log_fitness_numpy(mu, seen, Rinv, z, sensor.offset)
        else:

            def log_f(poses: FloatArray) -> FloatArray:
                nu = sensor.residual(z[None], sensor.h(poses[:, None, :], mu))  # (N, J, m)
                q = np.einsum("nji,jik,njk->nj", nu, Rinv, nu)
                return -0.5 * np.where(seen, q, 0.0).sum(-1)

        res = cuckoo_search(log_f, nests, self.rng, cc, lo, hi, draws)
        self.cso_iterations_run += res.iterations
        out = res.nests
        out[:, 2] = wrap(out[:, 2])
        return out

    def _adapt(
        self, w: FloatArray, inn: StepInnovations, slot: np.ndarray, ident: np.ndarray
    ) -> None:
        """Eqs. 38-41 on the step's innovations (:meth:`NoiseAdaptation.rows`; ``w`` the particles'
        weights after the step, ``slot, ident (N, J)`` each row's landmark per particle)."""
        cfg = self.config
        assert isinstance(cfg, HfSLAMConfig) and self.adapt is not None
        a = self.adapt
        t = float(self.times[self.k]) if self.times is not None else float(self.k)
        for b, nu, S, had in zip(inn.rows, inn.nu, inn.S, inn.had, strict=True):
            rr, A = a.rows(nu, S, had, w, slot[:, b], ident[:, b], t, cfg.ifls_pair_gap)
            a.push(rr, A)
        if a.size < cfg.ifls_min_rows:
            return
        C_hat, X = a.moments_now()
        M = X - C_hat  # eq. 39
        dM = np.zeros_like(M) if a.M_prev is None else M - a.M_prev  # eq. 40
        a.M_prev = M
        inputs = np.stack([M / X, dM / X], -1)  # (m, 2), relative (see the ifls module)
        a.samples.append((inputs, M / X))
        a.sample_steps.append(len(a.history))
        a.moments.append(np.stack([C_hat, X]))
        if self.systems is None:
            return
        r = a.r
        if a.compiled:
            from slamkit.filtering import _hfslam_kernels as hk

            F = hk.ifls_output_stacked(inputs, *self.systems.stacked)
        else:
            F = self.systems.output(inputs)
        r_new = np.maximum(r + r * F, cfg.ifls_floor * a.r0)  # eq. 41
        if cfg.ifls_bounds is not None:  # ours: a band around the start
            r_new = np.clip(r_new, cfg.ifls_bounds[0] * a.r0, cfg.ifls_bounds[1] * a.r0)
        a.r = r_new


def _systems(config: HfSLAMConfig, m: int) -> IFLSStack | None:
    """The IFLS of each diagonal of R: the file's, or the untrained covariance-matching ones."""
    if not config.ifls:
        return None
    if not config.ifls_params:
        return IFLSStack([IFLSParams.covariance_matching() for _ in range(m)])
    path = Path(config.ifls_params)
    if not path.exists():
        raise EstimatorError(
            f"Hf SLAM: IFLS parameter file {path} not found; write one with "
            "slamkit.filtering.ifls.save_ifls(train_hfslam_ifls(...)[0], path) or leave "
            "ifls_params unset (the untrained covariance-matching systems)"
        )
    systems = load_ifls(path)
    if len(systems) != m:
        raise EstimatorError(f"{path}: {len(systems)} IFLS systems for an R with {m} diagonals")
    return IFLSStack(systems)


def _make_runner(
    log: Log, rng: np.random.Generator, config: HfSLAMConfig, systems: IFLSStack | None
) -> tuple[HfSLAMRunner, FloatArray, FloatArray, FloatArray]:
    sensor, Qr, zall, R = prepare(log, config)
    base = make_runner(log, rng, config, sensor)
    runner = HfSLAMRunner(
        base.motion,
        base.sensor,
        config,
        rng,
        base.particles,
        base.index,
        systems=systems,
        times=np.asarray(log.times, dtype=float),
    )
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
    moments : (A, 2, m)
        ``Ĉ`` (eq. 38, rescaled by the gate) and ``X`` (eq. 39) at each adaptation step.
    """

    R_diag: FloatArray
    inputs: FloatArray
    mismatch: FloatArray
    steps: np.ndarray
    moments: FloatArray


def _log_R_diag(log: Log, m: int) -> FloatArray:
    """The diagonal of the Log's own R (its first row's; before the method's overrides)."""
    _, R = noise_overrides(log, None, None, None)
    if not len(R):
        return np.ones(m)
    return np.diag(R[0])[:m].copy()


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
    sensor, _, _, _ = prepare(log, config)
    m = sensor.dim
    systems = None if monitor_only else _systems(config, m)
    runner, Qr, zall, R = _make_runner(log, rng, config, systems)
    est = run_particle_filter(log, runner, zall, R, Qr, "hfslam", dict(config.__dict__))
    params = dict(est.params)
    a = runner.adapt
    if a is not None:
        r_log = _log_R_diag(log, m)
        scale = a.r / r_log
        params["R_final"] = [float(v) for v in a.r]
        params["R_diag_history"] = np.asarray(a.history).tolist()
        metrics = {"r_scale_final_range": float(scale[0])}
        if m > 1:
            metrics["r_scale_final_bearing"] = float(scale[1])
        params["metrics"] = {**params.get("metrics", {}), **metrics}
    params["cso_iterations_run"] = runner.cso_iterations_run
    trace = HfSLAMTrace(
        R_diag=np.asarray(a.history if a is not None else [], dtype=float).reshape(-1, m),
        inputs=np.asarray([x for x, _ in a.samples] if a else [], dtype=float).reshape(-1, m, 2),
        mismatch=np.asarray([e for _, e in a.samples] if a else [], dtype=float).reshape(-1, m),
        steps=np.asarray(a.sample_steps if a else [], dtype=np.int64),
        moments=np.asarray(a.moments if a else [], dtype=float).reshape(-1, 2, m),
    )
    return replace(est, params=params), trace


def run_hfslam(log: Log, rng: np.random.Generator, config: HfSLAMConfig | None = None) -> Estimate:
    """Run Hf SLAM over a whole log; ``params`` carry ``R_diag_history`` (per step), ``R_final``
    and, in ``params["metrics"]``, ``r_scale_final_range`` and ``r_scale_final_bearing`` (the
    final R over the Log's own R)."""
    return run_hfslam_traced(log, rng, config)[0]


def collect_ifls_samples(
    log: Log, rng: np.random.Generator, config: HfSLAMConfig, scales: tuple[float, ...]
) -> tuple[FloatArray, FloatArray]:
    """Training data for the IFLS from a (training) log: Hf SLAM with R scaled by each of
    ``scales`` and no adaptation (cuckoo search as ``config`` has it), recording the relative
    inputs ``(M/R, ΔM/R)`` and mismatches ``e = M/R`` per adaptation step and diagonal element.
    Returns ``X (B, m, 2)``, ``e (B, m)``."""
    Xs, es = [], []
    for s in scales:
        cfg = replace(config, ifls=True, meas_cov_scale=config.meas_cov_scale * s)
        runner, Qr, zall, R = _make_runner(log, rng, cfg, systems=None)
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
    """Train one IFLS per diagonal of R on training logs (eqs. 49-53), from the untrained grid
    (:meth:`~slamkit.filtering.ifls.IFLSParams.grid`); returns the systems and their cost per
    epoch. The logs must come from the environment the filter will run in, and not be the run
    it is evaluated on."""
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
