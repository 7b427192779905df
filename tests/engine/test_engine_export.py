"""Mermaid and DOT exports: nesting mirrors the chart, active states highlighted."""

from __future__ import annotations

import re

from pickfsm.engine import ChartBuilder, Machine, ManualClock, Transition, guard


@guard()
def seen_twice(ctx):
    return True


def cell_chart():
    b = ChartBuilder("Cell", events=("go", "moved", "found", "fin"))
    b.budget("relocate", 3)
    b.state("Survey", on={"go": "Approach"})
    with b.composite("Approach", on={"moved": Transition("Relocate", consumes="relocate")}) as a:
        a.state("ToPreGrasp", on={"go": "Descend"})
        with a.composite("Descend") as d:
            d.state("Slow", on={"go": "Stop"})
            d.state("Stop", on={"fin": "Grip"})
    with b.parallel("Grip", on={"done": "Done"}) as p:
        with p.region("Close") as r:
            r.state("Closing", on={"fin": "Closed"})
            r.final("Closed")
        with p.region("Watch") as r:
            r.state("Watching", on={"fin": Transition("Seen", guard=seen_twice)})
            r.final("Seen")
    b.state("Relocate", on={"found": "Approach"})
    b.final("Done")
    return b.build()


def chart_parents(chart) -> dict[str, str]:
    return {n.name: n.parent.name for n in chart.nodes if n.parent is not None}


def mermaid_parents(text: str, root: str) -> dict[str, str]:
    """Where each state is first named, by the `state X {` blocks around it."""
    stack = [root]
    out: dict[str, str] = {}
    for raw in text.splitlines()[1:]:
        line = raw.strip()
        if m := re.fullmatch(r"state (\w+) \{", line):
            out.setdefault(m.group(1), stack[-1])
            stack.append(m.group(1))
        elif line == "}":
            stack.pop()
        elif line == "--" or line.startswith(("classDef", "class ")):
            continue
        else:
            names = re.findall(r"\b(?<!\[)(\w+)\b(?!\])", line.split(" : ")[0])
            for name in names:
                out.setdefault(name, stack[-1])
    assert stack == [root], "unbalanced blocks"
    return out


def test_mermaid_nests_composites_and_regions_like_the_chart():
    chart = cell_chart()
    text = chart.to_mermaid()
    assert text.startswith("stateDiagram-v2\n")
    assert mermaid_parents(text, "Cell") == chart_parents(chart)
    grip = text[text.index("state Grip {") :]
    assert re.search(r"state Close \{.*?\}\n\s+--\n\s+state Watch \{", grip, re.S), grip
    assert "    [*] --> Survey\n" in text
    assert "        [*] --> ToPreGrasp\n" in text  # initial child, inside its block
    assert "Closed --> [*]" in text and "Done --> [*]" in text
    assert "Approach --> Relocate : moved / retry relocate" in text
    assert "Watching --> Seen : fin [seen_twice]" in text
    assert "class " not in text.split("classDef")[1], "nothing is active in a bare chart"


def test_mermaid_highlights_the_active_configuration():
    m = Machine(cell_chart(), clock=ManualClock()).start()
    for _ in range(3):
        m.send("go")
    m.send("fin")
    assert m.active_leaves == ("Closing", "Watching")
    text = m.to_mermaid()
    last = text.strip().splitlines()[-1]
    assert last == "    class Grip,Close,Closing,Watch,Watching active"


def dot_parents(text: str, root: str) -> tuple[dict[str, str], dict[str, str]]:
    """(parent of each node and cluster, the attribute text of each)."""
    stack = [root]
    parents: dict[str, str] = {}
    attrs: dict[str, str] = {}
    for raw in text.splitlines()[1:]:
        line = raw.strip()
        if m := re.fullmatch(r'subgraph "cluster_(\w+)" \{', line):
            parents[m.group(1)] = stack[-1]
            stack.append(m.group(1))
            attrs[m.group(1)] = ""
        elif line == "}":
            stack.pop()
        elif m := re.fullmatch(r'"(\w+)" \[(.*)\];', line):
            if m.group(1) != "__start":
                parents[m.group(1)] = stack[-1]
                attrs[m.group(1)] = m.group(2)
        elif stack[-1] != root and (line.startswith(("label=", "style="))):
            attrs[stack[-1]] += line
    assert stack == [], "unbalanced braces"
    return parents, attrs


def test_dot_nests_clusters_like_the_chart_and_highlights_active_states():
    m = Machine(cell_chart(), clock=ManualClock()).start()
    m.send("go")
    m.send("go")
    text = m.to_dot()
    parents, attrs = dot_parents(text, "Cell")
    assert parents == chart_parents(m.chart)
    assert 'label="Approach (composite)"' in attrs["Approach"]
    assert 'label="Grip (parallel, join all)"' in attrs["Grip"]
    assert 'label="Close (region)"' in attrs["Close"] and 'style="dashed"' in attrs["Close"]
    assert "peripheries=2" in attrs["Closed"] and "peripheries=2" in attrs["Done"]
    active = set(m.configuration) - {"Cell"}
    assert active == {"Approach", "Descend", "Slow"}
    for name, a in attrs.items():
        lit = "#f9a825" in a
        assert lit == (name in active), (name, a)
    # Edges to and from clusters are drawn at an inner node, clipped at the cluster.
    assert '"Survey" -> "ToPreGrasp" [label="go", lhead="cluster_Approach"];' in text
    assert '"Stop" -> "Closing" [label="fin", lhead="cluster_Grip"];' in text
    assert '"Closing" -> "Done" [label="done", ltail="cluster_Grip"];' in text
    assert '"__start" -> "Survey";' in text


def test_internal_transitions_are_drawn_as_loops():
    b = ChartBuilder("Root", events=("ping",))
    b.state("A", on={"ping": Transition.internal()})
    chart = b.build()
    assert "A --> A : ping (internal)" in chart.to_mermaid()
    assert '"A" -> "A" [label="ping (internal)"];' in chart.to_dot()


def test_history_local_transitions_and_region_handlers_are_drawn():
    b = ChartBuilder("Root", events=("pause", "resume", "reset", "tick", "halt"))
    with b.composite("Work", on={"pause": "Paused", "reset": Transition("Step1", local=True)}) as w:
        w.history("WorkH", deep=True)
        w.state("Step1", on={"tick": "Step2"})
        w.state("Step2", on={"tick": "Both"})
    b.state("Paused", on={"resume": "WorkH"})
    with b.parallel("Both") as p:
        with p.region("Left", on={"halt": "Paused"}) as r:
            r.state("L1")
        with p.region("Right") as r:
            r.state("R1")
    chart = b.build()
    mermaid = chart.to_mermaid()
    assert 'state "H* WorkH" as WorkH' in mermaid
    assert "Paused --> WorkH : resume" in mermaid
    assert "Work --> Step1 : reset (local)" in mermaid
    assert "note right of Both : region Left: halt to Paused" in mermaid
    dot = chart.to_dot()
    assert '"WorkH" [label="H*", shape=circle, width=0.3];' in dot
    assert '"Paused" -> "WorkH" [label="resume"];' in dot
    assert '"L1" -> "Paused" [label="halt", ltail="cluster_Left"];' in dot
