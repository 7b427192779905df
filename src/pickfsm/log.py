"""Structured logging of transitions with structlog: one event per transition.

Loggers are made per run (no global structlog configuration), bound to the
mission name; JSON lines when the stream is not a terminal. When logging is
off no listener is attached, so the machine formats nothing.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, TextIO

import structlog

from pickfsm.engine import Chart, TransitionRecord


def make_logger(stream: TextIO | None = None, fmt: str = "auto", **bind: Any) -> Any:
    stream = stream or sys.stderr
    if fmt == "auto":
        fmt = "console" if getattr(stream, "isatty", lambda: False)() else "json"
    renderer: Any = (
        structlog.dev.ConsoleRenderer(colors=False)
        if fmt == "console"
        else structlog.processors.JSONRenderer(sort_keys=True)
    )
    logger = structlog.wrap_logger(
        structlog.PrintLogger(file=stream),
        # structlog's message key is "event"; ours carries the chart event's name.
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.EventRenamer("msg", replace_by="_event"),
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(20),
    )
    return logger.bind(**bind)


def transition_listener(logger: Any, chart: Chart) -> Callable[[TransitionRecord], None]:
    paths = {n.name: n.path for n in chart.nodes}

    def log(rec: TransitionRecord) -> None:
        logger.info(
            "transition",
            t=round(rec.t, 6),
            state=paths.get(rec.target, rec.target),
            reason=rec.reason,
            _event=rec.event,
            **{"from": rec.source, "to": rec.target},
        )

    return log
