"""The pick-and-place states and the mission chart built from them."""

from .context import CellContext
from .pick_place import BUDGETS, FAILURE_PHASE, build_pick_place_chart
from .services import CellServices

__all__ = ["BUDGETS", "FAILURE_PHASE", "CellContext", "CellServices", "build_pick_place_chart"]
