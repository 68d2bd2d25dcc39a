"""
Reading scenario input in bounded time and memory.

A scenario file is data from the user, but it can still be built to exhaust the machine: an
enormous file, YAML aliases that expand exponentially ("billion laughs"), or nesting so deep
that the parser recurses until it fails.  :func:`read_text_limited` refuses files over a
size limit before reading them; :func:`load_yaml` composes the YAML node graph, counts the
values it would expand to (each alias counted as often as it is used) and its nesting depth,
and refuses it before constructing any Python object.  Every refusal is a
:class:`~mas_sync_ros.core.errors.ScenarioError` naming the input.
"""

from __future__ import annotations

from pathlib import Path
import re
from typing import Any, Dict, List, Tuple

import yaml

from .errors import ScenarioError

#: Largest scenario file accepted, [bytes] (the packaged ones are below 5 kB).
MAX_SCENARIO_BYTES = 1 << 20
#: Largest links file (links.json of a run, or a hand-written schedule) accepted, [bytes].
MAX_LINKS_FILE_BYTES = 64 << 20
#: Most values (scalars, lists, mappings) a YAML document may expand to, aliases included.
MAX_YAML_VALUES = 1_000_000
#: Deepest nesting of lists and mappings accepted in a YAML document.
MAX_YAML_DEPTH = 32


class YamlLimitError(ScenarioError):
    """A YAML document is refused for its size, expansion or depth (not for its syntax)."""


class _Loader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):  # type: ignore[misc]
    """yaml's safe loader, reading ``1e-12`` as a number as YAML 1.2 does (1.1 needs a dot)."""


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float', re.compile(r'^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
    list('-+0123456789'))


def read_text_limited(path: Path, limit: int, where: str) -> str:
    """
    Read a UTF-8 text file of at most ``limit`` bytes.

    Parameters
    ----------
    path : Path
        The file.
    limit : int
        Largest size accepted, [bytes].
    where : str
        The key the error messages start with, e.g. ``'scenario'``.

    Returns
    -------
    str
        The file's text.

    Raises
    ------
    ScenarioError
        The file cannot be read, is larger than ``limit`` or is not UTF-8.

    """
    try:
        with open(path, 'rb') as stream:
            data = stream.read(limit + 1)
    except OSError as exc:
        raise ScenarioError(f'{where}: cannot read {path}: {exc.strerror}') from None
    if len(data) > limit:
        raise ScenarioError(f'{where}: {path} is larger than {limit} bytes; refusing to read it')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise ScenarioError(f'{where}: {path} is not UTF-8 text (byte {exc.start}: '
                            f'{exc.object[exc.start:exc.start + 1]!r})') from None


def _expanded_size(root: yaml.Node, where: str) -> Tuple[int, int]:
    """
    Count the values ``root`` expands to and its depth, without recursion.

    Shared nodes (aliases) are counted once per use but visited once; a node that contains
    itself is refused.
    """
    size: Dict[int, int] = {}
    depth: Dict[int, int] = {}
    open_nodes = set()
    stack: List[Tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if isinstance(node, yaml.ScalarNode):
            size[key], depth[key] = 1, 0
            continue
        if isinstance(node, yaml.MappingNode):
            children = [c for pair in node.value for c in pair]
            _no_duplicate_keys(node, where)
        else:
            children = list(node.value)
        if done:
            open_nodes.discard(key)
            size[key] = 1 + sum(size[id(c)] for c in children)
            depth[key] = 1 + max((depth[id(c)] for c in children), default=0)
            if size[key] > MAX_YAML_VALUES:
                raise YamlLimitError(
                    f'{where}: expands to more than {MAX_YAML_VALUES} values (YAML aliases '
                    'used over and over?); refusing to load it')
            if depth[key] > MAX_YAML_DEPTH:
                raise YamlLimitError(f'{where}: nested deeper than {MAX_YAML_DEPTH} levels; '
                                     'refusing to load it')
            continue
        if key in size:
            continue
        if key in open_nodes:
            raise YamlLimitError(f'{where}: a YAML alias refers to a value that contains it '
                                 '(a recursive structure); refusing to load it')
        open_nodes.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in size)
    return size[id(root)], depth[id(root)]


def _no_duplicate_keys(node: yaml.MappingNode, where: str) -> None:
    """Refuse a mapping that gives a key twice (YAML parsers silently keep the last)."""
    seen = set()
    for key, _value in node.value:
        if isinstance(key, yaml.ScalarNode):
            if key.value in seen:
                raise ScenarioError(f'{where}: key {key.value!r} is given twice (line '
                                    f'{key.start_mark.line + 1})')
            seen.add(key.value)


def _one_line(exc: Exception) -> str:
    """Return a parser's several-line message as one line."""
    return ' '.join(str(exc).split())


def load_yaml(text: str, where: str) -> Any:
    """
    Parse one YAML document in bounded time and memory.

    Parameters
    ----------
    text : str
        The document.
    where : str
        What the text is, for the error messages (e.g. ``'scenario: run.yaml'``).

    Returns
    -------
    object
        The document as plain Python data (``yaml.safe_load``'s types).

    Raises
    ------
    ScenarioError
        The text is not valid YAML, nests deeper than :data:`MAX_YAML_DEPTH`, or expands to
        more than :data:`MAX_YAML_VALUES` values.

    """
    loader = _Loader(text)
    try:
        try:
            node = loader.get_single_node()
        except yaml.YAMLError as exc:
            raise ScenarioError(f'{where} is not valid YAML: {_one_line(exc)}') from None
        except (RecursionError, MemoryError):
            raise YamlLimitError(
                f'{where}: nested too deeply to parse; refusing to load it') from None
        if node is None:
            return None
        _expanded_size(node, where)
        try:
            return loader.construct_document(node)
        except yaml.YAMLError as exc:
            raise ScenarioError(f'{where} is not valid YAML: {_one_line(exc)}') from None
    finally:
        loader.dispose()
