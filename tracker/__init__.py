"""Keypoint trackers: the learned transformer tracker and the KLT baseline."""
