"""The twin-landmark world (sim-large's landmarks, each with a twin 2.5 m away) and the EKF runs
on it that the association and descriptor tests both score (cached: run once per process)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from slamkit.association import hide_associations
from slamkit.types import Estimate, Log


@functools.cache
def twin_world(seed: int, inflation: float, descriptor_sigma: float | None = None) -> Log:
    """sim-large's world with a second landmark 2.5 m from each one (random direction), run with
    its standard noise; the filters are told R × ``inflation``² (a stated R larger than the
    data's, as the Victoria loader's is: ×3-6 in σ by the noise fits). With ``descriptor_sigma``
    each landmark has a diameter (uniform 0.1-1.0 m) and each row its true landmark's plus
    N(0, σ²), drawn after the run (so the run is the same with and without). Ids hidden, the
    true ones in ``truth.association``."""
    from slamkit.datasets.simulator import simulate
    from slamkit.datasets.worlds import large_world

    rng = np.random.default_rng(seed)
    w = large_world()
    phi = rng.uniform(0.0, 2.0 * np.pi, len(w.landmarks))
    twins = w.landmarks + 2.5 * np.column_stack([np.cos(phi), np.sin(phi)])
    log = simulate(dataclasses.replace(w, landmarks=np.vstack([w.landmarks, twins])), rng)
    log = log.replace(meas_cov=inflation**2 * log.meas_cov)
    if descriptor_sigma is not None:
        true_ids = log.measurements.landmark_id
        diam = rng.uniform(0.1, 1.0, true_ids.max() + 1)
        d = diam[true_ids] + rng.normal(0.0, descriptor_sigma, len(true_ids))
        log = log.replace(measurements=dataclasses.replace(log.measurements, descriptor=d))
    return hide_associations(log)


def twin_world_ekf(
    seed: int, accept_scale: float = 1.0, descriptor_sigma: float | None = None
) -> Estimate:
    """EKF, nearest neighbour, rng seed 0, on ``twin_world(seed, 5.0, 0.05)``: with
    ``assoc_accept_scale`` and ``assoc_descriptor_sigma`` as given (``None``: the diameters the
    Log carries are not used)."""
    return _twin_world_ekf(seed, float(accept_scale), descriptor_sigma)


@functools.cache  # keyed on positional arguments: a keyword would make another key
def _twin_world_ekf(seed: int, accept_scale: float, descriptor_sigma: float | None) -> Estimate:
    from slamkit.filtering.ekf import EKFConfig, run_ekf

    cfg = EKFConfig(
        association="nn", assoc_accept_scale=accept_scale, assoc_descriptor_sigma=descriptor_sigma
    )
    return run_ekf(twin_world(seed, 5.0, 0.05), np.random.default_rng(0), cfg)
