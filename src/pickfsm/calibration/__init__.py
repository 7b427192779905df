"""Hand-eye calibration (seed 001 §3.2.1): X = T_flange_cam for an eye-in-hand camera.

    from pickfsm.calibration import calibrate_handeye, observe_images, Checkerboard

    seen = observe_images(image_paths, Checkerboard(9, 6, 0.025), K)
    cal = calibrate_handeye(T_base_flange[list(seen.kept)], seen.T_cam_board,
                            observations=seen.observations)
    X = cal.best.T_flange_cam            # the refined estimate

Modules: `handeye` (input checks, OpenCV's five closed forms, our refinement),
`board` (checkerboard model, detection, PnP), `synthetic` (seeded stations,
optional rendered images), `posefile` / `cellfile` (reading poses, writing
camera.T_flange_cam), `lsq` (the robust Levenberg–Marquardt solver), `se3`,
`workflow` (stations read or generated, then calibrated: the command's work,
returning its result) and `cli` (`pickfsm calibrate handeye`, which prints it).
"""

from __future__ import annotations

import importlib
from typing import Any

# Imported on first use, so that mounting the CLI does not load OpenCV.
_EXPORTS = {
    "pickfsm.calibration.board": ("BoardDetectionError", "Checkerboard", "board_pose", "detect_corners"),
    "pickfsm.calibration.handeye": (
        "CLOSED_FORM",
        "METHODS",
        "REFINED",
        "BoardObservations",
        "HandEyeCalibration",
        "HandEyeError",
        "HandEyeEstimate",
        "NoiseModel",
        "Quality",
        "Refinement",
        "calibrate_handeye",
        "check_inputs",
        "observe_images",
        "solve_closed_form",
    ),
    "pickfsm.calibration.synthetic": ("SyntheticDataset", "SyntheticSpec", "make_synthetic"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name]), name)
