"""Chart export: Mermaid `stateDiagram-v2` and Graphviz DOT, nested, active states highlighted."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from pickfsm.engine.state import Kind

if TYPE_CHECKING:
    from pickfsm.engine.model import Chart, CompiledTransition, Node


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


# A nested diagram is written without recursion (a chart may be 1,000 levels deep):
# each node expands into the lines and child nodes of its block, in order.
def _unfold(root: Node, expand: Callable[[Node, str], list[str | tuple[Node, str]]]) -> list[str]:
    lines: list[str] = []
    stack: list[str | tuple[Node, str]] = [(root, "    ")]
    while stack:
        item = stack.pop()
        if isinstance(item, str):
            lines.append(item)
        else:
            stack.extend(reversed(expand(*item)))
    return lines


def _mermaid_block(node: Node, indent: str) -> list[str | tuple[Node, str]]:
    name = _mermaid_id(node.name)
    if node.kind is Kind.PARALLEL:
        out: list[str | tuple[Node, str]] = [f"{indent}state {name} {{"]
        for i, region in enumerate(node.children):
            out.extend([f"{indent}    --"] if i else [])
            out.append((region, indent + "    "))
        return [*out, f"{indent}}}"]
    if node.kind is Kind.COMPOSITE:
        opened = node.parent is not None
        inner = indent + "    " if opened else indent
        out = [f"{indent}state {name} {{"] if opened else []
        out.extend(f"{inner}[*] --> {_mermaid_id(t.name)}" for t in node.initial_targets)
        for h in node.histories:
            out.append(f'{inner}state "{"H*" if h.deep else "H"} {h.name}" as {_mermaid_id(h.name)}')
        out.extend((child, inner) for child in node.children)
        return [*out, f"{indent}}}"] if opened else out
    # A leaf is declared inside its block, or Mermaid puts it where an edge first names it.
    return [f"{indent}{name} --> [*]" if node.is_final else f"{indent}{name}"]


def _mermaid_edges(t: CompiledTransition) -> list[str]:
    if t.source.is_region and t.source.parent is not None:
        # Mermaid's regions have no names to draw an edge from: a note on the parallel state.
        to = ", ".join(x.name for x in t.targets) or "(internal)"
        owner = _mermaid_id(t.source.parent.name)
        return [f"    note right of {owner} : region {t.source.name}: {_edge_label(t)} to {to}"]
    source = _mermaid_id(t.source.name)
    return [f"    {source} --> {_mermaid_id(x.name)} : {_edge_label(t)}" for x in t.targets or (t.source,)]


def to_mermaid(chart: Chart, active: set[str]) -> str:
    lines = ["stateDiagram-v2", *_unfold(chart.root, _mermaid_block)]
    for t in chart.transitions:
        lines.extend(_mermaid_edges(t))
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


def _dot_block(node: Node, indent: str, active: set[str]) -> list[str | tuple[Node, str]]:
    out: list[str | tuple[Node, str]] = []
    for h in node.histories:
        out.append(f'{indent}{_q(h.name)} [label="{"H*" if h.deep else "H"}", shape=circle, width=0.3];')
    for child in node.children:
        if not child.children:
            attrs = [f"label={_q(child.name)}"]
            attrs.extend(["peripheries=2"] if child.is_final else [])
            attrs.extend(['fillcolor="#f9a825"'] if child.name in active else [])
            out.append(f"{indent}{_q(child.name)} [{', '.join(attrs)}];")
            continue
        if child.kind is Kind.PARALLEL:
            kind = f"parallel, join {child.join}"
        else:
            kind = "region" if child.is_region else "composite"
        style = "dashed" if child.is_region else "rounded"
        look = (
            f'style="{style},bold"; color="#f9a825"; penwidth=2;'
            if child.name in active
            else (f'style="{style}"; color="#555555";')
        )
        out.append(f"{indent}subgraph {_q('cluster_' + child.name)} {{")
        out.append(f"{indent}    label={_q(f'{child.name} ({kind})')};")
        out.append(f"{indent}    {look}")
        out.extend([(child, indent + "    "), f"{indent}}}"])
    return out


def _dot_edges(t: CompiledTransition) -> list[str]:
    out = []
    for target in t.targets or (t.source,):
        tail, head = _anchor(t.source), _anchor(target)
        attrs = [f"label={_q(_edge_label(t))}"]
        if t.source.children:
            attrs.append(f"ltail={_q('cluster_' + t.source.name)}")
        if target.children:
            attrs.append(f"lhead={_q('cluster_' + target.name)}")
        out.append(f"    {_q(tail.name)} -> {_q(head.name)} [{', '.join(attrs)}];")
    return out


def to_dot(chart: Chart, active: set[str]) -> str:
    lines = [
        f"digraph {_q(chart.name)} {{",
        "    compound=true;",
        "    rankdir=LR;",
        '    node [shape=box, style="rounded,filled", fillcolor=white, fontname="Helvetica"];',
        '    edge [fontname="Helvetica", fontsize=10];',
        *_unfold(chart.root, lambda node, indent: _dot_block(node, indent, active)),
    ]
    if chart.root.initial_targets:
        lines.append('    "__start" [shape=point, label=""];')
        lines.extend(f'    "__start" -> {_q(_anchor(t).name)};' for t in chart.root.initial_targets)
    for t in chart.transitions:
        lines.extend(_dot_edges(t))
    lines.append("}")
    return "\n".join(lines) + "\n"
