"""Perception components: detectors, 3D pose recovery, trackers."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pickfsm.registry import Registry


def register(registry: Registry) -> None:
    """The perception components (the `pickfsm` entry point `perception`)."""
    from .box_depth import BoxDepthParams, BoxDepthPoseEstimator
    from .depth_segmentation import DepthPoseEstimator, DepthSegmentationDetector, DepthSegmentationParams
    from .table_plane import TablePlaneParams, TablePlanePoseEstimator
    from .template_tracker import TemplateTracker, TemplateTrackerParams

    registry.add(
        "pose_estimator",
        "table_plane",
        lambda params, build: TablePlanePoseEstimator(params),
        TablePlaneParams,
        "pixel ray meets the table plane (no depth needed)",
    )
    registry.add(
        "detector",
        "depth_segmentation",
        lambda params, build: DepthSegmentationDetector(params),
        DepthSegmentationParams,
        "objects segmented from the table plane by depth and colour, sized into categories",
    )
    registry.add(
        "pose_estimator",
        "depth",
        lambda params, build: DepthPoseEstimator(params),
        DepthSegmentationParams,
        "grasp point and ψ from the depth region under each box (min-area rectangle)",
    )
    registry.add(
        "pose_estimator",
        "box_depth",
        lambda params, build: BoxDepthPoseEstimator(params),
        BoxDepthParams,
        "the bolt segmented by depth inside its detection box: median depth, ψ, mid-shank point (seed 001 §3.2)",
    )
    registry.add(
        "tracker",
        "template",
        lambda params, build: TemplateTracker(params),
        TemplateTrackerParams,
        "normalised cross-correlation template, multi-scale search",
    )
