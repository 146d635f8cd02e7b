"""overrides: the ``-p`` grammar of ``bev run`` / ``bev replay`` and how overrides are resolved
against what the nodes declare.

``node:param:=value`` sets one node's parameter; ``param:=value`` (no node) every node that
declares it.  Values are typed as ``ros2 param`` / ``--ros-args`` type them (YAML scalars).
:func:`resolve_overrides` makes the user's overrides explicit per node (and rejects names no node
declares) before a command adds its own defaults; :func:`recorded_defaults` merges the parameters
a recorded run saved below the user's.

Pure Python: no rclpy, no messages (a test checks).  What a node declares is read from its
``PARAMS`` table (through the registry), which needs the node module; that import happens only
when a resolution asks for it.
"""

from __future__ import annotations

from typing import Any, Dict, Iterable, List, Tuple

from bev_energy_model.errors import StartupError
from bev_energy_model.pipeline import registry

Overrides = Dict[str, Dict[str, Any]]


def parse_value(text: str) -> Any:
    """A parameter value from the command line, typed as ``ros2 param`` / ``--ros-args`` do
    (YAML scalar: true/false, integers, floats, strings)."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if value is None:
        return text
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        # a number only in the plain form (core.inputs): YAML 1.1 also reads '1_0' as 10, '1:20'
        # as 80 and '0o17' / '017' as octal, which ros2 param (YAML 1.2) does not
        from bev_energy_model.core.inputs import parse_number

        plain = text.strip()
        if parse_number(plain) is None:
            return text
        return float(plain) if isinstance(value, float) else int(plain)
    if isinstance(value, (bool, str)):
        return value
    return text


def parse_overrides(items: List[str], nodes: Iterable[str] = registry.RUN_NODES) -> Overrides:
    """``node:param:=value`` items -> {node: {param: value}}.  ``param:=value`` without a node
    applies to every node (key '*')."""
    nodes = tuple(nodes)
    out: Overrides = {}
    for item in items:
        if ':=' not in item:
            raise StartupError(f'bad parameter override {item!r}: expected node:param:=value')
        lhs, value = item.split(':=', 1)
        node, _, param = lhs.rpartition(':')
        node = node or '*'
        if node != '*' and node not in nodes:
            raise StartupError(
                f'bad parameter override {item!r}: unknown node {node!r} '
                f'(nodes: {", ".join(nodes)})'
            )
        if not param:
            raise StartupError(f'bad parameter override {item!r}: empty parameter name')
        out.setdefault(node, {})[param] = parse_value(value)
    return out


def declared_defaults(node: str) -> Dict[str, Any]:
    """{parameter: default} a node declares (plus rclpy's use_sim_time)."""
    out = {p.name: p.default for p in registry.params(node)}
    out.setdefault('use_sim_time', False)
    return out


def resolve_overrides(overrides: Overrides, nodes: Iterable[str]) -> Overrides:
    """The user's overrides made explicit per node, before a command adds its own defaults:

    * ``param:=value`` without a node (key '*') goes to every node in ``nodes`` that declares
      ``param`` (a value given for that node itself wins) - and is an error when none does;
    * a whole number given for a floating-point parameter becomes a float (``-p x:=8`` means 8.0);
    * a parameter the named node does not declare is an error.
    Returns a new dict without the '*' key."""
    nodes = list(nodes)
    decl = {n: declared_defaults(n) for n in nodes}
    out = {k: dict(v) for k, v in overrides.items() if k != '*'}
    for node, params in out.items():
        if node not in decl:
            raise StartupError(f'no node {node!r} here (nodes: {", ".join(nodes)})')
        unknown = [p for p in params if p not in decl[node]]
        if unknown:
            raise StartupError(f'node {node} has no parameter {", ".join(unknown)}')
    for param, value in overrides.get('*', {}).items():
        owners = [n for n in nodes if param in decl[n]]
        if not owners:
            raise StartupError(f'no node has a parameter {param!r} (nodes: {", ".join(nodes)})')
        for n in owners:
            out.setdefault(n, {}).setdefault(param, value)
    for node, params in out.items():
        for k, v in params.items():
            d = decl[node][k]
            if isinstance(d, float) and not isinstance(v, bool) and isinstance(v, (int, str)):
                # 8 -> 8.0; '1e3' (YAML 1.1 reads it as a string) -> 1000.0; not '1_0' or
                # non-ASCII digits (Python's float() reads those): the node refuses the string
                from bev_energy_model.core.inputs import parse_number

                try:
                    x = float(v) if isinstance(v, int) else parse_number(v.strip())
                except OverflowError:
                    raise StartupError(
                        f'{node}:{k}: {v} is out of the floating-point range'
                    ) from None
                if x is not None:
                    params[k] = x
    return out


def recorded_defaults(
    recorded: Overrides, nodes: Iterable[str], overrides: Overrides
) -> Tuple[Overrides, List[str]]:
    """The parameters a recorded run saved (``summary.json`` 'parameters'), as overrides of lower
    rank than the user's: only for ``nodes`` (the ones this command creates), only parameters
    they still declare, and not where the user gave a value (node-qualified or without a node).
    Returns (overrides merged with them, the recorded values that were dropped, as text)."""
    nodes = list(nodes)
    known = {n.name for n in registry.NODES}
    out = {k: dict(v) for k, v in overrides.items()}
    dropped: List[str] = []
    for node, params in recorded.items():
        if not isinstance(params, dict):
            continue
        if node not in nodes:
            dropped += [f'{node}:{k}' for k in params] if node in known else []
            continue
        decl = declared_defaults(node)
        for k, v in params.items():
            if k not in decl or not isinstance(v, (bool, int, float, str)):
                dropped.append(f'{node}:{k}')
            elif k not in out.get(node, {}) and k not in out.get('*', {}):
                out.setdefault(node, {})[k] = v
    return out, dropped
