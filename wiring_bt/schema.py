"""JSON Schema of tree files, generated from the registry (``wiring-bt schema``), so that
editors can complete and check them. It mirrors what :mod:`wiring_bt.spec` accepts; the
checks that need the whole tree (subtree names, blackboard keys) stay in validation."""

from __future__ import annotations

from typing import Any

from .blackboard import _WHOLE_REF
from .builtins import default_registry
from .registry import NodeType, Param, Registry
from .spec import BACKEND_KEYS, FORMAT_VERSION

_JSON_TYPES = {
    "float": {"type": "number"},
    "int": {"type": "integer"},
    "bool": {"type": "boolean"},
    "str": {"type": "string"},
    "list": {"type": "array"},
    "mapping": {"type": "object"},
    "key": {"type": "string", "pattern": r"^[A-Za-z_][A-Za-z0-9_]*$"},
    "path": {"type": "string", "pattern": r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$"},
    "any": {},
}
_REFERENCE = {
    "type": "string",
    "pattern": _WHOLE_REF.pattern,
    "description": "read from the blackboard at tick time",
}


def _param_schema(param: Param) -> dict[str, Any]:
    schema: dict[str, Any] = dict(_JSON_TYPES[param.type])
    if param.doc:
        schema["description"] = param.doc
    if param.choices is not None:
        schema["enum"] = list(param.choices)
    if param.minimum is not None:
        schema["minimum"] = param.minimum
    if param.maximum is not None:
        schema["maximum"] = param.maximum
    if param.required is False and isinstance(param.default, str | int | float | bool):
        schema["default"] = param.default
    if param.remappable and param.type not in ("key", "path", "str", "any"):
        return {"anyOf": [schema, _REFERENCE], "description": param.doc}
    return schema


def _node_schema(node_type: NodeType) -> dict[str, Any]:
    properties: dict[str, Any] = {"name": {"type": "string", "minLength": 1}}
    required: list[str] = []
    for param in node_type.params:
        properties[param.name] = _param_schema(param)
        if param.required:
            required.append(param.name)
    if node_type.kind == "composite":
        properties["children"] = {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/node"}}
        required.append("children")
    elif node_type.kind == "decorator":
        properties["child"] = {"$ref": "#/$defs/node"}
        required.append("child")
    body: dict[str, Any] = {"type": "object", "properties": properties, "additionalProperties": False}
    if required:
        body["required"] = required
    else:
        body = {"anyOf": [body, {"type": "null"}]}
    if node_type.name == "subtree":
        body = {"anyOf": [{"type": "string"}, body]}
    return body


def tree_schema(registry: Registry | None = None) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of tree files for the registered node types."""
    registry = registry or default_registry()
    defs: dict[str, Any] = {}
    alternatives = []
    for name in registry.names():
        node_type = registry.get(name)
        defs[f"node.{name}"] = {
            "type": "object",
            "description": node_type.doc,
            "properties": {name: _node_schema(node_type)},
            "required": [name],
            "additionalProperties": False,
        }
        alternatives.append({"$ref": f"#/$defs/node.{name}"})
    defs["node"] = {"oneOf": alternatives}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://wiring-bt.invalid/tree-v1.schema.json",
        "title": "wiring-bt tree file (version 1)",
        "type": "object",
        "properties": {
            "version": {"const": FORMAT_VERSION},
            "name": {"type": "string"},
            "description": {"type": "string"},
            "backend": {
                "type": "object",
                "properties": {
                    "kind": {"type": "string", "enum": registry.backend_names()},
                    "scene": {"type": "string"},
                    "seed": {"type": "integer", "minimum": 0},
                    "period_s": {"type": "number", "minimum": 1e-4, "maximum": 1.0},
                    "randomize": {"type": "boolean", "description": "false: the nominal cell (no drawn placement)"},
                },
                "additionalProperties": False,
                "propertyNames": {"enum": list(BACKEND_KEYS)},
            },
            "blackboard": {"type": "object", "propertyNames": {"pattern": r"^[A-Za-z_][A-Za-z0-9_]*$"}},
            "root": {"$ref": "#/$defs/node"},
            "subtrees": {
                "type": "object",
                "propertyNames": {"pattern": r"^[A-Za-z_][A-Za-z0-9_]*$"},
                "additionalProperties": {"$ref": "#/$defs/node"},
            },
            "include": {"anyOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}}]},
        },
        "required": ["version"],
        "additionalProperties": False,
        "$defs": defs,
    }
