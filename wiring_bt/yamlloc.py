"""A safe YAML loader that remembers where every mapping, list, key and value came from.

Mappings load as :class:`LocDict` and lists as :class:`LocList`; both keep the location of
themselves and of each entry, so that validation can point at ``file:line:col``. Tags that
would build Python objects are not errors of PyYAML's but problems of ours: they are
collected with the others and the value becomes ``None``.
"""

from __future__ import annotations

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


def _location(file: str, mark: yaml.Mark) -> Location:
    return Location(file, mark.line + 1, mark.column + 1)


class _Loader(yaml.SafeLoader):
    file: str
    problems: list[Problem]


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


def load_yaml(path: Path, display_name: str | None = None) -> tuple[Any, list[Problem]]:
    """Load one YAML document safely, keeping locations.

    Args:
        path: the file to read.
        display_name: how the file is named in messages (default: ``str(path)``).

    Returns:
        The document (``None`` when it could not be parsed) and the problems found.
    """
    name = display_name or str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None, [Problem(Location(name, 1, 1), "file not found")]
    except (OSError, UnicodeDecodeError) as exc:
        return None, [Problem(Location(name, 1, 1), f"cannot read file: {exc}")]
    loader = _Loader(text)
    loader.file = name
    loader.problems = []
    try:
        document = loader.get_single_data()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        loc = _location(name, mark) if mark else Location(name, 1, 1)
        what = " ".join(part for part in (exc.context, exc.problem) if part)
        return None, [Problem(loc, f"YAML syntax error: {what}")]
    except yaml.YAMLError as exc:
        return None, [Problem(Location(name, 1, 1), f"YAML error: {exc}")]
    finally:
        loader.dispose()
    return document, loader.problems


def plain(value: Any) -> Any:
    """YAML data with the location wrappers removed."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value
