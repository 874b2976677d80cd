"""The filter of the FastSLAM family over a run: :class:`ParticleFilter`, the thin stateful wrapper
around the pure functions of :mod:`slamkit.filtering.particle_core`, and
:func:`run_particle_filter`, the recursion in time that every method of the family runs.

:class:`ParticleFilter` holds the particles and what a run keeps besides them: the slots of
known landmark ids (the capacity doubles when full), the resampling count and indices, the
control offset's weighted mean per step, and for unknown association the next landmark id and
the sensor range. A method subclasses it and implements its hooks:

- :meth:`~ParticleFilter.advance`: one step with known ids on the rows of landmark slots
  ``cols`` (the method's motion draw or prediction, proposal, weight and landmark update);
  returns whether :meth:`~ParticleFilter.finish` may resample after it;
- :meth:`~ParticleFilter.advance_unknown`: the same with per-particle ML association, through
  :func:`~slamkit.filtering.particle_core.ml_update` (the method supplies where it gates, its
  update of the gathered rows and where a new landmark starts); returns the rows' landmark ids;
- :meth:`~ParticleFilter.observe_first` and :meth:`~ParticleFilter.observe_first_unknown`: the
  rows at the first pose, mapped from the initial particles without motion;
- :meth:`~ParticleFilter.readout`: the pose estimate (mean, covariance) of weighted particles;
  :meth:`~ParticleFilter.record` and :meth:`~ParticleFilter.pose_estimates` when a method reads
  the whole run out at the end instead.

Range-only data (a landmark filter needs a first estimate that one range cannot give) go through
the method's ``_range_only_init(cols, z, R, u, dt) -> rows to keep``, which its
:meth:`~ParticleFilter.advance` calls before the landmark filters (and its
:meth:`~ParticleFilter.observe_first` with no motion): it predicts the particles' poses to the
ranges and hands them to :meth:`~ParticleFilter.start_beacons`, the beacons' one start-up
(:func:`~slamkit.filtering.beacon_start.shared_beacon_start`), which installs the beacons it enters
in every particle.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from slamkit import association as da
from slamkit.errors import EstimatorError
from slamkit.filtering.beacon_pf import BeaconInitOptions
from slamkit.filtering.beacon_start import BeaconStart, shared_beacon_start
from slamkit.filtering.particle_core import (
    MLOptions,
    ParticleFilterOptions,
    S,
    landmark_mixture,
    maybe_resample,
    walk_bias,
)
from slamkit.filtering.resampling import normalize_log_weights
from slamkit.geometry import FloatArray
from slamkit.models import BearingRangeSensor, MotionModel, RangeSensor
from slamkit.models.sensors import SensorModel
from slamkit.progress import steps
from slamkit.types import Estimate, Log

__all__ = ["ParticleFilter", "StepInput", "measurement_rows", "run_particle_filter"]

C = TypeVar("C", bound=ParticleFilterOptions)


def measurement_rows(
    log: Log, R: FloatArray, who: str
) -> tuple[SensorModel, FloatArray, FloatArray]:
    """The sensor model of a log's measurements and their rows: range and bearing ``(M, 2)``
    with ``R (M, 2, 2)``, or for range-only data the ranges ``(M, 1)`` with ``R[:, :1, :1]``
    (a log that mixes the two is refused)."""
    meas = log.measurements
    ro = meas.range_only
    if len(meas) and ro.any() and not ro.all():
        raise EstimatorError(
            f"{who} on '{log.name}': mixed range-only and bearing-range measurements are not "
            "supported"
        )
    if len(meas) and ro.all():
        return RangeSensor(log.sensor_offset), meas.range[:, None], R[:, :1, :1]
    return BearingRangeSensor(log.sensor_offset), np.column_stack([meas.range, meas.bearing]), R


@dataclass(frozen=True)
class StepInput:
    """One step's inputs to a method's hooks: the control ``u`` (``(c,)``, or ``(N, c)`` with a
    control offset) over ``dt`` with its noise ``Q`` in the form the method takes it (FastSLAM
    the covariance, the unscented filters a square root of it), and the measurements at the new
    pose, ``z (M, m)`` with ``R (M, m, m)`` and, with ``assoc_descriptor_sigma``, the rows'
    ``descriptors (M,)``."""

    u: ArrayLike
    Q: FloatArray
    dt: float
    z: FloatArray
    R: FloatArray
    descriptors: FloatArray | None = None


@dataclass
class ParticleFilter(Generic[S, C]):
    """A particle filter of the family over a run: the particles and the bookkeeping every
    method shares; a method implements the hooks (module docstring).

    ``Q`` in the steps is the control noise in the form the method takes it (FastSLAM the
    covariance, the unscented filters a square root of it)."""

    motion: MotionModel
    sensor: SensorModel
    config: C
    rng: np.random.Generator
    particles: S
    #: known ids: landmark id → slot
    index: dict[int, int] = field(default_factory=dict)
    resample_count: int = 0
    #: steps taken (for error messages)
    k: int = 0
    #: unknown association: next landmark id, sensor range (gating and pruning)
    next_id: int = 0
    max_range: float | None = None
    #: resampling indices of the last :meth:`finish` (None: not resampled) and the normalised
    #: log-weights it resampled from
    last_resample: np.ndarray | None = None
    last_log_w: FloatArray | None = None
    #: with a control offset: its weighted mean over the particles at every :meth:`finish`
    bias_means: list[FloatArray] = field(default_factory=list)
    #: range-only data: the start-up filters of the beacons not yet in the map, by slot
    beacons: dict[int, BeaconStart] = field(default_factory=dict)

    #: the method's name in messages
    NAME: ClassVar[str] = "particle filter"
    #: whether :meth:`finish` may resample after the rows of the first pose
    RESAMPLE_FIRST: ClassVar[bool] = True

    @property
    def unknown(self) -> bool:
        """Whether the particles associate the rows themselves (``association="ml"``)."""
        return self.config.association == "ml"

    @property
    def ml_options(self) -> MLOptions:
        return MLOptions.of(self.config, self.max_range)

    def slot(self, lid: int) -> int:
        """The landmark slot of a known id, allocating one (the capacity doubles when full)."""
        if lid < 0:
            raise EstimatorError(
                f"{self.NAME} with association='known' needs known data association; got "
                f"landmark id -1 at step {self.k} (set association='ml')"
            )
        if lid not in self.index:
            L = self.particles.mu.shape[1]
            if len(self.index) >= L:  # grow the landmark axis (doubling)
                self.particles = self.particles.add_slots(L)
            self.index[lid] = len(self.index)
        return self.index[lid]

    def walk(self, u: ArrayLike, dt: float, normal: FloatArray | None) -> ArrayLike:
        """The controls of this step: ``u``, or with a control offset ``u + b`` per particle
        after the offset's step with the standard normals ``normal (N, c)``."""
        if normal is None:
            return u
        cfg = self.config
        self.particles, u = walk_bias(
            self.particles, u, dt, cfg.control_bias_sigmas or (), normal, cfg.control_bias_tau
        )
        return u

    def start_beacons(
        self,
        cols: np.ndarray,
        z: FloatArray,
        R: FloatArray,
        poses: FloatArray,
        pose_covs: FloatArray | None = None,
    ) -> np.ndarray:
        """Range-only rows (slots ``cols (J,)``, ranges ``z (J, 1)``, ``R (J, 1, 1)``) through
        the beacons' start-up (:func:`~slamkit.filtering.beacon_start.shared_beacon_start`) from
        the particles' poses at the ranges ``poses (N, 3)``, with their covariances
        ``pose_covs (N, 3, 3)`` where the particles carry them; the beacons it enters are
        installed in every particle. Returns which rows the landmark filters process."""
        assert isinstance(self.sensor, RangeSensor), "the beacon start-up takes ranges only"
        assert isinstance(self.config, BeaconInitOptions), f"{self.NAME}: no beacon options"
        st = self.particles
        res = shared_beacon_start(
            self.beacons,
            cols,
            z[:, 0],
            R[:, 0, 0],
            poses,
            st.log_w,
            st.mu,
            st.Sigma,
            st.seen,
            self.sensor,
            self.config,
            self.rng,
            pose_covs=pose_covs,
        )
        self.particles = replace(st, mu=res.mu, Sigma=res.Sigma, seen=res.seen)
        self.beacons = res.starts
        return res.keep

    def finish(self, resample_now: bool = True) -> S:
        """Normalise the weights and, with ``resample_now``, resample if ``N_eff`` is low;
        returns the weighted particles before resampling (the estimate is read off them)."""
        st = replace(self.particles, log_w=normalize_log_weights(self.particles.log_w))
        self.last_log_w = st.log_w
        self.last_resample = None
        if st.bias is not None:
            self.bias_means.append(np.exp(st.log_w) @ st.bias)
        out = st
        if resample_now:
            out, self.last_resample = maybe_resample(
                st, self.config.resampling, self.config.resample_threshold, self.rng
            )
            if self.last_resample is not None:
                self.resample_count += 1
        self.particles = out
        return st

    def step(
        self, u: ArrayLike, Q: FloatArray, dt: float, ids: ArrayLike, z: FloatArray, R: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Predict, update with the measurements ``z (J, m)`` of landmarks ``ids`` and resample
        if needed; returns the pose estimate (weighted mean, covariance) before resampling."""
        ids = np.asarray(ids, dtype=np.int64)
        s = self._input(u, Q, dt, z, R, len(ids))
        return self.readout(self.finish(self._step(s, ids)))

    def step_unknown(
        self,
        u: ArrayLike,
        Q: FloatArray,
        dt: float,
        z: FloatArray,
        R: FloatArray,
        descriptors: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """:meth:`step` with per-particle ML association; returns the pose estimate and the
        landmark id of every row in every particle ``(N, M)`` (before resampling;
        :attr:`last_resample` maps the new particles to these rows). ``descriptors (M,)``: the
        rows' descriptors, with ``assoc_descriptor_sigma``."""
        rows, resample_now = self._step_unknown(self._input(u, Q, dt, z, R, -1, descriptors))
        return (*self.readout(self.finish(resample_now)), rows)

    def _input(
        self,
        u: ArrayLike,
        Q: FloatArray,
        dt: float,
        z: FloatArray,
        R: FloatArray,
        n: int,
        descriptors: FloatArray | None = None,
    ) -> StepInput:
        """The next step's :class:`StepInput` with its ``n`` rows (−1: as many as ``z`` has)."""
        self.k += 1
        m = self.sensor.dim
        z = np.asarray(z, dtype=float).reshape(n, m)
        R = np.asarray(R, dtype=float).reshape(len(z), m, m)
        return StepInput(u, Q, dt, z, R, descriptors)

    def _step(self, s: StepInput, ids: np.ndarray) -> bool:
        return self.advance(s, np.array([self.slot(int(i)) for i in ids], dtype=np.int64))

    def _step_unknown(self, s: StepInput) -> tuple[np.ndarray, bool]:
        if not isinstance(self.sensor, BearingRangeSensor):
            raise EstimatorError(f"{self.NAME} association='ml' needs bearing-range measurements")
        return self.advance_unknown(s)

    # --- the method's hooks

    def advance(self, s: StepInput, cols: np.ndarray) -> bool:
        """One step without resampling on rows of landmark slots ``cols``; returns whether
        :meth:`finish` may resample after it."""
        raise NotImplementedError

    def advance_unknown(self, s: StepInput) -> tuple[np.ndarray, bool]:
        """:meth:`advance` with ML association (:func:`ml_update`); returns the rows' landmark
        ids ``(N, M)`` and whether :meth:`finish` may resample."""
        raise NotImplementedError

    def observe_first(self, ids: np.ndarray, z: FloatArray, R: FloatArray) -> None:
        """Map the rows of landmarks ``ids`` at the first pose (before any control) from the
        initial particles."""
        raise NotImplementedError

    def observe_first_unknown(
        self, z: FloatArray, R: FloatArray, descriptors: FloatArray | None
    ) -> np.ndarray:
        """:meth:`observe_first` with ML association; returns the rows' landmark ids."""
        raise NotImplementedError

    def readout(self, st: S) -> tuple[FloatArray, FloatArray]:
        """The pose estimate (mean, covariance) of weighted particles."""
        raise NotImplementedError

    def record(self, st: S) -> Any:
        """What a run keeps of every step's weighted particles (default: :meth:`readout`)."""
        return self.readout(st)

    def pose_estimates(self, records: list[Any]) -> tuple[FloatArray, FloatArray]:
        """The poses ``(K, 3)`` and covariances ``(K, 3, 3)`` of a run's :meth:`record` s."""
        return np.array([m for m, _ in records]), np.array([c for _, c in records])

    def run_params(self) -> dict[str, Any]:
        """What the method adds to the Estimate's ``params`` at the end of a run."""
        return {}


def run_particle_filter(
    log: Log,
    filt: ParticleFilter[Any, Any],
    zall: FloatArray,
    R: FloatArray,
    Q: FloatArray,
    method: str,
    params: dict[str, object],
) -> Estimate:
    """Run a filter over a whole log and package the :class:`~slamkit.types.Estimate`: ``zall
    (M, m)``, ``R (M, m, m)`` every measurement row, ``Q`` the control noise per step as the
    method takes it.

    Known ids: the map is the weighted mixture of the particles' landmark filters
    (:func:`landmark_mixture`). Unknown association (``filt.unknown``): the map is the most
    likely particle's (by the last step's weights, through the last resampling), with ids unique
    over the run, and ``params["association_ids"]`` that particle's association of every row,
    traced back through its resampling ancestry. Every step's time includes its share of the
    pose read-out at the end (:meth:`ParticleFilter.pose_estimates`)."""
    meas = log.measurements
    unknown = filt.unknown
    desc = None
    if unknown:
        if not isinstance(filt.sensor, BearingRangeSensor):
            raise EstimatorError(
                f"{method} on '{log.name}': association='ml' needs bearing-range measurements "
                "(range-only rows need known ids)"
            )
        cfg = filt.config
        filt.max_range = da.ml_max_range(cfg.assoc_max_range, log)
        desc = da.descriptors_for(cfg.assoc_descriptor_sigma, log, method)
    n = log.num_poses
    secs = np.empty(n - 1)
    dt = log.dt
    # per step: the rows' ids in every particle and the resampling that followed (for tracing
    # the chosen particle's association back through its ancestry)
    history: list[da.StepAssociation] = []
    sl = meas.at_pose(0)
    rows: np.ndarray | None = None
    if sl.stop > sl.start:  # the rows at pose 0: mapped from the initial particles (no motion)
        if unknown:
            rows = filt.observe_first_unknown(zall[sl], R[sl], None if desc is None else desc[sl])
        else:
            filt.observe_first(meas.landmark_id[sl], zall[sl], R[sl])
    records = [filt.record(filt.finish(resample_now=filt.RESAMPLE_FIRST))]
    if rows is not None:
        history.append((sl, rows, filt.last_resample))
    for k in steps(n - 1, method):  # recursion in time
        t0 = time.perf_counter()
        sl = meas.at_pose(k + 1)
        u, z, Rk = log.controls[k], zall[sl], R[sl]
        if unknown:
            d = None if desc is None else desc[sl]
            rows, resample_now = filt._step_unknown(filt._input(u, Q[k], dt[k], z, Rk, -1, d))
        else:
            ids = meas.landmark_id[sl]
            resample_now = filt._step(filt._input(u, Q[k], dt[k], z, Rk, len(ids)), ids)
        records.append(filt.record(filt.finish(resample_now)))
        if unknown and (sl.stop > sl.start or filt.last_resample is not None):
            assert rows is not None
            history.append((sl, rows, filt.last_resample))
        secs[k] = time.perf_counter() - t0
    t0 = time.perf_counter()
    poses, covs = filt.pose_estimates(records)
    secs += (time.perf_counter() - t0) / max(n - 1, 1)  # the read-out's share of every step
    params = dict(params)
    params["resample_count"] = filt.resample_count
    st = filt.particles
    if unknown:
        # the most likely particle: by the weights of the last step (through the last resampling)
        assert filt.last_log_w is not None and st.ids is not None
        lw = filt.last_log_w
        best = int(np.argmax(lw if filt.last_resample is None else lw[filt.last_resample]))
        assoc = da.trace_associations(history, len(meas), best)
        keep = np.nonzero(st.seen[best])[0]
        lms = {int(st.ids[best, j]): st.mu[best, j] for j in keep}
        lcovs = {int(st.ids[best, j]): st.Sigma[best, j] for j in keep}
        params.update(
            association_ids=assoc.tolist(),
            landmarks_created=filt.next_id,
            rows_rejected=int((assoc == da.REJECT).sum()),
            assoc_max_range_used=filt.max_range,
            map="most likely particle",
        )
    else:
        mean, cov, seen = landmark_mixture(st)
        lms = {lid: mean[c] for lid, c in filt.index.items() if seen[c]}
        lcovs = {lid: cov[c] for lid, c in filt.index.items() if seen[c]}
    if filt.bias_means:
        params["control_bias_mean"] = np.array(filt.bias_means).tolist()
    params.update(filt.run_params())
    return Estimate(
        times=log.times,
        poses=poses,
        method=method,
        pose_covariances=covs,
        landmarks=lms,
        landmark_covariances=lcovs,
        online_poses=poses,
        online_pose_covariances=covs,
        step_seconds=secs,
        params=params,
    )
