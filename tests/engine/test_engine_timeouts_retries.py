"""State timeouts (on the machine's clock) and retry budgets (counters in the context)."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from pickfsm.engine import (
    TIMEOUT,
    ChartBuilder,
    Machine,
    MachineFault,
    ManualClock,
    Transition,
    action,
    guard,
)

from enginekit import Recorder


@dataclass
class Ctx:
    timeouts: int = 0


@action(reads=["timeouts"], writes=["timeouts"])
def count_timeout(ctx):
    ctx.timeouts = ctx.timeouts + 1


def test_timeout_fires_once_at_the_deadline():
    b = ChartBuilder("Root", context=Ctx)
    b.state("Wait", timeout=2.0, on={TIMEOUT: Transition.internal(action=count_timeout)})
    clock = ManualClock(10.0)
    m = Machine(b.build(), clock=clock).start()
    clock.advance(1.999)
    m.tick()
    assert m.context["timeouts"] == 0
    clock.set(12.0)
    m.tick()
    assert m.context["timeouts"] == 1
    assert m.trace[0].reason == "Wait timed out after 2.0 s" and m.trace[0].t == 12.0
    for _ in range(5):
        clock.advance(3.0)
        m.tick()
    assert m.context["timeouts"] == 1, "an internal transition does not re-arm the timer"


def test_timeout_fires_after_a_late_tick_with_a_custom_event_name():
    b = ChartBuilder("Root")
    b.state("Wait", timeout=0.5, timeout_event="too_slow", on={"too_slow": "Late"})
    b.state("Late")
    clock = ManualClock()
    m = Machine(b.build(), clock=clock).start()
    clock.advance(7.0)
    m.tick()
    assert m.active_leaves == ("Late",)
    assert m.trace[0].event == "too_slow"


def leave_and_return_chart():
    b = ChartBuilder("Root", events=("leave", "back"))
    b.state("Wait", timeout=2.0, on={"timeout": "Expired", "leave": "Away"})
    b.state("Away", on={"back": "Wait"})
    b.state("Expired")
    return b.build()


def test_leaving_the_state_cancels_its_timeout():
    clock = ManualClock()
    m = Machine(leave_and_return_chart(), clock=clock).start()
    clock.advance(1.0)
    m.send("leave")
    clock.advance(5.0)
    m.tick()
    assert m.active_leaves == ("Away",)
    assert [r.event for r in m.trace] == ["leave"]


def test_reentry_restarts_the_timeout():
    clock = ManualClock()
    m = Machine(leave_and_return_chart(), clock=clock).start()
    clock.advance(1.5)
    m.send("leave")
    m.send("back")  # re-entered at t=1.5: deadline 3.5
    clock.set(2.0)
    m.tick()
    assert m.active_leaves == ("Wait",)
    assert m.time_in_state("Wait") == pytest.approx(0.5)
    clock.set(3.4)
    m.tick()
    assert m.active_leaves == ("Wait",)
    clock.set(3.5)
    m.tick()
    assert m.active_leaves == ("Expired",)


def test_composite_timeout_halts_its_children():
    rec = Recorder()
    b = ChartBuilder("Root", events=("next",))
    with b.composite("Grasp", rec("Grasp"), timeout=1.0, on={"timeout": "Failed"}) as g:
        g.state("Close", rec("Close"), on={"next": "Verify"})
        g.state("Verify", rec("Verify"))
    b.state("Failed", rec("Failed"))
    clock = ManualClock()
    m = Machine(b.build(), clock=clock).start()
    clock.advance(0.6)
    m.send("next")  # moving inside Grasp keeps Grasp's timer running
    rec.take()
    clock.advance(0.4)
    m.tick()
    assert rec.take() == [
        ("halt", "Verify"),
        ("exit", "Verify"),
        ("exit", "Grasp"),
        ("entry", "Failed"),
    ]
    assert m.trace[-1].source == "Grasp"


def budget_chart(limit: int = 2):
    """Try fails -> Try again, spending `regrasp`; Place resets it; spent -> Aborted."""
    rec = Recorder()

    @guard("retries")
    def first_try(ctx):
        return ctx.retries.get("regrasp", 0) == 0

    b = ChartBuilder("Root", events=("fail", "ok", "next"))
    b.budget("regrasp", limit)
    b.state(
        "Try",
        rec("Try"),
        on={
            "fail": Transition("Try", consumes="regrasp", reason="slipped"),
            "ok": [Transition("Clean", guard=first_try), Transition("Place")],
        },
    )
    b.state("Place", on={"next": Transition("Try", resets=("regrasp",))})
    b.state("Clean", on={"next": "Try"})
    b.abort("Aborted", rec("Aborted"))
    return b.build(), rec


def test_retry_budget_counts_in_the_context_and_resets():
    chart, _ = budget_chart(2)
    m = Machine(chart, clock=ManualClock()).start()
    m.send("fail")
    m.send("fail")
    assert m.retries == {"regrasp": 2}
    assert m.context["retries"] == {"regrasp": 2}
    m.send("ok")  # guard reads the counters: not a first try
    assert m.active_leaves == ("Place",)
    m.send("next")
    assert m.retries == {"regrasp": 0}
    m.send("ok")
    assert m.active_leaves == ("Clean",)
    assert not m.finished


def test_spent_budget_goes_to_the_abort_state_naming_the_budget():
    chart, rec = budget_chart(2)
    m = Machine(chart, clock=ManualClock()).start()
    m.send("fail")
    m.send("fail")
    rec.take()
    m.send("fail")
    assert m.final_state == "Aborted"
    assert m.retries == {"regrasp": 2}
    last = m.trace[-1]
    assert (last.source, last.target, last.event) == ("Try", "Aborted", "fail")
    assert last.reason == "retry budget 'regrasp' spent (2 retries); last: slipped"
    # The safe stop halts and exits everything, then enters the abort state.
    assert rec.take() == [("halt", "Try"), ("exit", "Try"), ("entry", "Aborted")]


def test_spent_budget_without_abort_state_is_a_machine_fault():
    b = ChartBuilder("Root", events=("fail",)).budget("b", 1)
    b.state("Try", on={"fail": Transition("Try", consumes="b")})
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("fail")
    with pytest.raises(MachineFault, match=r"^retry budget 'b' spent \(1 retries\)"):
        m.send("fail")


def test_counters_are_per_machine():
    chart, _ = budget_chart(3)
    m1 = Machine(chart, clock=ManualClock()).start()
    m2 = Machine(chart, clock=ManualClock()).start()
    m1.send("fail")
    assert m1.retries == {"regrasp": 1} and m2.retries == {}
