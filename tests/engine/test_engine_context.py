"""The typed context: per-state views with declared keys, type-checked writes."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from pickfsm.engine import (
    ChartBuilder,
    ContextError,
    Machine,
    MachineFault,
    ManualClock,
    State,
    Transition,
    action,
    keys,
)


@dataclass
class Ctx:
    count: int = 0
    force_n: float = 1.0
    label: str | None = None
    secret: str = "hidden"
    samples: list[float] = field(default_factory=list)


class Probe(State):
    """Runs `fn(ctx)` in on_entry and keeps what it returned."""

    def __init__(self, fn, reads=keys(), writes=keys()):
        self.fn = fn
        self.reads = reads
        self.writes = writes

    def on_entry(self, ctx):
        self.fn(ctx)


def run_probe(fn, *, reads=keys(), writes=keys(), initial=None, abort=False):
    b = ChartBuilder("Root", context=Ctx)
    b.state("Probe", Probe(fn, reads, writes))
    if abort:
        b.abort("Aborted")
    return Machine(b.build(), clock=ManualClock(), initial=initial).start()


def test_declared_keys_read_and_write_through_the_view():
    def fn(ctx):
        ctx.count = ctx.count + 1
        ctx.force_n = 2  # an int is a fine float
        ctx.force_n = np.float32(2.5)
        ctx.label = None
        ctx.label = "bolt"
        ctx.samples.append(ctx.now)

    m = run_probe(fn, reads=keys("samples"), writes=keys("count", "force_n", "label"), initial={"count": 41})
    assert m.context["count"] == 42
    assert m.context["force_n"] == 2.5
    assert m.context["label"] == "bolt"
    assert m.context["samples"] == [0.0]


def test_undeclared_read_names_the_state_and_the_key():
    m = run_probe(lambda ctx: ctx.secret, reads=keys("count"), abort=True)
    assert m.final_state == "Aborted"
    assert len(m.faults) == 1
    msg = m.faults[0]
    assert msg.startswith("ContextError in Probe.on_entry: Probe: context key 'secret' is not declared")
    assert "add it to the reads/writes of Probe" in msg


def test_undeclared_read_without_abort_is_a_machine_fault_caused_by_context_error():
    with pytest.raises(MachineFault) as ei:
        run_probe(lambda ctx: ctx.secret)
    assert isinstance(ei.value.__cause__, ContextError)
    assert "Probe: context key 'secret' is not declared" in str(ei.value.__cause__)


def test_wrong_type_write_is_refused():
    def fn(ctx):
        ctx.count = "three"

    with pytest.raises(MachineFault) as ei:
        run_probe(fn, writes=keys("count"))
    assert str(ei.value.__cause__) == "Probe: context key 'count' expects int, got str"


def test_float_key_refuses_a_string_and_optional_key_refuses_an_int():
    errors = []

    def fn(ctx):
        for key, value in (("force_n", "1.0"), ("label", 3)):
            try:
                setattr(ctx, key, value)
            except ContextError as exc:
                errors.append(str(exc))

    m = run_probe(fn, writes=keys("force_n", "label"))
    assert errors == [
        "Probe: context key 'force_n' expects float, got str",
        "Probe: context key 'label' expects str | None, got int",
    ]
    assert m.context["force_n"] == 1.0 and m.context["label"] is None


def test_read_only_key_write_is_refused():
    def fn(ctx):
        ctx.count = 5

    with pytest.raises(MachineFault) as ei:
        run_probe(fn, reads=keys("count"))
    assert str(ei.value.__cause__) == "Probe: context key 'count' is declared read-only"


def test_write_of_an_undeclared_key_is_refused():
    def fn(ctx):
        ctx.secret = "leak"

    with pytest.raises(MachineFault) as ei:
        run_probe(fn, reads=keys("count"))
    assert "Probe: context key 'secret' is not declared writable" in str(ei.value.__cause__)


def test_action_view_has_only_its_declared_keys():
    @action(reads=["count"])
    def peek(ctx):
        _ = ctx.secret

    b = ChartBuilder("Root", context=Ctx, events=("go",))
    b.state("A", on={"go": Transition("B", action=peek)})
    b.state("B")
    b.abort("Aborted")
    m = Machine(b.build(), clock=ManualClock()).start()
    m.send("go")
    assert m.final_state == "Aborted"
    assert "A[go].action: context key 'secret' is not declared" in m.faults[0]


def test_initial_context_is_type_checked():
    b = ChartBuilder("Root", context=Ctx)
    b.state("A")
    chart = b.build()
    with pytest.raises(ContextError, match="initial context: key 'count' expects"):
        Machine(chart, clock=ManualClock(), initial={"count": "1"})
    with pytest.raises(ContextError, match=r"initial context: unknown keys \['cuont'\]"):
        Machine(chart, clock=ManualClock(), initial={"cuont": 1})


def test_key_without_default_must_be_given():
    @dataclass
    class Needs:
        target: str

    b = ChartBuilder("Root", context=Needs)
    b.state("A")
    chart = b.build()
    with pytest.raises(ContextError, match="Needs.target has no default"):
        Machine(chart, clock=ManualClock())
    m = Machine(chart, clock=ManualClock(), initial={"target": "bolt"})
    assert m.context["target"] == "bolt"


def test_context_is_read_only_from_outside_and_mutable_defaults_are_per_machine():
    b = ChartBuilder("Root", context=Ctx)
    b.state("A")
    chart = b.build()
    m1 = Machine(chart, clock=ManualClock())
    m2 = Machine(chart, clock=ManualClock())
    with pytest.raises(TypeError):
        m1.context["count"] = 3  # type: ignore[index]
    assert m1.context["samples"] is not m2.context["samples"]


def test_retries_is_reserved():
    @dataclass
    class Bad:
        retries: int = 0

    b = ChartBuilder("Root", context=Bad)
    b.state("A")
    with pytest.raises(Exception, match="reserved for the retry counters"):
        b.build()
