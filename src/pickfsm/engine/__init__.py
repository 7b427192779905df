"""A hierarchical state machine engine with UML-statechart semantics.

Usable on its own; pickfsm's pick-and-place mission is one chart built with it.
"""

from pickfsm.engine.chart import ALWAYS, DONE, TIMEOUT, Chart, ChartBuilder, ChartError, Kind, done_event
from pickfsm.engine.clock import ManualClock
from pickfsm.engine.context import ContextError, ContextView, transient
from pickfsm.engine.machine import (
    DroppedEvent,
    LivelockError,
    Machine,
    MachineFault,
    SnapshotError,
    TransitionRecord,
    UnknownEventError,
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
    "ALWAYS",
    "DONE",
    "TIMEOUT",
    "Action",
    "Chart",
    "ChartBuilder",
    "ChartError",
    "ContextError",
    "ContextView",
    "DroppedEvent",
    "Event",
    "EventLike",
    "Guard",
    "Kind",
    "LivelockError",
    "Machine",
    "MachineFault",
    "ManualClock",
    "Passive",
    "SnapshotError",
    "State",
    "Transition",
    "TransitionRecord",
    "UnknownEventError",
    "action",
    "done_event",
    "guard",
    "keys",
    "transient",
]
