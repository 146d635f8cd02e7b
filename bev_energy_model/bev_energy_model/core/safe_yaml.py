"""YAML from outside, read safely: bounded in size and alias expansion, duplicate keys refused,
plain scalars typed as YAML 1.2 (core schema) types them.

:func:`parse` composes the document into PyYAML's node graph first (aliases are shared nodes
there, so composing a "billion laughs" document is cheap), then

* counts the nodes the document would expand to (aliases followed, shared nodes counted once
  per use, without expanding anything) and refuses more than ``max_nodes`` - or a recursive
  alias - before a single Python object is built;
* refuses a mapping that names a key twice, with both line numbers (PyYAML silently keeps the
  last);
* builds the objects (safe constructors only) with YAML 1.2 plain scalars: ``1e3`` and ``1.5e-3``
  are floats (YAML 1.1 and PyYAML read ``1e3`` as a string), ``1_0`` and ``1:20`` are strings
  (YAML 1.1 read 10 and 80), ``017`` is 17 (not octal 15), ``yes``/``on`` are strings, digits
  are ASCII digits only.

Errors are :class:`YamlError` (a ValueError) with the 1-based ``line`` where known; messages
never contain the (expanded) value.  The caller bounds the text's size (the file readers here
read at most their own limit) and passes the text.
"""

from __future__ import annotations

import re
from typing import Any, Dict, Optional, Tuple

import yaml

__all__ = ['YamlError', 'parse', 'MAX_NODES']

#: default bound of the expanded document [nodes] (a preset has about 2,000)
MAX_NODES = 100_000
#: default bound of the nesting depth
MAX_DEPTH = 64

_BOOL = 'tag:yaml.org,2002:bool'
_INT = 'tag:yaml.org,2002:int'
_FLOAT = 'tag:yaml.org,2002:float'
_NULL = 'tag:yaml.org,2002:null'


class YamlError(ValueError):
    """A YAML document that is refused: ``line`` (1-based) where the problem is, or None."""

    def __init__(self, message: str, line: Optional[int] = None):
        super().__init__(message)
        self.line = line


class _Loader12(yaml.SafeLoader):
    """SafeLoader with the YAML 1.2 core schema's plain scalars (bool, int, float, null)."""


_Loader12.yaml_implicit_resolvers = {
    ch: [(tag, rx) for tag, rx in lst if tag not in (_BOOL, _INT, _FLOAT, _NULL)]
    for ch, lst in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader12.add_implicit_resolver(
    _BOOL, re.compile(r'^(?:true|True|TRUE|false|False|FALSE)$'), list('tTfF')
)
_Loader12.add_implicit_resolver(
    _INT, re.compile(r'^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$'), list('-+0123456789')
)
_Loader12.add_implicit_resolver(
    _FLOAT,
    re.compile(
        r'^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?'
        r'|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$'
    ),
    list('-+.0123456789'),
)
_Loader12.add_implicit_resolver(_NULL, re.compile(r'^(?:~|null|Null|NULL|)$'), ['~', 'n', 'N', ''])


def _int12(loader, node) -> int:
    v = loader.construct_scalar(node)
    if v.startswith('0o'):
        return int(v[2:], 8)
    if v.startswith('0x'):
        return int(v[2:], 16)
    return int(v, 10)  # '017' is 17 in YAML 1.2


def _float12(loader, node) -> float:
    v = loader.construct_scalar(node).lower()
    if v.endswith('.inf'):
        return float('-inf') if v.startswith('-') else float('inf')
    if v == '.nan':
        return float('nan')
    return float(v)


_Loader12.add_constructor(_INT, _int12)
_Loader12.add_constructor(_FLOAT, _float12)


def _line(node) -> int:
    return node.start_mark.line + 1


def _check_graph(root, max_nodes: int, max_depth: int) -> None:
    """Expanded size and depth of the node graph (memoised per node; no expansion), duplicate
    keys; YamlError on the first problem."""
    size: Dict[int, int] = {}
    active = set()

    def visit(node, depth: int) -> int:
        key = id(node)
        if key in size:
            return size[key]
        if key in active:
            raise YamlError('a recursive alias (a node that contains itself)', _line(node))
        if depth > max_depth:
            raise YamlError(f'nested deeper than {max_depth} levels', _line(node))
        active.add(key)
        n = 1
        if isinstance(node, yaml.MappingNode):
            seen: Dict[Any, int] = {}
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode) and k.tag != 'tag:yaml.org,2002:merge':
                    ident = (k.tag, k.value)
                    if ident in seen:
                        raise YamlError(
                            f'duplicate key {k.value[:60]!r} (line {seen[ident]} and line '
                            f'{_line(k)}): a key may appear once',
                            _line(k),
                        )
                    seen[ident] = _line(k)
                n += visit(k, depth + 1) + visit(v, depth + 1)
                if n > max_nodes:
                    break
        elif isinstance(node, yaml.SequenceNode):
            for v in node.value:
                n += visit(v, depth + 1)
                if n > max_nodes:
                    break
        active.discard(key)
        if n > max_nodes:
            raise YamlError(
                f'the document expands to more than {max_nodes:,} values (aliases: '
                '"billion laughs"?); refused before building it',
                _line(node),
            )
        size[key] = n
        return n

    visit(root, 0)


def parse(
    text: str, max_nodes: int = MAX_NODES, max_depth: int = MAX_DEPTH, yaml12: bool = True
) -> Tuple[Any, Dict[Any, int]]:
    """(the document's data, {top-level key: line}) of one YAML document ``text``.
    ``yaml12``: YAML 1.2 plain scalars (else PyYAML's YAML 1.1 ones, for files other tools
    wrote).  Raises YamlError (bounds, duplicate keys) or yaml.YAMLError (syntax)."""
    loader = (_Loader12 if yaml12 else yaml.SafeLoader)(text)
    try:
        root = loader.get_single_node()
        if root is None:
            return None, {}
        _check_graph(root, max_nodes, max_depth)
        data = loader.construct_document(root)
    except RecursionError:
        raise YamlError(f'nested too deeply (more than {max_depth} levels)') from None
    finally:
        loader.dispose()
    lines = {}
    if isinstance(root, yaml.MappingNode):
        lines = {k.value: _line(k) for k, _ in root.value if isinstance(k, yaml.ScalarNode)}
    return data, lines
