"""Motion and sensor models: objects with vectorised methods over a leading axis, which the
filters and the simulator take as arguments (models apart from algorithms)."""

from slamkit.models.motion import (
    AckermannModel,
    MotionModel,
    OdometryModel,
    UnicycleModel,
    motion_model,
)
from slamkit.models.sensors import BearingRangeSensor, RangeSensor, SensorModel

__all__ = [
    "AckermannModel",
    "BearingRangeSensor",
    "MotionModel",
    "OdometryModel",
    "RangeSensor",
    "SensorModel",
    "UnicycleModel",
    "motion_model",
]
