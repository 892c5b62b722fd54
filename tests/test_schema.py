"""`wiring-bt schema`: a JSON Schema generated from the registry, valid for every bundled tree."""

from __future__ import annotations

import json

import jsonschema
import pytest
import yaml

from tests.conftest import REPO, run_cli
from wiring_bt.schema import tree_schema

TREES = sorted((REPO / "trees").glob("*.yaml"))


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    schema = tree_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.mark.parametrize("path", TREES, ids=lambda p: p.name)
def test_every_bundled_tree_matches_the_schema(path, validator) -> None:
    errors = list(validator.iter_errors(yaml.safe_load(path.read_text())))
    assert errors == []


@pytest.mark.parametrize(
    "document",
    [
        {"version": 1, "root": {"wiat": {"seconds": 1}}},
        {"version": 1, "root": {"wait": {"secs": 1}}},
        {"version": 1, "root": {"wait": {"seconds": "soon"}}},
        {"version": 1, "root": {"retry": {"attempts": 0, "child": {"succeed": None}}}},
        {"version": 1, "root": {"retry": {"attempts": 2}}},
        {"version": 2, "root": {"succeed": {}}},
        {"version": 1, "bakend": {}, "root": {"succeed": {}}},
    ],
)
def test_the_schema_rejects_what_validation_rejects(document, validator) -> None:
    assert list(validator.iter_errors(document))


def test_the_schema_accepts_references_and_shorthands(validator) -> None:
    document = {
        "version": 1,
        "blackboard": {"t": 1.0},
        "root": {"sequence": {"children": [{"wait": {"seconds": "{t}"}}, {"subtree": "x"}, {"succeed": None}]}},
        "subtrees": {"x": {"fallback": {"children": [{"fail": {}}]}}},
    }
    assert list(validator.iter_errors(document)) == []


def test_cli_prints_the_schema() -> None:
    result = run_cli("schema")
    assert result.returncode == 0
    assert json.loads(result.stdout)["title"] == "wiring-bt tree file (version 1)"
