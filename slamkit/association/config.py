"""Options of an association and the two outcomes besides a pairing (:data:`NEW`, :data:`REJECT`).

The result of an association is, per measurement, the index of the landmark among the
candidates passed in, :data:`NEW` (−1) or :data:`REJECT` (−2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from slamkit.errors import EstimatorError

__all__ = [
    "NEW",
    "REJECT",
    "AssociationConfig",
    "AssociationMethod",
    "check_accept_scale",
    "check_descriptor_sigma",
]

#: Start a new landmark with this measurement.
NEW = -1
#: Ignore this measurement (ambiguous, or a landmark already taken in this scan).
REJECT = -2

AssociationMethod = Literal["known", "nn", "jcbb", "ml"]


@dataclass(frozen=True)
class AssociationConfig:
    """Options of an association.

    method : {"known", "nn", "jcbb", "ml"}
        ``known`` uses the ids in the Log; ``nn`` nearest neighbour, ``jcbb`` joint compatibility
        (EKF), ``ml`` per-particle maximum likelihood (FastSLAM family).
    accept_prob : float
        χ² probability of the acceptance gate (``D² ≤ χ²_d(accept_prob)`` pairs).
    new_prob : float
        χ² probability of the new-landmark gate (``D² > χ²_d(new_prob)`` for every landmark
        starts a new one); between the two gates a measurement is rejected.
    exclusive : bool
        Each landmark takes at most one measurement per scan.
    prune : bool
        Remove tentative landmarks whose counter drops below zero (:func:`update_counters`).
    accept_scale : float
        σ multiplier of R in the acceptance test only: a measurement pairs when its D² with
        ``C + accept_scale² R`` is within the accept gate, while the new-landmark test keeps
        ``C + R``. ``1`` (default) is the single-R NN above. Below 1 it pairs only what a smaller
        R accepts (e.g. the R a noise fit finds on the estimator's own residuals,
        :mod:`slamkit.smoothing.noise_fit`) without creating more landmarks: the measurements
        in between are rejected. It also rejects the right pairings in the errors' tails (the
        noise fit's ``tail`` share); on the real Victoria run it breaks the loop closures
        (docs/findings.md, "An acceptance gate at the fitted R").
    descriptor_sigma : float or None
        σ of one measured descriptor (``Measurements.descriptor``; Victoria: the trunk diameter
        [m]). Set, a pair's ``D²`` gains :func:`descriptor_d2` and its gates a degree of freedom
        (:func:`descriptor_gates`); ``None`` (default) ignores descriptors. NN only.
    descriptor_new : bool
        With a descriptor: ``True`` (default) makes the new-landmark test with it too, so a row
        whose descriptor alone disagrees with every landmark nearby starts a new one; ``False``
        keeps that test on range and bearing alone, so such a row is rejected instead (the
        descriptor can veto a pairing, not create a landmark).
    """

    method: AssociationMethod = "nn"
    accept_prob: float = 0.999
    new_prob: float = 0.99999
    exclusive: bool = True
    prune: bool = True
    accept_scale: float = 1.0
    descriptor_sigma: float | None = None
    descriptor_new: bool = True

    def __post_init__(self) -> None:
        if self.method not in ("known", "nn", "jcbb", "ml"):
            raise EstimatorError(f"association: unknown method {self.method!r}")
        if not 0 < self.accept_prob <= self.new_prob < 1:
            raise EstimatorError(
                f"association: need 0 < accept_prob ≤ new_prob < 1, got {self.accept_prob}, "
                f"{self.new_prob}"
            )
        check_accept_scale(self.accept_scale)
        if self.accept_scale != 1.0 and self.method == "known":
            raise EstimatorError("association: accept_scale has no effect with known ids")
        check_descriptor_sigma(self.descriptor_sigma, self.method)


def check_accept_scale(scale: float, name: str = "accept_scale") -> None:
    """``EstimatorError`` unless ``scale`` is a finite positive σ multiplier."""
    if not (np.isfinite(scale) and scale > 0):
        raise EstimatorError(f"association: {name} must be a finite positive number, got {scale}")


def check_descriptor_sigma(
    sigma: float | None,
    method: str,
    name: str = "descriptor_sigma",
    allowed: tuple[str, ...] = ("nn",),
) -> None:
    """``EstimatorError`` unless ``sigma`` is None or a finite positive σ with an association
    ``method`` among ``allowed`` (the online front end's NN; the filters' NN or per-particle ML)."""
    if sigma is None:
        return
    if not (np.isfinite(sigma) and sigma > 0):
        raise EstimatorError(
            f"association: {name} must be a finite positive σ or None, got {sigma}"
        )
    if method not in allowed:
        raise EstimatorError(
            f"association: {name} is used with association "
            f"{' or '.join(map(repr, allowed))} only, not {method!r}"
        )
