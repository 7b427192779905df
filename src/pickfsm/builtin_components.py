"""The components pickfsm ships, registered under the names mission files use."""

from __future__ import annotations

from typing import Any

from pickfsm.registry import Registry


def _contact_quasistatic(params: Any, build: Any) -> Any:
    from pickfsm.proprioception.contact import QuasiStaticContactEstimator

    return QuasiStaticContactEstimator(params, build.mission.cell.gripper)


def _fusion_paper(params: Any, build: Any) -> Any:
    from pickfsm.fusion import PaperFusion

    return PaperFusion(params)


def _table_plane(params: Any, build: Any) -> Any:
    from pickfsm.perception.table_plane import TablePlanePoseEstimator

    return TablePlanePoseEstimator(params)


def _depth_detector(params: Any, build: Any) -> Any:
    from pickfsm.perception.depth_segmentation import DepthSegmentationDetector

    return DepthSegmentationDetector(params)


def _depth_pose(params: Any, build: Any) -> Any:
    from pickfsm.perception.depth_segmentation import DepthPoseEstimator

    return DepthPoseEstimator(params)


def _template_tracker(params: Any, build: Any) -> Any:
    from pickfsm.perception.template_tracker import TemplateTracker

    return TemplateTracker(params)


def _selector(kind: str) -> Any:
    def make(params: Any, build: Any) -> Any:
        from pickfsm import selection

        if kind == "optimization":
            return selection.OptimizationSelector(params)
        if kind == "random":
            return selection.RandomSelector(params, build.rng("random-selector"))
        if kind == "confidence":
            return selection.ConfidenceSelector(params)
        return selection.NearestSelector(params)

    return make


def register(registry: Registry) -> None:
    from pickfsm.fusion import FusionParams
    from pickfsm.perception.depth_segmentation import DepthSegmentationParams
    from pickfsm.perception.table_plane import TablePlaneParams
    from pickfsm.perception.template_tracker import TemplateTrackerParams
    from pickfsm.proprioception.contact import ContactThresholds
    from pickfsm.selection import OptimizationParams, SelectorParams

    registry.add(
        "contact_estimator",
        "quasistatic",
        _contact_quasistatic,
        ContactThresholds,
        "F_g from the static gripper balance; contact (eq. 11) and loss (eq. 12)",
    )
    registry.add(
        "failure_fusion", "paper", _fusion_paper, FusionParams, "μ* = (1−λ)μ_p + λμ_v > μ0 (seed 000 eq. 13–16)"
    )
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
    registry.add(
        "target_selector",
        "optimization",
        _selector("optimization"),
        OptimizationParams,
        "min J_i over feasible candidates (seed 001 §3.3)",
    )
    registry.add("target_selector", "random", _selector("random"), SelectorParams, "random feasible (Table 6 baseline)")
    registry.add(
        "target_selector",
        "confidence",
        _selector("confidence"),
        SelectorParams,
        "highest confidence first (Table 6 baseline)",
    )
    registry.add(
        "target_selector", "nearest", _selector("nearest"), SelectorParams, "nearest target first (Table 6 baseline)"
    )

    from pickfsm import planning, proprioception, tracking
    from pickfsm.backends import fake, pybullet

    planning.register(registry)
    proprioception.register(registry)
    tracking.register(registry)
    fake.register(registry)
    pybullet.register(registry)
