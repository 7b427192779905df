"""Snapshots: configuration, timers and context as JSON; restore with or without re-entry."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
import pytest
from pydantic import PlainSerializer, PlainValidator

from pickfsm.engine import (
    ChartBuilder,
    Machine,
    ManualClock,
    SnapshotError,
    Transition,
    action,
    transient,
)

from enginekit import Recorder, check_configuration

Vector = Annotated[
    np.ndarray,
    PlainValidator(lambda v: np.asarray(v, dtype=np.float64)),
    PlainSerializer(lambda a: a.tolist()),
]


@dataclass(frozen=True)
class Target:
    label: str
    position: Vector
    score: float = 0.0


@dataclass
class Ctx:
    picks: int = 0
    target: Target | None = None
    history: list[str] = field(default_factory=list)
    image: np.ndarray | None = transient(None)


@action(reads=["picks", "history"], writes=["picks", "target", "image"])
def choose(ctx):
    ctx.picks = ctx.picks + 1
    ctx.history.append(f"pick{ctx.picks}")
    ctx.target = Target("bolt", np.array([0.1, -0.2, 0.3]), 0.9)
    ctx.image = np.zeros((4, 4, 3), np.uint8)


def chart_and_recorder():
    rec = Recorder()
    b = ChartBuilder("Cell", context=Ctx, events=("pick", "moved"))
    b.state("Survey", rec("Survey"), on={"pick": Transition("Approach", action=choose)})
    with b.parallel("Approach", rec("Approach"), on={"moved": "Survey"}) as p:
        with p.region("Monitor") as r:
            r.state("Watch", rec("Watch"), timeout=5.0, on={"timeout": "Lost"})
            r.final("Lost")
        with p.region("Motion") as r:
            with r.composite("Move", rec("Move")) as mv:
                mv.state("Descend", rec("Descend"))
    b.abort("Aborted")
    return b.build(), rec


def running_machine():
    chart, rec = chart_and_recorder()
    clock = ManualClock(100.0)
    m = Machine(chart, clock=clock).start()
    m.send("pick")
    clock.advance(2.0)
    m.tick()
    return chart, rec, clock, m


def test_snapshot_is_json_and_leaves_out_transient_keys():
    _, _, _, m = running_machine()
    snap = m.snapshot()
    assert json.loads(m.snapshot_json()) == snap
    assert snap["format"] == "pickfsm.snapshot/2" and snap["chart"] == "Cell"
    assert snap["active"] == ["Cell", "Approach", "Monitor", "Watch", "Motion", "Move", "Descend"]
    assert snap["time"] == 102.0
    assert snap["timers_left"] == {"Watch": 3.0}
    assert snap["time_in_state"]["Watch"] == 2.0
    assert snap["context"] == {
        "picks": 1,
        "target": {"label": "bolt", "position": [0.1, -0.2, 0.3], "score": 0.9},
        "history": ["pick1"],
        "retries": {},
    }
    assert "image" not in snap["context"]


def test_restore_with_reentry_runs_entry_actions_and_restarts_timers():
    chart, rec, _, m = running_machine()
    text = m.snapshot_json()
    rec.take()
    clock = ManualClock(500.0)
    r = Machine.restore(chart, text, clock=clock)
    assert r.configuration == m.configuration
    check_configuration(r)
    assert rec.take() == [
        ("entry", "Approach"),
        ("entry", "Watch"),
        ("entry", "Move"),
        ("entry", "Descend"),
    ]
    target = r.context["target"]
    assert isinstance(target, Target) and target.label == "bolt" and target.score == 0.9
    assert isinstance(target.position, np.ndarray)
    np.testing.assert_array_equal(target.position, [0.1, -0.2, 0.3])
    assert r.context["history"] == ["pick1"] and r.context["picks"] == 1
    assert r.context["image"] is None  # transient: back to its default
    clock.advance(4.9)
    r.tick()
    assert r.is_active("Watch"), "re-entry restarted the 5 s timer"
    clock.advance(0.1)
    r.tick()
    assert r.is_active("Lost")


def test_restore_without_reentry_restores_flags_and_timers():
    chart, rec, _, m = running_machine()
    snap = m.snapshot()
    rec.take()
    clock = ManualClock(0.0)
    r = Machine.restore(chart, snap, clock=clock, reenter=False)
    assert rec.take() == []
    assert r.configuration == m.configuration
    assert r.active_leaves == ("Watch", "Descend")
    assert r.time_in_state("Watch") == pytest.approx(2.0)
    clock.advance(2.9)
    r.tick()
    assert r.is_active("Watch")
    clock.advance(0.1)
    r.tick()
    assert r.is_active("Lost"), "3 s were left on Watch's timer"
    # The restored machine carries on as usual.
    r.send("moved")
    assert r.active_leaves == ("Survey",)
    r.send("pick")
    assert r.context["picks"] == 2 and r.context["history"] == ["pick1", "pick2"]


def test_restored_snapshot_round_trips():
    chart, _, _, m = running_machine()
    r = Machine.restore(chart, m.snapshot_json(), clock=ManualClock(102.0), reenter=False)
    a, b = m.snapshot(), r.snapshot()
    assert a == b


def test_snapshot_of_a_finished_machine():
    rec = Recorder()
    b = ChartBuilder("Cell")
    b.state("Work", rec("Work", fail=("tick",)))
    b.abort("Aborted")
    chart = b.build()
    m = Machine(chart, clock=ManualClock()).start()
    m.tick()
    assert m.final_state == "Aborted"
    snap = m.snapshot()
    assert snap["finished"] == "Aborted" and snap["active"] == ["Cell", "Aborted"]
    r = Machine.restore(chart, snap, clock=ManualClock(), reenter=False)
    assert r.finished and r.final_state == "Aborted"
    r2 = Machine.restore(chart, snap, clock=ManualClock())
    assert r2.final_state == "Aborted", "re-entering a final state ends the run again"


def test_snapshot_from_a_different_chart_is_refused():
    _, _, _, m = running_machine()
    b = ChartBuilder("Cell", context=Ctx)
    b.state("Survey")
    other = b.build()
    with pytest.raises(SnapshotError, match="snapshot was taken from a different chart"):
        Machine.restore(other, m.snapshot_json(), clock=ManualClock())


def test_malformed_snapshots_are_refused():
    chart, _, _, m = running_machine()
    good = m.snapshot()
    with pytest.raises(SnapshotError, match="not a pickfsm snapshot"):
        Machine.restore(chart, {**good, "format": "x"}, clock=ManualClock())
    with pytest.raises(SnapshotError, match="'bogus' is not in the schema"):
        Machine.restore(chart, {**good, "context": {"bogus": 1}}, clock=ManualClock())
    with pytest.raises(SnapshotError, match="snapshot context key 'picks'"):
        Machine.restore(chart, {**good, "context": {"picks": "many"}}, clock=ManualClock())
    with pytest.raises(SnapshotError, match="composite 'Move' needs one active child"):
        bad = [a for a in good["active"] if a != "Descend"]
        Machine.restore(chart, {**good, "active": bad}, clock=ManualClock())
    with pytest.raises(SnapshotError, match="parallel 'Approach' needs all regions"):
        bad = [a for a in good["active"] if a not in ("Motion", "Move", "Descend")]
        Machine.restore(chart, {**good, "active": bad}, clock=ManualClock())
    with pytest.raises(SnapshotError, match="a state this chart does not have"):
        Machine.restore(chart, {**good, "active": [*good["active"], "Ghost"]}, clock=ManualClock())
