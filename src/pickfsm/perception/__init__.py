"""Perception components: detectors, 3D pose recovery, trackers."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pickfsm.registry import Registry


def _table_plane(params: Any, build: Any) -> Any:
    from .table_plane import TablePlanePoseEstimator

    return TablePlanePoseEstimator(params)


def _depth_detector(params: Any, build: Any) -> Any:
    from .depth_segmentation import DepthSegmentationDetector

    return DepthSegmentationDetector(params)


def _depth_pose(params: Any, build: Any) -> Any:
    from .depth_segmentation import DepthPoseEstimator

    return DepthPoseEstimator(params)


def _template_tracker(params: Any, build: Any) -> Any:
    from .template_tracker import TemplateTracker

    return TemplateTracker(params)


def register(registry: Registry) -> None:
    """The perception components (the `pickfsm` entry point `perception`)."""
    from .depth_segmentation import DepthSegmentationParams
    from .table_plane import TablePlaneParams
    from .template_tracker import TemplateTrackerParams

    registry.add(
        "pose_estimator",
        "table_plane",
        _table_plane,
        TablePlaneParams,
        "pixel ray meets the table plane (no depth needed)",
    )
    registry.add(
        "detector",
        "depth_segmentation",
        _depth_detector,
        DepthSegmentationParams,
        "objects segmented from the table plane by depth and colour, sized into categories",
    )
    registry.add(
        "pose_estimator",
        "depth",
        _depth_pose,
        DepthSegmentationParams,
        "grasp point and ψ from the depth region under each box (min-area rectangle)",
    )
    registry.add(
        "tracker",
        "template",
        _template_tracker,
        TemplateTrackerParams,
        "normalised cross-correlation template, multi-scale search",
    )
