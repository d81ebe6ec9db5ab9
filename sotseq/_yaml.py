"""A YAML reader for untrusted files.

Safe types only, bounded nesting and alias expansion, duplicate keys refused (the limits
are in :mod:`sotseq.limits`).
"""

from __future__ import annotations

from typing import Any

import yaml
from yaml.composer import ComposerError
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from sotseq.limits import MAX_DEPTH, MAX_NODES

_MERGE = "tag:yaml.org,2002:merge"


class BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses deep nesting, alias bombs and duplicate keys.

    The node count is that of the document with every alias expanded, so a
    billion-laughs file is refused as soon as the count passes :data:`MAX_NODES`,
    without being expanded.
    """

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._sizes: dict[int, int] = {}
        self._total = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise ComposerError(
                    None, None, f"nested deeper than {MAX_DEPTH} levels (limit)", mark
                )
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if node is not None:
            # each new node counts once, as it is composed; an alias counts the whole
            # subtree it repeats: the running total is the size of the expanded document
            known = self._sizes.get(id(node))
            if known is None:
                known = 1
                if isinstance(node, SequenceNode):
                    known += sum(self._sizes.get(id(c), 1) for c in node.value)
                elif isinstance(node, MappingNode):
                    known += sum(
                        self._sizes.get(id(k), 1) + self._sizes.get(id(v), 1) for k, v in node.value
                    )
                self._sizes[id(node)] = known
                self._total += 1
            else:
                self._total += known
            if self._total > MAX_NODES:
                raise ComposerError(
                    None,
                    None,
                    f"more than {MAX_NODES} values once aliases are expanded (limit)",
                    node.start_mark,
                )
        return node

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if isinstance(key_node, ScalarNode) and key_node.tag != _MERGE:
                key = self.construct_object(key_node)
                if key in seen:
                    raise ConstructorError(
                        None,
                        None,
                        f"duplicate key {key!r} (first given on line {seen[key] + 1})",
                        key_node.start_mark,
                    )
                seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep)


def load_yaml(text: str) -> Any:
    """Parse ``text`` with :class:`BoundedLoader`.

    Raises:
        yaml.YAMLError: Malformed, too deep, too large once expanded, or a duplicate key.
        ValueError: An integer with more digits than Python converts (4300).
    """
    loader = BoundedLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()
