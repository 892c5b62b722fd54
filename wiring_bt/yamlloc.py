"""A safe YAML loader that remembers where every mapping, list, key and value came from.

Mappings load as :class:`LocDict` and lists as :class:`LocList`; both keep the location of
themselves and of each entry, so that validation can point at ``file:line:col``. Tags that
would build Python objects are not errors of PyYAML's but problems of ours: they are
collected with the others and the value becomes ``None``.

Hostile files are refused in bounded time and memory, each limit with its own message:
only regular files are read (never a device, a FIFO or a directory), at most
``MAX_FILE_BYTES``; control characters are refused where they stand; nesting is at most
``MAX_DEPTH`` deep; and the document, aliases expanded, at most ``MAX_YAML_NODES`` nodes
("billion laughs" is refused at the alias that crosses the limit). Numbers follow YAML 1.2
as well as 1.1: ``5e-1`` is a number.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml

from .errors import Location, Problem


class LocDict(dict):
    """A dict from YAML with ``loc`` (the mapping), ``key_locs`` and ``value_locs``."""

    loc: Location
    key_locs: dict[Any, Location]
    value_locs: dict[Any, Location]


class LocList(list):
    """A list from YAML with ``loc`` (the sequence) and ``item_locs``."""

    loc: Location
    item_locs: list[Location]


MAX_FILE_BYTES = 1_000_000  # the bundled switchgear tree is 3 kB
MAX_DEPTH = 100  # mappings and lists inside each other (a deep tree is ~20)
MAX_YAML_NODES = 100_000  # scalars, lists and mappings of one document, aliases expanded

# Characters YAML allows in a stream besides printable ones: tab, line feed, carriage return.
_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x84\x86-\x9f\ufffe\uffff]")
# YAML 1.2's core-schema float (PyYAML knows only 1.1's, which needs a dot: '5e-1' a string).
_FLOAT_12 = re.compile(r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)[eE][-+]?[0-9]+$")


class LimitExceeded(Exception):
    """A document past one of this module's limits (the message names the limit)."""

    def __init__(self, mark: yaml.Mark | None, message: str):
        super().__init__(message)
        self.mark = mark
        self.message = message


def _location(file: str, mark: yaml.Mark) -> Location:
    return Location(file, mark.line + 1, mark.column + 1)


class _Loader(yaml.SafeLoader):
    file: str
    problems: list[Problem]

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0
        self._sizes: dict[int, int] = {}  # id(node) -> its node count, aliases expanded

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            node = super().compose_node(parent, index)
            self._count(node, event.start_mark)
            return node
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise LimitExceeded(self.peek_event().start_mark, f"nested more than {MAX_DEPTH} levels deep (the limit)")
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        self._count(node, node.start_mark)
        return node

    def _count(self, node: Any, mark: yaml.Mark) -> None:
        """Record ``node``'s expanded size; refuse a document that grows past the limit."""
        size = self._sizes.get(id(node))
        if size is None:
            if isinstance(node, yaml.MappingNode):
                size = 1 + sum(self._sizes.get(id(k), 1) + self._sizes.get(id(v), 1) for k, v in node.value)
            elif isinstance(node, yaml.SequenceNode):
                size = 1 + sum(self._sizes.get(id(child), 1) for child in node.value)
            else:
                size = 1
            self._sizes[id(node)] = size
        if size > MAX_YAML_NODES:
            raise LimitExceeded(mark, f"more than {MAX_YAML_NODES} YAML values once aliases are expanded (the limit)")


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> LocDict:
    loader.flatten_mapping(node)
    result = LocDict()
    result.loc = _location(loader.file, node.start_mark)
    result.key_locs = {}
    result.value_locs = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        key_loc = _location(loader.file, key_node.start_mark)
        try:
            hash(key)
        except TypeError:
            loader.problems.append(Problem(key_loc, "a mapping key must be a plain value"))
            continue
        if key in result:
            first = result.key_locs[key]
            loader.problems.append(Problem(key_loc, f"duplicate key '{key}' (first given at line {first.line})"))
            continue
        result[key] = loader.construct_object(value_node, deep=True)
        result.key_locs[key] = key_loc
        result.value_locs[key] = _location(loader.file, value_node.start_mark)
    return result


def _construct_sequence(loader: _Loader, node: yaml.SequenceNode) -> LocList:
    result = LocList(loader.construct_object(child, deep=True) for child in node.value)
    result.loc = _location(loader.file, node.start_mark)
    result.item_locs = [_location(loader.file, child.start_mark) for child in node.value]
    return result


def _reject_tag(loader: _Loader, suffix_or_node: Any, node: Any = None) -> None:
    node = node if node is not None else suffix_or_node
    tag = node.tag.replace("tag:yaml.org,2002:", "!!")
    loader.problems.append(
        Problem(
            _location(loader.file, node.start_mark),
            f"YAML tag '{tag}' is not allowed: tree files are plain data",
        )
    )
    return None


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)
_Loader.add_constructor(None, _reject_tag)
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def load_yaml(path: Path, display_name: str | None = None) -> tuple[Any, list[Problem]]:
    """Load one YAML document safely, keeping locations.

    Args:
        path: the file to read.
        display_name: how the file is named in messages (default: ``str(path)``).

    Returns:
        The document (``None`` when it could not be parsed) and the problems found.
    """
    name = display_name or str(path)
    text, problem = read_text_file(path)
    if text is None:
        return None, [Problem(Location(name, 1, 1), problem)]
    control = _CONTROL.search(text)
    if control is not None:
        line = text.count("\n", 0, control.start()) + 1
        column = control.start() - (text.rfind("\n", 0, control.start()) + 1) + 1
        code = f"U+{ord(control.group()):04X}"
        return None, [Problem(Location(name, line, column), f"control character {code} is not allowed in a tree file")]
    loader = None
    try:
        loader = _Loader(text)
        loader.file = name
        loader.problems = []
        document = loader.get_single_data()
    except LimitExceeded as exc:
        loc = _location(name, exc.mark) if exc.mark else Location(name, 1, 1)
        return None, [Problem(loc, exc.message)]
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        loc = _location(name, mark) if mark else Location(name, 1, 1)
        what = " ".join(part for part in (exc.context, exc.problem) if part)
        return None, [Problem(loc, f"YAML syntax error: {what}")]
    except yaml.YAMLError as exc:
        return None, [Problem(Location(name, 1, 1), f"YAML error: {exc}")]
    finally:
        if loader is not None:
            loader.dispose()
    return document, loader.problems


def read_text_file(path: Path, limit: int = MAX_FILE_BYTES) -> tuple[str | None, str]:
    """A regular file's UTF-8 text, at most ``limit`` bytes: ``(text, "")``, else
    ``(None, why)``. A device, a FIFO or a directory is refused without being opened for
    reading (a FIFO would block, ``/dev/zero`` never ends)."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        return None, "file not found"
    except OSError as exc:
        return None, f"cannot read file: {exc.strerror or exc}"
    if stat.S_ISDIR(info.st_mode):
        return None, "is a directory, not a file"
    if not stat.S_ISREG(info.st_mode):
        return None, "not a regular file (a device, FIFO or socket): only files are read"
    if info.st_size > limit:
        return None, f"file of {info.st_size} bytes: larger than the limit of {limit} bytes"
    try:
        with open(path, "rb") as handle:
            data = handle.read(limit + 1)
    except OSError as exc:
        return None, f"cannot read file: {exc.strerror or exc}"
    if len(data) > limit:
        return None, f"file larger than the limit of {limit} bytes"
    try:
        return data.decode("utf-8"), ""
    except UnicodeDecodeError as exc:
        return None, f"cannot read file: not UTF-8 text ({exc.reason} at byte {exc.start})"


def plain(value: Any) -> Any:
    """YAML data with the location wrappers removed."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value
