"""EKF-SLAM with bearing-range or range-only measurements (Herranz et al. 2016, Alg. 1).

The state is ``(x, y, θ, [b], m₁x, m₁y, …)``: the pose, optionally a global range bias ``b``
(``range_bias="global"`` estimates it instead of assuming 0), and the landmarks in the order they
entered. A range is modelled as ``r = a ‖m − s‖ + b + ε`` with a known scale ``a``
(``range_scale``, 1 by default; the CMU Plaza ranges' excess, ~2.8 m at their typical range, is
in fact ~7 % of the distance, see :mod:`slamkit.filtering.beacon_pf`). The filter
core is pure functions that take and return ``(x, P)`` (:func:`ekf_predict`, :func:`ekf_update`,
:func:`augment_inverse`, :func:`augment_anchored`); :class:`EKFSlam` is the thin stateful
wrapper exposing :meth:`step`; :func:`run_ekf` runs a whole :class:`~slamkit.types.Log`.

Landmark initialisation:

- **bearing-range**: the inverse observation model ``m = g(x, z)`` with
  ``P_mm = G_x P_xx G_xᵀ + G_z R G_zᵀ`` and ``P_m· = G_x P_x·`` (the standard augmentation).
- **range-only** (Alg. 1 lines 6-13): the beacon start-up every filter shares
  (:func:`~slamkit.filtering.beacon_start.beacon_start_step`): a 2D particle filter per new beacon,
  ring-initialised from the first range round the predicted sensor position and updated with each
  later range from the current predicted pose, with the growth of ``P_pp`` since it started as
  extra range noise. Once it has converged (one cluster, Mardia's test) ``beacon_confirm`` times
  and its Gauss-Newton fit excludes the mirror image, the beacon enters the state. The
  cross-covariance: the particle filter treated the poses as known, so its estimate's covariance
  ``Σ_pf`` is the uncertainty of the beacon *relative to the robot*. The beacon is entered
  anchored to the current position, ``m = p + d`` with ``d = m̂_pf − p̂`` independent of the
  state and ``Cov d = Σ_pf``: ``P_mm = P_pp + Σ_pf``, ``P_m· = P_p·``. This carries the pose
  uncertainty into the beacon and correlates them as an inverse-model augmentation would; none
  of the ranges the particle filter used is applied to the EKF again. A beacon whose filter
  never converges stays out.

Unknown data association (``association="nn"`` or ``"jcbb"``, bearing-range data): each scan is
associated as a whole against the landmarks in the state (:mod:`slamkit.association`). The
individual compatibility of measurement i with landmark j uses the EKF's own prediction
covariance ``C_j = H_j P H_jᵀ`` (pose, landmark and their cross terms); nearest neighbour pairs by
it, JCBB (Neira & Tardós 2001) tests the joint innovation with the full ``H P Hᵀ`` over the
candidate landmarks, which sees that every prediction shares the pose error. Paired measurements
update the state in order; one outside the new-landmark gate of every landmark enters a new
landmark by the inverse model (above); one in between is rejected. Montemerlo's counter
(2003 §4.3.4) prunes spurious landmarks: +1 when seen, −1 when predicted inside the sensor's range
and field of view but not seen, removed (its rows and columns marginalised out of ``x``, ``P``)
below zero.

Q is the control noise covariance, R the measurement noise covariance (project convention).

References
----------
F. Herranz, A. Llamazares, E. Molinos, M. Ocaña, M. A. Sotelo, "WiFi SLAM algorithms: an
experimental comparison", Robotica 34(4), 2016, Alg. 1 and eqs. 3-14.
H. Durrant-Whyte, T. Bailey, "Simultaneous localization and mapping: part I", IEEE RAM 2006.
J. Neira, J. D. Tardós, "Data association in stochastic mapping using the joint compatibility
test", IEEE T-RA 17(6), 2001.
M. Montemerlo, "FastSLAM: a factored solution to the SLAM problem with unknown data
association", PhD thesis, CMU 2003, §4.3.4 (feature elimination).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from slamkit import association as da
from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import BEACON_INIT_BOUNDS, BEACON_START_BYTES, BeaconInitOptions
from slamkit.filtering.beacon_start import BeaconStart, beacon_start_step
from slamkit.filtering.common import (
    FILTER_ASSOCIATION_BOUNDS,
    NOISE_OVERRIDE_BOUNDS,
    ControlNoiseUnit,
    FilterAssociationOptions,
    filter_noise,
    symmetrize,
    validate_association_options,
    with_log_range_scale,
)
from slamkit.filtering.ekf_core import augment_anchored, augment_inverse, ekf_update
from slamkit.geometry import FloatArray, wrap
from slamkit.models import BearingRangeSensor, MotionModel, RangeSensor, motion_model
from slamkit.noise import known_scale
from slamkit.progress import steps
from slamkit.types import Estimate, Log
from slamkit.validation import check_bounds, check_memory

__all__ = [
    "EKFConfig",
    "EKFSlam",
    "InnovationStats",
    "run_ekf",
]

RangeBias = Literal["none", "global", "beacon"]
EKFAssociation = Literal["known", "nn", "jcbb"]
EKF_ASSOCIATIONS: tuple[str, ...] = ("known", "nn", "jcbb")


@dataclass(frozen=True)
class EKFConfig(FilterAssociationOptions, BeaconInitOptions):
    """Options of :func:`run_ekf`.

    control_sigmas, range_sigma, bearing_sigma : optional
        Override the log's Q (``diag σ²`` per control component) and R.
    range_bias : {"none", "global", "beacon"}
        Range-only data: ``"global"`` estimates one additive range bias ``b`` in the state,
        ``"beacon"`` one per beacon (entered with the beacon, see ``beacon_refine``); prior
        ``N(range_bias_mean, range_bias_sigma²)`` (mean 0 unless calibrated on another run).
        With ``"beacon"`` the start-up filter, which cannot carry the bias, treats it as extra
        range noise of variance ``range_bias_sigma²``.
    range_bias_sigma : float
        Prior σ of the range bias [m] (``range_bias`` other than ``"none"``).
    range_bias_mean : float
        Prior mean of the range bias [m] (0 unless calibrated on another run).
    range_scale : float or None
        Range-only data: the known scale ``a`` of the range model ``r = a ‖m − s‖ + b + ε``
        (1 = ideal; None, the default: the Log's calibrated
        :attr:`~slamkit.types.Log.range_scale`). The CMU Plaza ranges read ~7 % long (``a ≈ 1.07``, offset ≈ 0, residual σ
        ≈ 0.55 m on both runs; the constant "2.8 m bias" is this scale at the typical 30-40 m
        range), so a scale calibrated on one run serves the other.
    control_noise_unit, control_floor_sigmas : ``"metre"``: ``control_sigmas`` are per metre
        travelled plus the floor in quadrature (:func:`~slamkit.filtering.common.filter_noise`),
        so a standing robot does not diffuse.
    gate : float or None
        Reject a measurement whose innovation's Mahalanobis distance² exceeds the χ² quantile
        of this probability (e.g. 0.999); ``None`` accepts everything.
    beacon_* : range-only beacon initialisation
        (:class:`~slamkit.filtering.beacon_pf.BeaconInitOptions`).
    particles : int
        Unused by the EKF (kept so ``--particles`` can be passed to every filter).
    association : {"known", "nn", "jcbb"}
        ``known`` reads the Log's landmark ids; ``nn`` (nearest neighbour) and ``jcbb`` (joint
        compatibility) associate each scan themselves (bearing-range data; see the module
        docstring). The ids of the estimate's landmarks are then the filter's own, in order of
        creation, and ``params["association_ids"]`` gives the id each measurement row went to
        (−2 rejected).
    assoc_descriptor_sigma : float or None
        σ of the Log's measured descriptor (Victoria: trunk diameter [m]); set, NN also tests
        each pair's descriptor against the landmark's mean so far
        (:attr:`slamkit.association.AssociationConfig.descriptor_sigma`). ``None``: unused.
    assoc_* : the gates, pruning and sensor range of the association
        (:class:`~slamkit.filtering.common.FilterAssociationOptions`).
    """

    control_sigmas: tuple[float, ...] | None = None
    range_sigma: float | None = None
    bearing_sigma: float | None = None
    range_bias: RangeBias = "none"
    range_bias_sigma: float = 3.0
    range_bias_mean: float = 0.0
    range_scale: float | None = None
    control_noise_unit: ControlNoiseUnit = "step"
    control_floor_sigmas: tuple[float, ...] | None = None
    gate: float | None = None
    particles: int = 0
    association: EKFAssociation = "known"

    def __post_init__(self) -> None:
        check_bounds(
            self,
            {
                **FILTER_ASSOCIATION_BOUNDS,
                **BEACON_INIT_BOUNDS,
                **NOISE_OVERRIDE_BOUNDS,
                "gate": "probability",
                "range_bias_sigma": "sigma0",
                "particles": "count0",
            },
        )
        validate_association_options(
            self, EKF_ASSOCIATIONS, "per-particle 'ml' is for the FastSLAM family"
        )


@dataclass
class InnovationStats:
    """Running sums over the updates an EKF applied: a consistency check that needs no truth.

    With a right noise model the normalised innovation squared ``νᵀ S⁻¹ ν`` averages the
    measurement dimension (χ², Bar-Shalom, Li & Kirubarajan 2001 §5.4), and
    ``−log p(ν) = ½ (νᵀ S⁻¹ ν + log det 2πS)`` summed over the updates is the filter's negative
    log-likelihood of the data (the prediction-error decomposition), so two settings of a model
    can be compared on the data alone — for the same associations. ``to_dict`` gives the means
    and, for bearing-range updates, the mean and RMS of each innovation component.
    """

    updates: int = 0
    dof: int = 0
    nis: float = 0.0
    nll: float = 0.0
    br_updates: int = 0
    br_sum: FloatArray = field(default_factory=lambda: np.zeros(2))
    br_sq: FloatArray = field(default_factory=lambda: np.zeros(2))

    def add(self, nu: FloatArray, S: FloatArray) -> None:
        q = float(nu @ np.linalg.solve(S, nu))
        self.updates += 1
        self.dof += len(nu)
        self.nis += q
        self.nll += 0.5 * (q + np.linalg.slogdet(2.0 * np.pi * S)[1])
        if len(nu) == 2:
            self.br_updates += 1
            self.br_sum += nu
            self.br_sq += nu * nu

    def to_dict(self) -> dict[str, float | int | None]:
        n, nb = max(self.updates, 1), max(self.br_updates, 1)
        mean, rms = self.br_sum / nb, np.sqrt(self.br_sq / nb)
        return {
            "updates": self.updates,
            "nis_per_dof": self.nis / max(self.dof, 1) if self.updates else None,
            "nll_per_update": self.nll / n if self.updates else None,
            "range_innovation_mean": float(mean[0]) if self.br_updates else None,
            "range_innovation_rms": float(rms[0]) if self.br_updates else None,
            "bearing_innovation_mean": float(mean[1]) if self.br_updates else None,
            "bearing_innovation_rms": float(rms[1]) if self.br_updates else None,
        }


# ----------------------------------------------------------------------------- the filter


class EKFSlam:
    """Online EKF-SLAM: call :meth:`predict` with each control and :meth:`update` with each
    measurement (or :meth:`step` for both). ``x``, ``P`` and ``index`` (landmark id → state
    column) are the current state."""

    def __init__(
        self,
        motion: MotionModel,
        sensor_offset: ArrayLike,
        x0: ArrayLike,
        P0: ArrayLike,
        config: EKFConfig,
        rng: np.random.Generator,
        *,
        max_range: float | None = None,
    ) -> None:
        self.motion = motion
        #: sensor range for association candidates' visibility (pruning); None = unlimited
        self.max_range = (
            config.assoc_max_range if config.assoc_max_range is not None else (max_range)
        )
        self.next_id = 0  # unknown association: the filter's own landmark ids
        self.counters: dict[int, int] = {}
        self.created = 0
        self.pruned = 0
        self.rows_rejected = 0
        self._assoc_gates = da.gates(2, config.assoc_accept_prob, config.assoc_new_prob)
        self.descriptors = (
            None
            if config.assoc_descriptor_sigma is None
            else (da.DescriptorMeans(config.assoc_descriptor_sigma))
        )
        self.config = config
        self.rng = rng
        self.range_sensor = RangeSensor(sensor_offset)
        self.br_sensor = BearingRangeSensor(sensor_offset)
        self.bias_col: int | None = 3 if config.range_bias == "global" else None
        n0 = 4 if self.bias_col is not None else 3
        self.x = np.zeros(n0)
        self.x[:3] = x0
        self.P = np.zeros((n0, n0))
        self.P[:3, :3] = P0
        if self.bias_col is not None:
            self.x[3] = config.range_bias_mean
            self.P[3, 3] = config.range_bias_sigma**2
        self.index: dict[int, int] = {}
        self.innovations = InnovationStats()
        self.bias_index: dict[int, int] = {}  # range_bias="beacon": beacon id → bias column
        self.beacons: dict[int, BeaconStart] = {}  # start-up filters of beacons not in x
        self.rejected = 0
        if config.gate is not None:
            from scipy.stats import chi2

            self._gate = {m: float(chi2.ppf(config.gate, m)) for m in (1, 2)}

    # ---------------------------------------------------------------- steps

    def predict(self, u: ArrayLike, Q: ArrayLike, dt: float) -> None:
        """:func:`ekf_predict` done in place: only the pose rows and columns change, so this costs
        O(n) instead of copying the n × n covariance (the same numbers, bit for bit)."""
        pose = self.x[:3]
        F, G = self.motion.jacobians(pose, u, dt)
        self.x[:3] = self.motion.predict(pose, u, dt)
        P = self.P
        P[:3, :] = F @ P[:3, :]
        P[:, :3] = P[:, :3] @ F.T
        P[:3, :3] += G @ np.asarray(Q, dtype=float) @ G.T
        # symmetrise the rows/columns that changed (the rest is exactly symmetric already)
        P[:3, :] = 0.5 * (P[:3, :] + P[:, :3].T)
        P[:, :3] = P[:3, :].T

    def _bias(self, lid: int | None = None) -> tuple[float, float]:
        """Current range bias estimate and variance (global, or beacon ``lid``'s own)."""
        col = self.bias_col if lid is None else self.bias_index.get(lid, self.bias_col)
        if col is None:
            return 0.0, 0.0
        return float(self.x[col]), float(self.P[col, col])

    def _apply(self, cols: list[int], Hc: FloatArray, nu: FloatArray, R: FloatArray) -> None:
        if self.config.gate is not None:
            c = np.asarray(cols)
            S = Hc @ self.P[np.ix_(c, c)] @ Hc.T + R
            if float(nu @ np.linalg.solve(S, nu)) > self._gate[len(nu)]:
                self.rejected += 1
                return
        self.x, self.P, S = ekf_update(self.x, self.P, cols, Hc, nu, R)
        self.innovations.add(nu, S)

    def update(self, landmark_id: int, r: float, bearing: float, R: FloatArray) -> None:
        """One measurement of landmark ``landmark_id`` (bearing NaN for range-only)."""
        if landmark_id < 0:
            raise EstimatorError(
                "EKF-SLAM needs known data association; got landmark id -1 "
                "(set association='nn' or 'jcbb' to associate unknown ids)"
            )
        if np.isnan(bearing):
            self._update_range(landmark_id, r, float(R[0, 0]))
        else:
            self._update_bearing_range(landmark_id, np.array([r, bearing]), R)

    def _update_bearing_range(self, lid: int, z: FloatArray, R: FloatArray) -> None:
        pose = self.x[:3]
        if lid not in self.index:
            m = self.br_sensor.inverse(pose, z)
            Gx, Gz = self.br_sensor.inverse_jacobians(pose, z)
            self.index[lid] = len(self.x)
            self.x, self.P = augment_inverse(self.x, self.P, m, Gx, Gz, R)
            return
        c = self.index[lid]
        m = self.x[c : c + 2]
        z_hat = self.br_sensor.h(pose, m)
        Hx, Hm = self.br_sensor.jacobians(pose, m)
        nu = self.br_sensor.residual(z, z_hat)
        self._apply([0, 1, 2, c, c + 1], np.concatenate([Hx, Hm], 1), nu, R)
        self.x[2] = wrap(self.x[2])

    def _start_beacon(self, lid: int, r: float, var: float) -> bool:
        """A range to a beacon not in the state (Herranz et al. 2016 Alg. 1 lines 6-13) goes to
        its start-up filter (:func:`~slamkit.filtering.beacon_start.beacon_start_step`, from the
        predicted sensor position, with ``P_pp`` for the drift); once that enters, the beacon is
        appended anchored to the current position (module docstring) and True returned: the
        range is then the EKF's to apply. With ``range_bias="beacon"`` the bias prior is extra
        range noise for the filter and the fit estimates the beacon's own bias."""
        cfg = self.config
        own = cfg.range_bias == "beacon"
        b, var_b = (cfg.range_bias_mean, 0.0) if own else self._bias()
        step = beacon_start_step(
            self.beacons.get(lid),
            self.range_sensor.sensor_pose(self.x[:3])[:2],
            r,
            var,
            cfg,
            self.rng,
            P_pos=self.P[:2, :2],
            bias=b,
            bias_var=var_b,
            bias_sigma=cfg.range_bias_sigma if own else None,
            scale=known_scale(cfg.range_scale),
        )
        if step.decision != "entered":
            self.beacons[lid] = step.state
            return False
        assert step.mean is not None and step.cov is not None
        del self.beacons[lid]
        self.index[lid] = len(self.x)
        if own:  # (x, y, b): the beacon and its own bias, anchored to the position
            self.bias_index[lid] = len(self.x) + 2
            Gx = np.zeros((3, 3))
            Gx[0, 0] = Gx[1, 1] = 1.0
            self.x, self.P = augment_inverse(self.x, self.P, step.mean, Gx, np.eye(3), step.cov)
        else:
            self.x, self.P = augment_anchored(self.x, self.P, step.mean, step.cov)
        return True

    def _update_range(self, lid: int, r: float, var: float) -> None:
        if lid not in self.index and not self._start_beacon(lid, r, var):
            return
        pose = self.x[:3]
        a = known_scale(self.config.range_scale)  # range model r = a ‖m − s‖ + b + ε
        b, _ = self._bias(lid)
        c = self.index[lid]
        m = self.x[c : c + 2]
        z_hat = a * float(self.range_sensor.h(pose, m)[0]) + b
        Hx, Hm = self.range_sensor.jacobians(pose, m)
        cols = [0, 1, 2, c, c + 1]
        Hc = a * np.concatenate([Hx, Hm], 1)
        bcol = self.bias_index.get(lid, self.bias_col)
        if bcol is not None:
            cols.append(bcol)
            Hc = np.concatenate([Hc, np.ones((1, 1))], 1)
        self._apply(cols, Hc, np.array([r - z_hat]), np.array([[var]]))

    def step(
        self,
        u: ArrayLike,
        Q: ArrayLike,
        dt: float,
        ids: ArrayLike,
        ranges: ArrayLike,
        bearings: ArrayLike,
        Rs: ArrayLike,
    ) -> None:
        """Predict with ``u`` and apply the measurements taken at the new pose, in order."""
        self.predict(u, Q, dt)
        self.observe(ids, ranges, bearings, Rs)

    def observe(
        self,
        ids: ArrayLike,
        ranges: ArrayLike,
        bearings: ArrayLike,
        Rs: ArrayLike,
        descriptors: ArrayLike | None = None,
    ) -> np.ndarray:
        """Apply one scan; returns the landmark id each row went to (the given ids with
        ``association="known"``, the filter's own with ``nn``/``jcbb``, −2 for rejected).
        ``descriptors``: the rows' measured descriptors (needed with ``assoc_descriptor_sigma``)."""
        if self.config.association != "known":
            return self.observe_unknown(ranges, bearings, Rs, descriptors)
        ids = np.asarray(ids)
        for lid, r, brg, R in zip(
            ids, np.asarray(ranges), np.asarray(bearings), np.asarray(Rs), strict=True
        ):  # a few measurements per step, applied sequentially
            self.update(int(lid), float(r), float(brg), R)
        return ids.astype(np.int64)

    # ---------------------------------------------------------------- unknown association

    def _landmark_blocks(
        self, lids: list[int]
    ) -> tuple[np.ndarray, FloatArray, FloatArray, FloatArray]:
        """State columns ``(L, 2)``, means ``(L, 2)``, covariances ``(L, 2, 2)`` and pose cross
        covariances ``(L, 3, 2)`` of landmarks ``lids``."""
        c2 = np.array([self.index[i] for i in lids], dtype=np.int64)[:, None] + np.arange(2)
        Pll = self.P[c2[:, :, None], c2[:, None, :]]
        Pxl = np.moveaxis(self.P[:3][:, c2], 0, 1)  # (L, 3, 2)
        return c2, self.x[c2], Pll, Pxl

    def associate(
        self, z: FloatArray, R: FloatArray, descriptors: FloatArray
    ) -> tuple[np.ndarray, list[int], FloatArray]:
        """Associate a scan ``z (M, 2)`` (R ``(M, 2, 2)``) with the landmarks in the state; with
        ``assoc_descriptor_sigma``, NN tests ``descriptors (M,)`` too (:func:`~slamkit.association
        .descriptor_d2`).

        Returns the per-row result among the current landmarks (index into the returned id list,
        :data:`~slamkit.association.NEW` or :data:`~slamkit.association.REJECT`), that id list
        and the predicted measurements ``(L, 2)``.
        """
        M = len(z)
        lids = list(self.index)
        if not lids:
            return np.full(M, da.NEW, np.int64), lids, np.zeros((0, 2))
        acc: float | FloatArray = self._assoc_gates[0]
        new: float | FloatArray = self._assoc_gates[1]
        c2, lm, Pll, Pxl = self._landmark_blocks(lids)
        pose, Pxx = self.x[:3], self.P[:3, :3]
        # C_j = H_j P H_jᵀ with the pose, landmark and cross blocks (Neira & Tardós eq. 9)
        z_hat, Hx, Hm, C = da.predict(self.br_sensor, pose, lm, Pxx, Pll, Pxl)
        s2 = self.config.assoc_accept_scale**2
        D2, _ = da.mahalanobis2(z, z_hat, C[None] + s2 * R[:, None])  # (M, L) individual compat.
        D2n = D2 if s2 == 1.0 else da.mahalanobis2(z, z_hat, C[None] + R[:, None])[0]
        if self.max_range is not None:  # a landmark beyond the sensor's range cannot be seen
            seen = z_hat[None, :, 0] <= self.max_range + 5.0 * np.sqrt(R[:, None, 0, 0])
            D2, D2n = np.where(seen, D2, np.inf), np.where(seen, D2n, np.inf)
        if self.config.association == "nn":
            rank = None
            if self.descriptors is not None:
                t = da.with_descriptor(
                    D2,
                    D2n,
                    descriptors,
                    self.descriptors,
                    lids,
                    self.config.assoc_accept_prob,
                    self.config.assoc_new_prob,
                    self.config.assoc_descriptor_new,
                )
                D2, D2n, acc, new, rank = t.D2, t.D2_new, t.accept, t.new, t.score
            return da.nearest_neighbour(D2, acc, new, True, D2n, rank), lids, z_hat
        cand = np.nonzero((new >= D2n).any(0))[0]  # the others are beyond every gate
        if len(cand) == 0:
            return np.full(M, da.NEW, np.int64), lids, z_hat
        # joint prediction covariance H P Hᵀ over the candidates: H is [Hx_j, Hm_j] on the pose
        # and landmark j's columns, so H P Hᵀ needs only the (3 + 2J) sub-block of P
        J = len(cand)
        sub = np.concatenate([np.arange(3), c2[cand].ravel()])
        H = np.zeros((2 * J, 3 + 2 * J))
        for k, j in enumerate(cand):  # candidate landmarks of one scan
            H[2 * k : 2 * k + 2, :3] = Hx[j]
            H[2 * k : 2 * k + 2, 3 + 2 * k : 5 + 2 * k] = Hm[j]
        Cj = symmetrize(H @ self.P[np.ix_(sub, sub)] @ H.T)
        local = da.jcbb(
            z,
            z_hat[cand],
            Cj,
            s2 * R,
            self.config.assoc_accept_prob,
            self.config.assoc_new_prob,
            R_new=None if s2 == 1.0 else R,
        )
        out = np.where(local >= 0, cand[np.maximum(local, 0)], local)
        # jcbb decided NEW from the candidates only; the others are beyond the new gate anyway
        return out.astype(np.int64), lids, z_hat

    def observe_unknown(
        self,
        ranges: ArrayLike,
        bearings: ArrayLike,
        Rs: ArrayLike,
        descriptors: ArrayLike | None = None,
    ) -> np.ndarray:
        """One scan with unknown ids (``nn``/``jcbb``): associate, update with the paired rows in
        order, enter the new landmarks, then update the pruning counters (and, with
        ``assoc_descriptor_sigma``, the landmarks' descriptor means)."""
        r = np.asarray(ranges, dtype=float)
        b = np.asarray(bearings, dtype=float)
        R = np.asarray(Rs, dtype=float).reshape(len(r), 2, 2)
        d = (
            np.full(len(r), np.nan)
            if descriptors is None
            else (np.asarray(descriptors, dtype=float).reshape(len(r)))
        )
        if self.descriptors is not None and descriptors is None:
            raise EstimatorError(
                "EKF-SLAM: assoc_descriptor_sigma is set but the scan has no descriptors"
            )
        if len(r) == 0:
            return np.zeros(0, np.int64)
        if np.isnan(b).any():
            raise EstimatorError(
                f"EKF-SLAM association={self.config.association!r} needs bearing-range "
                "measurements; range-only rows need known ids"
            )
        out = np.full(len(r), da.REJECT, np.int64)
        use = np.ones(len(r), bool) if self.max_range is None else r <= self.max_range
        if not use.all():  # beyond the association range: rejected (as the iSAM2 front end)
            sub = self.observe_unknown(r[use], b[use], R[use], d[use])
            out[use] = sub
            self.rows_rejected += int((~use).sum())
            return out
        z = np.column_stack([r, b])
        local, lids, z_hat = self.associate(z, R, d)
        for i in np.nonzero(local >= 0)[0]:  # paired rows first, in order (Bailey's order)
            out[i] = lids[local[i]]
            self._update_bearing_range(int(out[i]), z[i], R[i])
        for i in np.nonzero(local == da.NEW)[0]:  # then the new landmarks
            out[i] = self.next_id
            self.counters[self.next_id] = 0  # +1 below: seen once
            self._update_bearing_range(self.next_id, z[i], R[i])
            self.next_id += 1
            self.created += 1
        if self.descriptors is not None:
            self.descriptors.add(out, d)
        self.rows_rejected += int((out == da.REJECT).sum())
        seen_ids = {int(i) for i in out if i >= 0}
        for lid in seen_ids:
            self.counters[lid] = self.counters.get(lid, 0) + 1
        if self.config.assoc_prune and self.max_range is not None and lids:
            # Montemerlo 2003 §4.3.4: predicted visible but not seen → −1; below 0 → removed
            vis = da.predicted_visible(z_hat, self.max_range, self.config.assoc_fov)
            for lid, v in zip(lids, vis, strict=True):  # landmarks of the scan's prediction
                if v and lid not in seen_ids:
                    self.counters[lid] -= 1
                    if self.counters[lid] < 0:
                        self.remove_landmark(lid)
        return out

    def remove_landmark(self, lid: int) -> None:
        """Drop landmark ``lid`` from the state (marginalise it: delete its rows and columns)."""
        c = self.index.pop(lid)
        keep = np.r_[0:c, c + 2 : len(self.x)]
        self.x = self.x[keep]
        self.P = self.P[np.ix_(keep, keep)]
        for i, col in self.index.items():
            if col > c:
                self.index[i] = col - 2
        self.counters.pop(lid, None)
        if self.descriptors is not None:
            self.descriptors.remove(lid)
        self.pruned += 1

    # ---------------------------------------------------------------- read-out

    def landmarks(self) -> tuple[dict[int, FloatArray], dict[int, FloatArray]]:
        means = {i: self.x[c : c + 2].copy() for i, c in self.index.items()}
        covs = {i: self.P[c : c + 2, c : c + 2].copy() for i, c in self.index.items()}
        return means, covs


def _check_state_memory(log: Log, config: EKFConfig) -> None:
    """Refuse, before the run, a Log whose full EKF state would not fit in the available memory
    (:func:`~slamkit.validation.check_memory`): with known ids its ``L`` landmarks make a state
    of ``n = 3 + 2L`` (plus the range biases), an update holds about four ``n × n`` matrices
    (``P``, ``K H P``, the sums and the result), and each range-only beacon a start-up filter
    of ``beacon_particles`` points."""
    meas = log.measurements
    L = len(meas.landmark_ids)
    range_only = bool(meas.range_only.any())
    n = (
        3
        + (config.range_bias == "global")
        + L * (3 if config.range_bias == "beacon" and range_only else 2)
    )
    starts = f" and {L} beacon start-ups of {config.beacon_particles} particles"
    check_memory(
        32 * n * n + BEACON_START_BYTES * L * config.beacon_particles * range_only,
        f"EKF-SLAM with a state of {n} ({L} landmarks){starts if range_only else ''}",
        "the covariance is n × n, a start-up filter holds beacon_particles points",
    )


def run_ekf(log: Log, rng: np.random.Generator, config: EKFConfig | None = None) -> Estimate:
    """Run EKF-SLAM (Herranz et al. 2016 Alg. 1) over a whole log: poses, covariances, landmarks."""
    config = with_log_range_scale(config or EKFConfig(), log)
    unknown = config.association != "known"
    if not unknown and (log.measurements.landmark_id < 0).any():
        raise EstimatorError(
            f"EKF-SLAM on '{log.name}' with association='known' needs known data association; "
            "the log has landmark id -1 rows (use association='nn' or 'jcbb')"
        )
    if not unknown:
        _check_state_memory(log, config)
    Q, R = filter_noise(
        log,
        config.control_sigmas,
        config.range_sigma,
        config.bearing_sigma,
        config.control_noise_unit,
        config.control_floor_sigmas,
    )
    meta_range = log.meta.get("max_range")
    f = EKFSlam(
        motion_model(log.motion),
        log.sensor_offset,
        log.initial_pose,
        log.initial_cov,
        config,
        rng,
        max_range=None if meta_range is None else float(meta_range),
    )
    meas = log.measurements
    n = log.num_poses
    poses = np.empty((n, 3))
    covs = np.empty((n, 3, 3))
    secs = np.empty(n - 1)
    dt = log.dt

    assoc = np.full(len(meas), da.REJECT, np.int64)
    desc = da.descriptors_for(config.assoc_descriptor_sigma, log, "EKF-SLAM")

    def observe(k: int) -> None:
        sl = meas.at_pose(k)
        assoc[sl] = f.observe(
            meas.landmark_id[sl],
            meas.range[sl],
            meas.bearing[sl],
            R[sl],
            None if desc is None else desc[sl],
        )

    observe(0)
    poses[0], covs[0] = f.x[:3], f.P[:3, :3]
    for k in steps(n - 1, "ekf"):  # recursion in time
        t0 = time.perf_counter()
        f.predict(log.controls[k], Q[k], dt[k])
        observe(k + 1)
        poses[k + 1], covs[k + 1] = f.x[:3], f.P[:3, :3]
        secs[k] = time.perf_counter() - t0
    lms, lcovs = f.landmarks()
    params = {k: v for k, v in config.__dict__.items() if k != "particles"}
    params["range_bias_estimate"] = f._bias()[0] if f.bias_col is not None else None
    params["beacon_bias_estimates"] = {str(i): float(f.x[c]) for i, c in f.bias_index.items()}
    params["rejected"] = f.rejected
    params["innovations"] = f.innovations.to_dict()
    params["beacons_not_converged"] = sorted(f.beacons)
    if unknown:
        params["association_ids"] = assoc.tolist()
        params["landmarks_created"] = f.created
        params["landmarks_pruned"] = f.pruned
        params["rows_rejected"] = f.rows_rejected
        params["assoc_max_range_used"] = f.max_range
    return Estimate(
        times=log.times,
        poses=poses,
        method="ekf",
        pose_covariances=covs,
        landmarks=lms,
        landmark_covariances=lcovs,
        online_poses=poses,
        online_pose_covariances=covs,
        step_seconds=secs,
        params=params,
    )
