"""The stepping order of a checked scenario: a topological order of the direct-feedthrough
graph (:func:`stepping_order`), its algebraic loops spelled out, and the scenario's
``no_feedthrough`` declarations (:func:`without_feedthrough`)."""
from __future__ import annotations

from dataclasses import replace


def without_feedthrough(iface, outputs, lenient=False):
    """``iface`` with ``outputs`` (``"*"``: all) depending on no input, where the FMU declares
    no dependencies for them; ``(iface, problem or None, note or None)``.  ``lenient`` (a
    comparison's declaration, meant for the variants that declare nothing): outputs whose
    dependencies the FMU declares keep them, and the note says so, instead of a problem."""
    names = iface.names("output")
    chosen = names if "*" in outputs else list(outputs)
    unknown = [o for o in chosen if o not in names]
    if unknown and not lenient:
        return iface, (f"{iface.model_name} has no output {', '.join(map(repr, unknown))} "
                       f"(outputs: {', '.join(names)})"), None
    variables = dict(iface.variables)
    kept = []
    for o in chosen:
        var = variables.get(o)
        if var is None:
            continue
        if var.declared and var.depends:
            if not lenient:
                return iface, (f"{iface.model_name} declares that {o} depends on "
                               f"{', '.join(var.depends)}: no_feedthrough cannot undo what an "
                               "FMU declares"), None
            kept.append(o)
            continue
        variables[o] = replace(var, depends=(), declared=True)
    note = None
    if kept or (lenient and unknown):
        note = (f"{iface.model_name} declares its outputs' dependencies, so the comparison's "
                f"no_feedthrough does not apply to {', '.join(kept + unknown)}")
    return replace(iface, variables=variables), None, note


def stepping_order(scenario, interfaces, connections, err) -> list:
    """Gauss-Seidel order: a topological order of the direct-feedthrough graph, ties broken
    by the order of the blocks in the file.  Reports algebraic loops with the cycle spelled out;
    a loop (or a cycle of blocks) that exists only because FMUs declare no output dependencies
    names those FMUs, every output of theirs that closes one, and the ways out.  Under Jacobi
    every input reads the previous step's outputs, so a loop is no obstacle: the order (the
    blocks' initialization order) is then the file's, where the graph has one.
    """
    names = [b.name for b in scenario.blocks if b.name in interfaces]
    jacobi = scenario.experiment.algorithm == "jacobi"
    cycle = _port_cycle(names, interfaces, connections)
    if cycle and jacobi:
        return names
    if not cycle:
        order, blocks = _block_order(names, interfaces, connections)
        if order is not None or jacobi:
            return order if order is not None else names
        text = " -> ".join(f"{a} ({c})" for a, c in blocks)
        what = ("no Gauss-Seidel order exists: these blocks feed each other's "
                f"direct-feedthrough inputs: {text}")
    else:
        text = " -> ".join(f"{b}.{p}" for b, p in cycle)
        what = f"algebraic loop (every step of it is direct feedthrough): {text}"
    assumed = _assumed_outputs(names, interfaces, connections)
    if assumed:
        _assumed_error(scenario, interfaces, assumed, text, err)
    else:
        err(cycle[0][0] if cycle else blocks[0][0], what)
    return []


def _affected(names, interfaces) -> dict:
    """``{(block, input): [(block, output), ...]}``: the outputs depending on each input
    directly."""
    affected = {}
    for name in names:
        for port, var in interfaces[name].variables.items():
            if var.causality == "output":
                for d in var.depends:
                    affected.setdefault((name, d), []).append((name, port))
    return affected


def _port_cycle(names, interfaces, connections):
    """A loop of the port-level graph (source output -> target input -> target outputs
    depending on it), or None."""
    affected = _affected(names, interfaces)
    feeds = {}
    for c in connections:
        feeds.setdefault((c.src, c.src_port), []).append((c.dst, c.dst_port))

    def successors(node):
        block, port = node
        if interfaces[block].variables[port].causality == "output":
            return feeds.get(node, [])
        return affected.get(node, [])

    return find_cycle([(n, p) for n in names for p in interfaces[n].variables
                       if interfaces[n].variables[p].causality in ("input", "output")],
                      successors)


def _block_order(names, interfaces, connections):
    """``(order, None)``: the blocks in order, a before b where an output of a feeds an input
    of b that an output of b depends on directly; or ``(None, cycle)`` where no order exists:
    ``[(block, connection into the next), ...]``."""
    affected = _affected(names, interfaces)
    before = {n: set() for n in names}
    via = {}
    for c in connections:
        if affected.get((c.dst, c.dst_port)) and c.src != c.dst:
            before[c.dst].add(c.src)
            via.setdefault((c.src, c.dst), c)
    order, done = [], set()
    while len(order) < len(names):
        ready = [n for n in names if n not in done and before[n] <= done]
        if not ready:
            rest = [n for n in names if n not in done]
            cyc = find_cycle(rest, lambda n: [m for m in rest if n in before[m]])
            return None, [(a, via[(a, b)]) for a, b in zip(cyc, cyc[1:])]
        order.append(ready[0])
        done.add(ready[0])
    return order, None


def _assumed_outputs(names, interfaces, connections) -> dict:
    """``{block: [output, ...]}``: every output whose assumed (undeclared) dependencies close
    a loop or a cycle of blocks, found by cutting them until the blocks have an order; empty
    where declared dependencies alone close one (no declaration can break it)."""
    cut = {name: dict(interfaces[name].variables) for name in names}
    found: dict = {}
    while True:
        views = {n: replace(interfaces[n], variables=cut[n]) for n in names}
        cycle = _port_cycle(names, views, connections)
        if cycle:
            outs = [(b, p) for b, p in cycle if views[b].variables[p].causality == "output"]
        else:
            order, blocks = _block_order(names, views, connections)
            if order is not None:
                return found
            outs = [(c.dst, o) for _, c in blocks
                    for _, o in _affected(names, views).get((c.dst, c.dst_port), ())]
        outs = [(b, p) for b, p in outs if not views[b].variables[p].declared]
        if not outs:
            return {}
        for b, p in outs:
            if p not in found.setdefault(b, []):
                found[b].append(p)
            cut[b][p] = replace(cut[b][p], depends=(), declared=True)


def _assumed_error(scenario, interfaces, assumed, text, err):
    who = ", ".join(f"{interfaces[b].model_name} (block {b})" for b in assumed)
    example = next(iter(assumed))
    flags = " ".join(f"--no-feedthrough {b}={','.join(o)}" for b, o in assumed.items())
    tables = "; ".join(f"[blocks.{b}] no_feedthrough = ["
                       + ", ".join(f'"{p}"' for p in o) + "]" for b, o in assumed.items())
    standards = " and ".join(sorted({f"FMI {interfaces[b].fmi_version[:1]}.0" for b in assumed}))
    err(example, f"algebraic loop only because {who} declares no output dependencies "
        f"({standards} then has every output depend on every input): " + text + "; run with "
        "--algorithm jacobi, or say which outputs do not depend on its inputs directly (these "
        f"{sum(map(len, assumed.values()))} stand in the way of a stepping order): in the "
        f"scenario, {tables} (or "
        f"[\"*\"]), or on the command line, {flags}",
        origin=scenario.origins.get((example,)))


def find_cycle(nodes, successors):
    """A cycle (first node repeated at the end) in the graph, or ``None``; iterative DFS."""
    color = {n: 0 for n in nodes}
    for root in nodes:
        if color[root]:
            continue
        stack = [(root, iter(successors(root)))]
        path = [root]
        color[root] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                stack.pop()
                path.pop()
                color[node] = 2
            elif color.get(nxt, 2) == 1:
                return path[path.index(nxt):] + [nxt]
            elif color.get(nxt) == 0:
                color[nxt] = 1
                path.append(nxt)
                stack.append((nxt, iter(successors(nxt))))
    return None