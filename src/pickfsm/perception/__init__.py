"""Perception components: detectors, 3D pose recovery, trackers."""
