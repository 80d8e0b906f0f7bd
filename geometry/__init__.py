"""Camera models, epipolar geometry, trajectories, metrics and the gtsam smoother."""
