"""Params files as every entry point reads them: strict YAML, and profiles written as overlays.

    params, lines = read_params("params-cpu.yaml")          the mapping `settings.load_settings` parses
    python -m densepolicy.params params-cpu.yaml              the materialised file (`make repro PROFILE=cpu`)

A profile holds only what it changes over the profile it extends:

    extends: params-paper.yaml          # relative to this file
    scale: cpu
    train: {epochs: 100}

Mappings merge key by key; anything else (a list, a number, null) replaces, and `key: !unset` removes
a key the extended profile has (null is a value here, so removal needs a word of its own). The merge works on YAML's
node graph, before anchors are resolved, so changing an anchored mapping where it is defined
(`heads: {dp3: {down_dims: [64, 128, 256]}}`) changes every variant that refers to it, as an edit of
one file would, while changing a mapping reached through an alias (`variants: {dense-pointcloud:
{optim: {lr: 1.0e-4}}}`) changes that place only. The materialised file keeps the anchors' names and
the values as written (`3.0e-4` stays `3.0e-4`), so DVC, which tracks params.yaml, sees what a
hand-written file would give it.

Strict: a key written twice in one mapping stops with both lines (PyYAML would keep the last, so an
edit further down could silently win), and `KeyLines.annotate` adds the file and line of the key a
settings error names.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode

from ..fields import SettingsError

EXTENDS = "extends"
SCALE = "scale"
UNSET = "!unset"
_MERGE = "tag:yaml.org,2002:merge"
Path_ = tuple[str, ...]


class _Composer(yaml.SafeLoader):
    """PyYAML's composer, remembering each anchored node's name (it forgets them after the document)."""

    def __init__(self, stream, names: dict[int, tuple[str, Node]]):
        super().__init__(stream)
        self.names = names

    def compose_node(self, parent, index):
        event = self.peek_event()
        anchor = None if isinstance(event, yaml.AliasEvent) else getattr(event, "anchor", None)
        node = super().compose_node(parent, index)
        if anchor is not None:
            self.names[id(node)] = (anchor, node)
        return node


def _compose(path: Path, names: dict) -> MappingNode:
    with path.open() as stream:  # an open file: every mark carries the file's name
        composer = _Composer(stream, names)
        try:
            node = composer.get_single_node()
        except yaml.YAMLError as error:
            raise SettingsError(_yaml_error(path, error)) from None
        finally:
            composer.dispose()
    if not isinstance(node, MappingNode):
        raise SettingsError(f"{path}: expected a mapping of sections (demos, policy, variants, train, ...)")
    _refuse_duplicates(node, path)
    return node


def _yaml_error(path: Path, error: yaml.YAMLError) -> str:
    mark = getattr(error, "problem_mark", None)
    where = f" at line {mark.line + 1}" if mark else ""
    problem = getattr(error, "problem", None) or str(error).splitlines()[0]
    if "undefined alias" in problem:
        problem += " (the variants refer to anchors defined in the heads, encoders, optimizers sections)"
    return f"{path}: not valid YAML{where}: {problem}"


def _refuse_duplicates(root: MappingNode, path: Path) -> None:
    seen: set[int] = set()

    def walk(node: Node, at: Path_) -> None:
        if id(node) in seen:
            return
        seen.add(id(node))
        if isinstance(node, MappingNode):
            lines: dict[str, int] = {}
            for key, value in node.value:
                if key.tag != _MERGE and isinstance(key, ScalarNode):
                    if key.value in lines:
                        where = ".".join((*at, key.value))
                        raise SettingsError(
                            f"{path}, lines {lines[key.value]} and {key.start_mark.line + 1}: {where} is written twice "
                            "(YAML would keep the last without a word); keep one"
                        )
                    lines[key.value] = key.start_mark.line + 1
                walk(value, (*at, str(key.value)))
        elif isinstance(node.value, list):
            for i, item in enumerate(node.value):
                walk(item, (*at[:-1], f"{at[-1]}[{i}]") if at else (f"[{i}]",))

    walk(root, ())


def _homes(root: Node) -> dict[int, Path_]:
    """Each mapping's first path in document order: where an anchored one is defined."""
    homes: dict[int, Path_] = {}

    def walk(node: Node, at: Path_) -> None:
        if not isinstance(node, MappingNode) or id(node) in homes:
            return
        homes[id(node)] = at
        for key, value in node.value:
            walk(value, (*at, str(key.value)))

    walk(root, ())
    return homes


def _merge(base: MappingNode, overlay: MappingNode, at: Path_, homes: dict[int, Path_], flatten) -> None:
    """Lay `overlay` over `base` in place (module docstring: mappings merge, the rest replaces)."""
    flatten(overlay)  # the overlay's own `<<: *anchor` keys become keys of its own
    for key, value in overlay.value:
        here = (*at, str(key.value))
        index = next((i for i, (k, _) in enumerate(base.value) if k.tag != _MERGE and k.value == key.value), None)
        if value.tag == UNSET:
            if index is None:
                where = f"{key.start_mark.name}, line {key.start_mark.line + 1}"
                raise SettingsError(f"{where}: {'.'.join(here)}: {UNSET}, but the extended profile has no such key")
            del base.value[index]
            continue
        if index is None:  # new here (or overriding a key that base inherits through `<<`)
            base.value.append((key, value))
            continue
        base_key, old = base.value[index]
        if isinstance(old, MappingNode) and isinstance(value, MappingNode):
            if homes.get(id(old)) != here:  # reached through an alias: change this place only
                old = MappingNode(old.tag, list(old.value), old.start_mark, old.end_mark, old.flow_style)
                base.value[index] = (base_key, old)
                homes[id(old)] = here
            _merge(old, value, here, homes, flatten)
        else:  # the overlay's key too: an error about the value names the overlay's line
            base.value[index] = (key, value)


def _materialised(path: Path, names: dict, chain: tuple[Path, ...] = ()) -> MappingNode:
    if path.resolve() in chain:
        raise SettingsError(f"{path}: `{EXTENDS}` comes back to itself ({' -> '.join(map(str, chain))})")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no params file" + (f" (extended by {chain[-1]})" if chain else ""))
    node = _compose(path, names)
    extends = [(k, v) for k, v in node.value if k.value == EXTENDS]
    if not extends:
        return node
    key, target = extends[0]
    if not isinstance(target, ScalarNode) or not target.value:
        raise SettingsError(f"{path}, line {key.start_mark.line + 1}: {EXTENDS}: expected the path of a params file")
    node.value = [(k, v) for k, v in node.value if k.value != EXTENDS]
    base = _materialised(path.parent / target.value, names, (*chain, path.resolve()))
    if not any(k.value == SCALE for k, _ in node.value):
        # The scale names the folders a profile writes: an overlay without its own would write its runs
        # over the committed ones of the profile it extends.
        inherited = next((v.value for k, v in base.value if k.value == SCALE and isinstance(v, ScalarNode)), None)
        raise SettingsError(
            f"{path}: {SCALE}: missing; a profile that `{EXTENDS}` another must name its own, or its runs would "
            f"overwrite those of {path.parent / target.value} (scale {inherited})"
        )
    flattener = yaml.SafeLoader("")
    _merge(base, node, (), _homes(base), flattener.flatten_mapping)
    return base


class _Serializer(yaml.SafeDumper):
    """Emits anchors under the names the files gave them (PyYAML would number them id001, ...)."""

    def __init__(self, stream, names: dict, **options):
        super().__init__(stream, **options)
        self.names = names
        self.used: set[str] = set()

    def generate_anchor(self, node):
        name = self.names.get(id(node), (None,))[0] or super().generate_anchor(node)
        while name in self.used:  # two files anchoring one name: aliases must not change target
            name += "_"
        self.used.add(name)
        return name


def _dump(node: MappingNode, names: dict) -> str:
    stream = io.StringIO()
    serializer = _Serializer(stream, names, width=10_000, sort_keys=False)
    serializer.open()
    serializer.serialize(node)
    serializer.close()
    return stream.getvalue()


@dataclass(frozen=True)
class KeyLines:
    """Where each key path of a materialised profile was written (file, line)."""

    lines: dict[Path_, tuple[str, int]]

    def annotate(self, message: str) -> str:
        """A settings error (`key.path: problem`) with the file and line of its key, or of its nearest parent."""
        key = message.split(": ", 1)[0]
        parts = tuple(part for part in re.sub(r"\[\d+\]", "", key).split(".") if part)
        for n in range(len(parts), 0, -1):
            if parts[:n] in self.lines:
                file, line = self.lines[parts[:n]]
                return f"{message} ({file}, line {line})"
        return message


def _key_lines(root: MappingNode) -> KeyLines:
    lines: dict[Path_, tuple[str, int]] = {}

    def walk(node: Node, at: Path_, depth: int) -> None:
        if not isinstance(node, MappingNode) or depth > 8:
            return
        for key, value in node.value:
            if key.tag == _MERGE:
                continue
            here = (*at, str(key.value))
            lines.setdefault(here, (key.start_mark.name, key.start_mark.line + 1))
            walk(value, here, depth + 1)

    walk(root, (), 0)
    return KeyLines(lines)


def materialise(path: str | Path) -> tuple[str, KeyLines]:
    """The profile at `path` with every file it extends laid under it: YAML text, and where each key was written."""
    names: dict[int, tuple[str, Node]] = {}
    node = _materialised(Path(path), names)
    lines = _key_lines(node)  # before dumping: the marks are the source files'
    return _dump(node, names), lines


def read_params(path: str | Path) -> tuple[dict, KeyLines]:
    """The plain mapping of a params file or profile (anchors resolved), read strictly."""
    text, lines = materialise(path)
    try:
        return yaml.safe_load(text), lines
    except yaml.constructor.ConstructorError as error:  # e.g. `!unset` in a file that extends nothing
        raise SettingsError(
            f"{path}: {error.problem} (`{UNSET}` belongs in a profile that `{EXTENDS}` another)"
        ) from None
