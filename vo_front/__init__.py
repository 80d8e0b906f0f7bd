"""vo_front: a monocular visual-odometry front-end around a learned keypoint tracker."""

__version__ = "0.1.0"
