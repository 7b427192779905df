"""Chart export: Mermaid `stateDiagram-v2` and Graphviz DOT, nested, active states highlighted."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pickfsm.engine.chart import Kind, Node

if TYPE_CHECKING:
    from pickfsm.engine.chart import Chart, CompiledTransition


def _edge_label(t: CompiledTransition) -> str:
    label = "done" if t.event == t.source.done else (t.event or "(always)")
    if t.domain is None:
        label += " (internal)"
    elif t.domain is t.source and t.source.parent is not None:
        label += " (local)"
    if t.guard is not None:
        label += f" [{getattr(t.guard, '__name__', 'guard')}]"
    if t.consumes:
        label += f" / retry {t.consumes}"
    return label


def _mermaid_id(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)


def to_mermaid(chart: Chart, active: set[str]) -> str:
    lines = ["stateDiagram-v2"]

    def block(node: Node, indent: str) -> None:
        if node.kind is Kind.PARALLEL:
            lines.append(f"{indent}state {_mermaid_id(node.name)} {{")
            for i, region in enumerate(node.children):
                if i:
                    lines.append(f"{indent}    --")
                block(region, indent + "    ")
            lines.append(f"{indent}}}")
            return
        if node.kind is Kind.COMPOSITE:
            opened = node.parent is not None
            inner = indent + "    " if opened else indent
            if opened:
                lines.append(f"{indent}state {_mermaid_id(node.name)} {{")
            for target in node.initial_targets:
                lines.append(f"{inner}[*] --> {_mermaid_id(target.name)}")
            for h in node.histories:
                mark = "H*" if h.deep else "H"
                lines.append(f'{inner}state "{mark} {h.name}" as {_mermaid_id(h.name)}')
            for child in node.children:
                block(child, inner)
            if opened:
                lines.append(f"{indent}}}")
            return
        if node.is_final:
            lines.append(f"{indent}{_mermaid_id(node.name)} --> [*]")
        else:
            # Declared inside its block, or Mermaid puts it where an edge first names it.
            lines.append(f"{indent}{_mermaid_id(node.name)}")

    block(chart.root, "    ")
    for t in chart.transitions:
        if t.source.is_region:
            # Mermaid's regions have no names to draw an edge from: a note on the parallel state.
            to = ", ".join(x.name for x in t.targets) or "(internal)"
            owner = _mermaid_id(t.source.parent.name)  # type: ignore[union-attr]
            lines.append(f"    note right of {owner} : region {t.source.name}: {_edge_label(t)} to {to}")
            continue
        for target in t.targets or (t.source,):
            lines.append(f"    {_mermaid_id(t.source.name)} --> {_mermaid_id(target.name)} : {_edge_label(t)}")
    lines.append("    classDef active fill:#f9a825,stroke:#333,stroke-width:2px")
    shown = [_mermaid_id(n) for n in chart.state_names() if n in active and n != chart.name]
    if shown:
        lines.append(f"    class {','.join(shown)} active")
    return "\n".join(lines) + "\n"


def _q(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _anchor(node: Node) -> Node:
    """The node an edge to/from a cluster is drawn at (DOT edges join nodes, not clusters)."""
    while node.children:
        node = node.initial_targets[0] if node.initial_targets else node.children[0]
    return node


def to_dot(chart: Chart, active: set[str]) -> str:
    lines = [
        f"digraph {_q(chart.name)} {{",
        "    compound=true;",
        "    rankdir=LR;",
        '    node [shape=box, style="rounded,filled", fillcolor=white, fontname="Helvetica"];',
        '    edge [fontname="Helvetica", fontsize=10];',
    ]

    def block(node: Node, indent: str) -> None:
        for h in node.histories:
            mark = "H*" if h.deep else "H"
            lines.append(f'{indent}{_q(h.name)} [label="{mark}", shape=circle, width=0.3];')
        for child in node.children:
            if child.children:
                kind = (
                    f"parallel, join {child.join}"
                    if child.kind is Kind.PARALLEL
                    else ("region" if child.is_region else "composite")
                )
                lines.append(f"{indent}subgraph {_q('cluster_' + child.name)} {{")
                lines.append(f"{indent}    label={_q(f'{child.name} ({kind})')};")
                style = "dashed" if child.is_region else "rounded"
                if child.name in active:
                    lines.append(f'{indent}    style="{style},bold"; color="#f9a825"; penwidth=2;')
                else:
                    lines.append(f'{indent}    style="{style}"; color="#555555";')
                block(child, indent + "    ")
                lines.append(f"{indent}}}")
            else:
                attrs = [f"label={_q(child.name)}"]
                if child.is_final:
                    attrs.append("peripheries=2")
                if child.name in active:
                    attrs.append('fillcolor="#f9a825"')
                lines.append(f"{indent}{_q(child.name)} [{', '.join(attrs)}];")

    block(chart.root, "    ")
    if chart.root.initial_targets:
        lines.append('    "__start" [shape=point, label=""];')
        for target in chart.root.initial_targets:
            lines.append(f"    \"__start\" -> {_q(_anchor(target).name)};")
    for t in chart.transitions:
        for target in t.targets or (t.source,):
            tail, head = _anchor(t.source), _anchor(target)
            attrs = [f"label={_q(_edge_label(t))}"]
            if t.source.children:
                attrs.append(f"ltail={_q('cluster_' + t.source.name)}")
            if target.children:
                attrs.append(f"lhead={_q('cluster_' + target.name)}")
            lines.append(f"    {_q(tail.name)} -> {_q(head.name)} [{', '.join(attrs)}];")
    lines.append("}")
    return "\n".join(lines) + "\n"
