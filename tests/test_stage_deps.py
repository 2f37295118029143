"""dvc.yaml's stages depend on the code they run: every file of the package that a stage's command imports,
at the top or late, with the `__init__.py` of each package on the way, is one of its deps (a folder covers
what it holds). A missing one would let DVC call a stage up to date after an edit that changes its outputs.
The deps may name more: modules a registry loads by name (the suites' environments), notebooks' imports."""

from pathlib import Path

import networkx as nx
import yaml
from test_imports import PACKAGE, import_graph, imported

REPO = PACKAGE.parents[1]


def imported_closure(graph: nx.DiGraph, module: str) -> set[str]:
    """`module`, all it imports however indirectly, and the packages each of those lies in: importing a
    module runs its package's `__init__.py` first, and what that imports at its top (a package's late
    imports, such as the root's lazy `densepolicy.Policy`, run only for who asks for them)."""
    known = set(graph)
    closure = {module}
    while True:
        parents = {".".join(name.split(".")[:i]) for name in closure for i in range(1, name.count(".") + 1)}
        eager = {found for parent in parents - closure for found in imported(module_file(parent), known, late=False)}
        reached = {found for name in (closure - parents) | eager for found in nx.descendants(graph, name)}
        grown = closure | parents | eager | reached
        if grown == closure:
            return closure
        closure = grown


def module_file(module: str) -> Path:
    path = PACKAGE.parent / module.replace(".", "/")
    return (path / "__init__.py") if path.is_dir() else path.with_suffix(".py")


def source_of(module: str) -> str:
    """The file of `module` as dvc.yaml names it, relative to the repository."""
    return str(module_file(module).relative_to(PACKAGE.parents[1]))


def missing_code_deps() -> dict[str, list[str]]:
    """Per stage of dvc.yaml, the package files its command imports that its deps do not cover."""
    graph = import_graph()
    missing = {}
    for name, stage in yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"].items():
        module = stage["cmd"].split()[2]  # python -m <module> ...
        deps = [dep if isinstance(dep, str) else next(iter(dep)) for dep in stage.get("deps", [])]
        needed = sorted(source_of(found) for found in imported_closure(graph, module))
        if gaps := [
            path for path in needed if not any(path == dep or path.startswith(f"{dep.rstrip('/')}/") for dep in deps)
        ]:
            missing[name] = gaps
    return missing


def test_every_stage_depends_on_the_code_it_imports():
    graph = import_graph()
    assert {"densepolicy.train", "densepolicy.fields"} <= imported_closure(graph, "densepolicy.train")
    assert "src/densepolicy/params/__init__.py" in {
        source_of(module) for module in imported_closure(graph, "densepolicy.params.settings")
    }
    assert not (missing := missing_code_deps()), f"dvc.yaml: stages miss code deps: {missing}"


def test_a_stage_that_lacks_an_imported_module_is_found(tmp_path, monkeypatch):
    """The check reads the real graph: a train stage without the module of its settings is caught."""
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())
    stages["stages"]["train"]["deps"].remove("src/densepolicy/params/settings.py")
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump(stages))
    monkeypatch.setattr(__import__(__name__), "REPO", tmp_path)
    assert "src/densepolicy/params/settings.py" in missing_code_deps()["train"]
