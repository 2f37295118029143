"""A JSON Schema of params files for editors, made from the dataclasses that the loader checks them with.

    python -m densepolicy.params --json-schema > params.schema.json

Every params file starts with `# yaml-language-server: $schema=params.schema.json`, so an editor with the YAML
language server (VS Code's YAML extension, or any LSP client) completes keys, shows each key's docstring and
flags a wrong type, a value out of range, an unknown choice or a misspelt key as it is typed. Nothing is
required: a profile that `extends` another holds only what it changes. The loader stays the authority, for
the rules across sections (`settings._check_grid`, `_check_demos`) that a schema cannot state; `!unset` is
YAML syntax the server needs declared (`yaml.customTags`, docs/pipeline-and-profiles.md).
`tests/params/test_params.py` validates every committed params file against the committed schema, and checks that
the schema is the one this module makes.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap
import types
import typing
from collections.abc import Mapping
from functools import cache

from ..config import PolicyConfig
from ..envs import SUITES
from ..fields import field_types
from .files import EXTENDS
from .settings import (
    ANCHOR_SECTIONS,
    POLICY_KEYS,
    SCALE_NAME,
    VARIANT_NAME,
    DemoSettings,
    EvaluateSettings,
    LatencySettings,
    SweepSettings,
    TrainSettings,
    VariantSettings,
)

SCHEMA_FILE = "params.schema.json"
TASKS_DESCRIPTION = "Tasks whose demos this profile makes."


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring: the string literal right under its annotation in the class body."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    docs = {}
    for statement, following in zip(body, body[1:]):
        if (
            isinstance(statement, ast.AnnAssign)
            and isinstance(statement.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[statement.target.id] = " ".join(following.value.value.split())
    return docs


def type_schema(hint, meta: Mapping = types.MappingProxyType({})) -> dict:
    """JSON Schema of one field's type `hint` with its range and choices (`fields` metadata)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        options = [type_schema(arg, meta) for arg in args if arg is not type(None)]
        if type(None) in args:
            options.append({"type": "null"})
        return options[0] if len(options) == 1 else {"anyOf": options}
    if origin is typing.Literal:
        return {"enum": list(args)}
    if dataclasses.is_dataclass(hint):
        return object_schema(hint)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            out = {"type": "array", "items": type_schema(args[0], meta)}
            return out | ({"minItems": 1} if meta.get("nonempty") else {})
        items = [type_schema(arg, meta) for arg in args]
        return {"type": "array", "items": items, "additionalItems": False, "minItems": len(items)}
    if origin is dict or hint is dict:
        return {"type": "object"}
    if hint is typing.Any:
        return {}
    if hint is bool:
        return {"type": "boolean"}
    if hint in (int, float):
        out = {"type": "integer" if hint is int else "number"}
        bounds = {"min": "minimum", "below": "exclusiveMaximum", "above": "exclusiveMinimum"}
        return out | {word: meta[key] for key, word in bounds.items() if key in meta}
    if hint is str:
        choices = meta.get("choices")
        return {"type": "string"} | ({"enum": list(choices)} if choices else {})
    raise TypeError(f"no JSON Schema for the type {hint!r}")


def object_schema(cls: type, only: tuple[str, ...] | None = None, description: str | None = None) -> dict:
    """A dataclass (its fields `only`, default all) as a closed JSON object, each field with its docstring."""
    hints, docs = field_types(cls), field_docs(cls)
    properties = {}
    for field in dataclasses.fields(cls):
        if not field.init or (only is not None and field.name not in only):
            continue
        prop = type_schema(hints[field.name], field.metadata)
        if field.name in docs:
            prop = {"description": docs[field.name], **prop}
        properties[field.name] = prop
    doc = description or " ".join((cls.__doc__ or "").split())
    return {"type": "object", "description": doc, "properties": properties, "additionalProperties": False}


def demos_schema(description: str, tasks: tuple[str, ...]) -> dict:
    """`demos` (or a suite's section): the demo settings with the task list beside them."""
    out = object_schema(DemoSettings, description=description)
    out["properties"] = {
        "tasks": {"description": TASKS_DESCRIPTION, "type": "array", "items": {"enum": list(tasks)}},
        **out["properties"],
    }
    return out


def params_schema() -> dict:
    """The JSON Schema of a params file or profile."""
    suites = {}
    for suite in SUITES.values():
        if suite.section == "demos":
            continue
        section = demos_schema(
            f"The {suite.name} tasks: `tasks`, demo settings shared by them, then one mapping per task.", suite.tasks
        )
        per_task = object_schema(DemoSettings, description=f"One {suite.name} task's own demo settings.")
        section["properties"] |= {task: per_task for task in suite.tasks}
        suites[suite.section] = section
    metaworld = next(suite for suite in SUITES.values() if suite.section == "demos")
    variant = object_schema(VariantSettings)
    own_policy = variant["properties"]["policy"]
    variant["properties"]["policy"] = object_schema(PolicyConfig, POLICY_KEYS, own_policy["description"])
    anchors = {
        name: {"description": "YAML anchors the variants refer to.", "type": "object"} for name in ANCHOR_SECTIONS
    }
    return {
        # Draft 7: the draft the YAML language server implements in full.
        "$schema": "http://json-schema.org/draft-07/schema#",
        "title": "densepolicy params file",
        "description": "A profile of the pipeline (params.yaml, params-<name>.yaml): docs/pipeline-and-profiles.md.",
        "type": "object",
        "properties": {
            EXTENDS: {"description": "The params file this profile lays its keys over, relative to it.",
                      "type": "string"},
            "scale": {
                "description": "The profile's name: it names the folders its runs write (data/, runs/, results/).",
                "type": "string", "pattern": f"^{SCALE_NAME}$",
            },
            "demos": demos_schema("The demo and observation settings (MetaWorld's; a suite's section overrides).",
                                  metaworld.tasks),
            **suites,
            "policy": object_schema(PolicyConfig, POLICY_KEYS, "The policy settings every variant shares."),
            "variants": {
                "description": "Variant name -> its method, modality, head, encoder and optimizer.",
                "type": "object", "propertyNames": {"pattern": f"^{VARIANT_NAME}$"},
                "additionalProperties": variant,
            },
            "train": object_schema(TrainSettings),
            "evaluate": object_schema(EvaluateSettings),
            "latency": object_schema(LatencySettings),
            "sweep": object_schema(SweepSettings),
            **anchors,
        },
        "additionalProperties": False,
    }  # fmt: skip
