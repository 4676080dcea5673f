"""Detection and isolation of silent actuation failures from the measured motion (ROS-free).

``momentum_observer`` (the generalized-momentum residual, exact for the emulator's step),
``isolation`` (which pattern explains it: a lost actuator, a push at the hand, both, or
small broadband residuals), ``fraction`` (the delivered-torque fraction of a failed joint),
``detector`` (the per-tick pipeline with latches) and ``config`` (gains and thresholds).
"""

from uosc_ros.config.detection import DetectionConfig
from uosc_ros.detection.detector import DetectedFailure, DetectionResult, FaultDetector
from uosc_ros.detection.isolation import ResidualPattern
from uosc_ros.detection.momentum_observer import MomentumObserver

__all__ = [
    'DetectedFailure',
    'DetectionConfig',
    'DetectionResult',
    'FaultDetector',
    'MomentumObserver',
    'ResidualPattern',
]
