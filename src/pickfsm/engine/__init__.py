"""A hierarchical state machine engine with UML-statechart semantics.

Usable on its own; pickfsm's pick-and-place mission is one chart built with it.
"""

from pickfsm.engine.chart import DONE, TIMEOUT, Chart, ChartBuilder, ChartError, Kind
from pickfsm.engine.clock import ManualClock
from pickfsm.engine.context import ContextError, ContextView, transient
from pickfsm.engine.machine import (
    LivelockError,
    Machine,
    MachineFault,
    SnapshotError,
    TransitionRecord,
)
from pickfsm.engine.state import (
    Action,
    Event,
    EventLike,
    Guard,
    Passive,
    State,
    Transition,
    action,
    guard,
    keys,
)

__all__ = [
    "DONE", "TIMEOUT", "Action", "Chart", "ChartBuilder", "ChartError", "ContextError",
    "ContextView", "Event", "EventLike", "Guard", "Kind", "LivelockError", "Machine", "MachineFault",
    "ManualClock", "Passive", "SnapshotError", "State", "Transition", "TransitionRecord",
    "action", "guard", "keys", "transient",
]  # fmt: skip
