"""The chart is checked when it is built: every problem is one readable line."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from pickfsm.engine import ChartBuilder, ChartError, State, Transition, action, guard, keys


@dataclass
class Ctx:
    count: int = 0
    label: str = ""


class Raises(State):
    def __init__(self, *outcomes: str, reads=keys(), writes=keys()):
        self.outcomes = outcomes
        self.reads = reads
        self.writes = writes


def problems(b: ChartBuilder) -> list[str]:
    with pytest.raises(ChartError) as ei:
        b.build()
    err = ei.value
    assert str(err).startswith("invalid chart:\n  ")
    for line in err.problems:
        assert line in str(err)
    return err.problems


def test_unknown_target_suggests_the_closest_name():
    b = ChartBuilder("Root")
    b.state("Grasp", Raises("contact"), on={"contact": "Vrify"})
    b.state("Verify")
    assert "state 'Grasp': event 'contact' -> 'Vrify': no such state (did you mean 'Verify'?)" in (problems(b))


def test_unknown_target_with_nothing_close():
    b = ChartBuilder("Root")
    b.state("A", Raises("go"), on={"go": "Zzzzzzzz"})
    assert "state 'A': event 'go' -> 'Zzzzzzzz': no such state" in problems(b)


def test_duplicate_names():
    b = ChartBuilder("Root")
    b.state("Lift")
    with b.composite("Transport") as t:
        t.state("Lift")
    assert problems(b) == ["state 'Lift': name used twice (under 'Root' and 'Transport'); state names must be unique"]


def test_names_with_dots_are_refused():
    b = ChartBuilder("Root")
    b.state("a.b")
    assert problems(b) == ["state 'a.b': names must be non-empty and contain no '.'"]


def test_raised_event_that_nobody_handles():
    b = ChartBuilder("Root")
    with b.composite("Grasp", on={"contact": "Lift"}) as g:
        g.state("Close", Raises("contact", "slipped"))
    b.state("Lift")
    assert problems(b) == ["state 'Close' raises 'slipped' but neither it nor an enclosing state handles it"]


def test_unhandled_timeout_and_unhandled_done():
    b = ChartBuilder("Root")
    b.state("Wait", timeout=1.0)
    with b.composite("Job") as j:
        j.final("End")
    ps = problems(b)
    assert "state 'Wait' raises 'timeout' but neither it nor an enclosing state handles it" in ps
    assert (
        "state 'Job' raises 'done.Job' when it completes, but no state handles it (give 'Job' on={'done': ...})"
    ) in ps


def test_transition_that_can_never_fire():
    b = ChartBuilder("Root", events=("start",))
    b.state("A", on={"start": "B", "contact": "B"})
    b.state("B")
    assert problems(b) == [
        "state 'A': transition on 'contact' can never fire: no state inside it raises "
        "'contact' and it is not an external event"
    ]


def test_event_raised_by_a_sibling_does_not_bubble_sideways():
    b = ChartBuilder("Root")
    b.state("A", Raises("go"), on={"go": "B"})
    b.state("B", on={"go": "A"})
    assert problems(b) == [
        "state 'B': transition on 'go' can never fire: no state inside it raises 'go' and it is not an external event"
    ]


def test_unreachable_state():
    b = ChartBuilder("Root", events=("go",))
    b.state("A", on={"go": "B"})
    b.state("B")
    b.state("Orphan")
    assert problems(b) == [
        "state 'Orphan' is unreachable: no transition from a reachable state enters it and it is not an initial state"
    ]


def test_undeclared_context_key_with_suggestion():
    b = ChartBuilder("Root", context=Ctx)
    b.state("A", Raises(reads=keys("cuont"), writes=keys("nothing_like_it")))
    ps = problems(b)
    assert "state 'A' reads undeclared key 'cuont' (did you mean 'count'?)" in ps
    assert "state 'A' writes undeclared key 'nothing_like_it'" in ps


def test_undeclared_keys_of_guards_and_actions():
    @guard("cnt")
    def ready(ctx):
        return True

    @action(writes=["lable"])
    def name_it(ctx):
        pass

    b = ChartBuilder("Root", context=Ctx, events=("go",))
    b.state("A", on={"go": Transition("B", guard=ready, action=name_it)})
    b.state("B")
    ps = problems(b)
    assert "A --go--> B guard 'ready' reads undeclared key 'cnt' (did you mean 'count'?)" in ps
    assert "A --go--> B action 'name_it' writes undeclared key 'lable' (did you mean 'label'?)" in ps


def test_declared_key_type_must_match_the_schema():
    b = ChartBuilder("Root", context=Ctx)
    b.state("A", Raises(reads=keys(count=str)))
    b.state("B", Raises(writes=keys(count=float)))  # a float is not an int
    b.state("C", Raises(reads=keys(count=float)))  # an int is a fine float to read
    ps = [p for p in problems(b) if "unreachable" not in p]
    assert ps == [
        "state 'A' reads key 'count' as str, but the context declares it as int",
        "state 'B' writes key 'count' as float, but the context declares it as int",
    ]


def test_composite_with_no_children():
    b = ChartBuilder("Root")
    with b.composite("Empty"):
        pass
    assert "state 'Empty': composite with no children" in problems(b)


def test_parallel_with_no_regions():
    b = ChartBuilder("Root")
    with b.parallel("Nothing"):
        pass
    assert "state 'Nothing': parallel state with no regions" in problems(b)


def test_bad_initial():
    b = ChartBuilder("Root", events=("go",))
    with b.composite("Grasp", initial="Clsoe") as g:
        g.state("Close", on={"go": "Verify"})
        g.state("Verify")
    assert "state 'Grasp': initial -> 'Clsoe': no such state (did you mean 'Close'?)" in (problems(b))


def test_undeclared_budget():
    b = ChartBuilder("Root", events=("fail", "ok"))
    b.budget("regrasp", 3)
    b.state("A", on={"fail": Transition("A", consumes="regrsp"), "ok": Transition("A", resets=("x",))})
    ps = problems(b)
    assert "state 'A': event 'fail': retry budget 'regrsp' is not declared (ChartBuilder.budget)" in ps
    assert "state 'A': event 'ok': retry budget 'x' is not declared (ChartBuilder.budget)" in ps


@pytest.mark.parametrize("timeout", [0, -1.5])
def test_non_positive_timeout(timeout):
    b = ChartBuilder("Root")
    b.state("A", timeout=timeout, on={"timeout": "A"})
    assert problems(b) == [f"state 'A': timeout must be > 0 s, got {timeout}"]


def test_final_state_cannot_have_transitions():
    b = ChartBuilder("Root", events=("again",))
    b.state("A", on={"again": "Done"})
    with pytest.raises(TypeError):
        b.final("Done", on={"again": "A"})  # type: ignore[call-arg]
    b.final("Done")
    # The builder offers no way to add them; the compiler refuses them anyway.
    b._all[-1].on["again"] = [Transition("A")]
    assert "state 'Done': a final state cannot have transitions" in problems(b)


def test_root_cannot_be_a_target():
    b = ChartBuilder("Root", events=("go",))
    b.state("A", on={"go": "Root"})
    assert "state 'A': event 'go' -> 'Root': the root cannot be a target" in problems(b)


def test_every_problem_is_reported_at_once():
    b = ChartBuilder("Root", context=Ctx)
    b.state("A", Raises("go", reads=keys("nope")), on={"go": "Nowhere"}, timeout=-1)
    ps = problems(b)
    assert len(ps) >= 3
    assert any("timeout must be > 0" in p for p in ps)
    assert any("'Nowhere': no such state" in p for p in ps)
    assert any("undeclared key 'nope'" in p for p in ps)


def test_a_valid_chart_builds():
    b = ChartBuilder("Root", context=Ctx, events=("go",))
    b.state("A", Raises(reads=keys(count=int, label=str)), on={"go": "B"})
    b.final("B")
    chart = b.build()
    assert chart.state_names() == ["Root", "A", "B"]
    assert chart.name == "Root"
