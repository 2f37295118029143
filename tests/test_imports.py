"""The package's import graph: no module imports one that imports it back, however long the way round."""

import ast
from pathlib import Path

import networkx as nx

PACKAGE = Path(__file__).parents[1] / "src" / "densepolicy"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(path: Path, known: set[str], late: bool = True) -> set[str]:
    """The package's modules that `path` imports, at its top or inside a function (a late import is still an
    arrow; `late=False`: at its top only), `from . import x` resolved to the module x where there is one."""
    here = module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    names = set()
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree) if late else tree.body:
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            modules = {f"{base}.{alias.name}" for alias in node.names} & known
            names |= modules | ({base} if len(modules) < len(node.names) else set())
    return {name for name in names if name in known and name != here}


def import_graph() -> nx.DiGraph:
    paths = sorted(PACKAGE.rglob("*.py"))
    known = {module_name(path) for path in paths}
    graph = nx.DiGraph()
    for path in paths:
        graph.add_node(module_name(path))
        graph.add_edges_from((module_name(path), target) for target in imported(path, known))
    return graph


def test_the_import_graph_has_no_cycles():
    graph = import_graph()
    assert graph.number_of_nodes() > 50 and graph.has_edge("densepolicy.sweep.cli", "densepolicy.sweep.plan")
    cycles = list(nx.simple_cycles(graph))
    assert not cycles, f"{len(cycles)} import cycles, for example {' -> '.join(cycles[0] + cycles[0][:1])}"


def test_the_packages_import_one_another_one_way():
    """Folded into its subpackage (`params`, `cost`, `sweep`, `heads`...), each module's arrows still never
    lead back: a package that needs another is never needed by it. The top-level modules stay apart."""
    graph = import_graph()

    def part(module: str) -> str:
        parts = module.split(".")
        is_package = len(parts) > 1 and (PACKAGE / parts[1]).is_dir()
        return ".".join(parts[:2]) if is_package else module

    folded = nx.DiGraph((part(a), part(b)) for a, b in graph.edges if part(a) != part(b))
    assert {"densepolicy.params", "densepolicy.cost", "densepolicy.sweep"} <= set(folded)
    cycles = list(nx.simple_cycles(folded))
    assert not cycles, f"{len(cycles)} package cycles, for example {' -> '.join(cycles[0] + cycles[0][:1])}"
