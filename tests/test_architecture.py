"""The import graph of lcla's four packages, read from the source: no cycles, and arrows point one way.

Every ``import`` and ``from ... import`` statement counts, at module level and inside functions (an import
moved into a function still runs, and a cycle hidden that way is still a cycle); relative imports are
resolved against the importing module's package. ``from package import name`` is an edge to
``package.name`` when that is a module, else to the package itself. The parent packages that Python
runs on the way (``recorders/__init__.py`` for ``recorders.sim.env``) are not edges.

The layering (docs/architecture.md): ``hub_cards -> models -> recorders -> lcla_data``; nothing in
``lcla_data`` imports the others. Inside ``recorders/sim`` the layers are ``SIM_LAYERS`` below; inside ``models``
the backbone interface and the packages that use it import what ``MODELS_MAY_IMPORT`` allows.

First-party imports sit at the top of their module. One inside a function carries ``# lazy: <library>``, naming the
``HEAVY`` library (or numpy: ``DEFERRABLE``) it keeps out of its module's import, checked from the source: one that
the imported module, its packages or what they import in turn import at their top, and the importing module does
not import already. Or ``# lazy: upward`` for an ``UPWARD_EXCEPTIONS`` arrow, or ``# lazy: __main__`` for a package
importing its own console script's module (``python -m`` would find it imported already).
"""

from __future__ import annotations

import ast
import re
import tomllib
from collections.abc import Iterator
from functools import cache
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("lcla_data", "recorders", "models", "hub_cards")  # lowest first
MAY_IMPORT = {  # package -> the packages its modules may import (DESIGN.md, "Layout and layering")
    "lcla_data": {"lcla_data"},
    "recorders": {"recorders", "lcla_data"},
    "models": {"models", "recorders", "lcla_data"},
    "hub_cards": set(PACKAGES),
}
# The one place arrows may point up, each with its reason. All are card exports: a producer that writes or
# pushes an artefact fills its Hub card with the one card generator (hub_cards), inside the exporting function.
UPWARD_EXCEPTIONS = {
    ("recorders.record", "hub_cards.dataset"): "lcla-record --push_to_hub uploads the dataset with its card",
    ("recorders.expert.train", "hub_cards.expert"): "lcla-train-expert's export writes the expert's card",
    ("recorders.expert.analysis", "hub_cards.expert"): "lcla-expert-analysis --update_card rewrites the card",
    ("models.train", "hub_cards.models"): "lcla-train --push_to_hub uploads the policy with its card",
    ("models.demo", "hub_cards"): "lcla-demo ends by writing every card of its run (write_cards)",
    ("models.results", "hub_cards"): "make results ships its policies with their cards (write_cards)",
    ("models.online", "hub_cards"): "lcla-align-online --ship ships its last round with its card (write_cards)",
}
# Function-level first-party imports not yet hoisted or marked ``# lazy: <library>``, in modules that were being
# edited elsewhere when the rest were (issue 23; with the modules split off them since): module -> how many. Only
# ever shrinks.
UNMARKED_LAZY_IMPORTS = {
    "models.embeddings.build": 1,
    "models.embeddings.cache": 4,
    "models.pretraining.architecture": 4,
    "models.pretraining.pretrain": 2,
    "models.pretraining.validation": 1,
    "recorders.agents": 1,
    "recorders.expert.analysis": 4,
    "recorders.expert.planner": 2,
    "recorders.expert.room_pool": 1,
    "recorders.runner": 1,
}
# Import cycles not cut yet: each a set of modules (a strongly connected component). Only ever shrinks.
ALLOWED_CYCLES: list[frozenset[str]] = []
# models: the backbone interface and what uses it, each its own package (docs/architecture.md, "Inside models").
# A module of one of these imports only modules of the first-party packages and modules beside its name (and its own).
MODELS_MAY_IMPORT = {
    "models.backbones": ("lcla_data",),  # interface, families, loading, tiny models: no simulator, no training
    "models.embeddings": ("models.backbones", "lcla_data"),  # the embedding cache lcla-train reads
    "models.pretraining": ("models.backbones", "models.run_log", "recorders", "lcla_data"),  # how lcla-tiny was made
    "models.run_log": (),  # a training run's logs and checkpoints (lcla-train, lcla-pretrain-backbone)
}
# recorders/sim, lowest first: a module imports only modules of its own layer or lower ones (no cycles within).
SIM_LAYERS = (
    ("room_spec", "catalogue", "reward", "config", "room_writer", "controllers"),  # data (controllers: no imports)
    ("mjcf", "scene"),  # scene building: the MJCF and the compiled scene's set-up (handles, placement, lights)
    ("occupancy", "visibility", "geodesic", "spec_geometry", "start_pose", "pursuit", "topdown"),  # geometry
    ("procedural", "rooms"),  # rooms: load_room, generation, validated through geometry
    ("env", "layout", "lerobot_env", "__init__", "room_cli"),  # the env, what reads it, the package and its CLI
)


# Third-party libraries slow to import (0.1-10 s each): a module imports them inside the function that needs them,
# and a first-party module that imports one at its top is itself imported inside functions, its line marked
# ``# lazy: <library>`` (docs/conventions.md). Every other first-party import sits at the top of its module.
HEAVY = ("torch", "transformers", "lerobot", "mujoco", "rerun", "stable_baselines3", "datatrove")
# numpy is not one (most modules import it at their top), but lcla-train imports it for nothing before its command
# runs: its --help answers in 0.3 s without it, 0.5 s with it (two busy cores), so an import may defer it, marked.
DEFERRABLE = (*HEAVY, "numpy")
LAZY_MARK = re.compile(r"#\s*lazy:\s*([\w.]+)")  # ``# lazy: torch``; ``# lazy: upward``; ``# lazy: __main__``
# The console scripts' modules (pyproject.toml). A package's __init__ imports one only inside a function, marked
# ``# lazy: __main__``: ``python -m hub_cards.cli`` runs the package first, and would find the module imported already.
SCRIPT_MODULES = {
    entry.split(":")[0] for entry in tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"].values()
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def modules() -> dict[str, Path]:
    """Every first-party module name -> its file."""
    return {_module_name(path): path for package in PACKAGES for path in sorted((REPO / package).rglob("*.py"))}


def _targets(module: str, node: ast.Import | ast.ImportFrom) -> Iterator[str]:
    known = modules()

    def first_party(name: str) -> str | None:  # the longest prefix of ``name`` that is one of our modules
        parts = name.split(".")
        while parts and ".".join(parts) not in known:
            parts.pop()
        return ".".join(parts) or None

    if isinstance(node, ast.Import):
        for alias in node.names:
            if (target := first_party(alias.name)) is not None:
                yield target
        return
    base = node.module or ""
    if node.level:  # relative: against the importing module's package (a package is its own __init__)
        package = module.split(".") if modules()[module].name == "__init__.py" else module.split(".")[:-1]
        anchor = package[: len(package) - (node.level - 1)]
        base = ".".join([*anchor, *([base] if base else [])])
    if first_party(base) is None:
        return
    for alias in node.names:
        yield f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else first_party(base)


@cache
def import_graph() -> dict[str, dict[str, list[int]]]:
    """module -> {imported module: [line numbers]} for every first-party import, wherever it sits."""
    graph: dict[str, dict[str, list[int]]] = {}
    for module, path in modules().items():
        edges = graph.setdefault(module, {})
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import | ast.ImportFrom):
                for target in set(_targets(module, node)) - {module}:
                    edges.setdefault(target, []).append(node.lineno)
    return graph


def cycles(graph: dict[str, dict[str, list[int]]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(frozenset(component))
    return found


def _describe(component: frozenset[str], graph: dict[str, dict[str, list[int]]]) -> str:
    arrows = [
        f"    {a} -> {b} (line {', '.join(map(str, graph[a][b]))})"
        for a in sorted(component)
        for b in sorted(graph[a])
        if b in component
    ]
    return f"  {len(component)} modules: {', '.join(sorted(component))}\n" + "\n".join(arrows)


def _package(module: str) -> str:
    return module.split(".")[0]


def _sim_layer(module: str) -> int | None:
    if module == "recorders.sim":
        module = "recorders.sim.__init__"
    if not module.startswith("recorders.sim."):
        return None
    name = module.removeprefix("recorders.sim.")
    return next(i for i, layer in enumerate(SIM_LAYERS) if name in layer)


def _within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def _models_package(module: str) -> str | None:
    """The ``MODELS_MAY_IMPORT`` entry ``module`` belongs to, if any."""
    return next((package for package in MODELS_MAY_IMPORT if _within(module, package)), None)


@cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), str(path))


def _runs_at_import(tree: ast.Module) -> Iterator[ast.Import | ast.ImportFrom]:
    """The import statements a module runs when it is imported: its body's, its classes' and those of its ``if``,
    ``try`` and ``with`` blocks; not its functions' nor an ``if TYPE_CHECKING:`` block's."""
    work: list[ast.AST] = list(tree.body)
    while work:
        node = work.pop()
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        elif isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            work.extend(node.orelse)
        elif not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            work.extend(
                child for child in ast.iter_child_nodes(node) if isinstance(child, ast.stmt | ast.excepthandler)
            )


def _inside_functions(tree: ast.Module) -> list[ast.Import | ast.ImportFrom]:
    """The import statements inside a function (or a method), each once, in the file's order."""
    found = {
        id(node): node
        for function in ast.walk(tree)
        if isinstance(function, ast.FunctionDef | ast.AsyncFunctionDef)
        for node in ast.walk(function)
        if isinstance(node, ast.Import | ast.ImportFrom)
    }
    return sorted(found.values(), key=lambda node: node.lineno)


@cache
def _lazy_exports(package: str) -> dict[str, str]:
    """name -> module, for a package whose ``__getattr__`` imports a name's module on first use (``models.backbones``,
    ``recorders.expert``: a table of ``{"load_backbone": "loading", ...}``)."""
    path = modules()[package]
    tree = _tree(path)
    if path.name != "__init__.py" or not any(
        isinstance(node, ast.FunctionDef) and node.name == "__getattr__" for node in tree.body
    ):
        return {}
    return {
        key.value: f"{package}.{value.value}"
        for node in tree.body
        if isinstance(node, ast.Assign | ast.AnnAssign) and isinstance(node.value, ast.Dict)
        for key, value in zip(node.value.keys, node.value.values, strict=True)
        if isinstance(key, ast.Constant) and isinstance(value, ast.Constant) and f"{package}.{value.value}" in modules()
    }


def _loads(module: str, node: ast.Import | ast.ImportFrom) -> set[str]:
    """The first-party modules an import statement runs: its targets, a lazy package's modules of the names it takes,
    and the packages above each (Python runs ``recorders/sim/__init__.py`` for ``recorders.sim.config``)."""
    loaded = set(_targets(module, node))
    if isinstance(node, ast.ImportFrom):
        for package in set(loaded):
            loaded |= {_lazy_exports(package)[a.name] for a in node.names if a.name in _lazy_exports(package)}
    return _with_packages(loaded)


def _with_packages(names: set[str]) -> set[str]:
    """The modules and the first-party packages above each (``recorders`` and ``recorders.sim`` for ``.sim.env``)."""
    return {".".join(m.split(".")[:i]) for m in names for i in range(1, m.count(".") + 2)} & modules().keys()


def _heavy_names(node: ast.Import | ast.ImportFrom) -> set[str]:
    names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""] * (not node.level)
    return {name.split(".")[0] for name in names} & set(DEFERRABLE)


@cache
def heavy_at_import(module: str) -> frozenset[str]:
    """The ``DEFERRABLE`` libraries that importing ``module`` (or running a script of ``_scripts()``) imports: at its
    top, its packages' tops and those of every first-party module these import in turn."""
    seen: set[str] = set()
    work = [module]
    heavy: set[str] = set()
    while work:
        current = work.pop()
        if current in seen:
            continue
        seen.add(current)
        work.extend(_with_packages({current}))
        for node in _runs_at_import(_tree({**modules(), **_scripts()}[current])):
            heavy |= _heavy_names(node)
            work.extend(_loads(current, node))
    return frozenset(heavy)


def _scripts() -> dict[str, Path]:
    """``scripts/*.py`` by module name: they import the packages, nothing imports them."""
    return {f"scripts.{path.stem}": path for path in sorted((REPO / "scripts").glob("*.py"))}


# ------------------------------------------------------------------------------------------------ the graph
def test_the_graph_resolves_relative_and_function_level_imports():
    graph = import_graph()
    assert "lcla_data.schema" in graph["lcla_data.dataset"]  # ``from . import schema``
    assert "recorders.sim.config" in graph["recorders.sim.mjcf"]  # ``from .config import ...``
    assert "lcla_data.integrity" in graph["lcla_data.dataset"]  # ``from .integrity import check_pointers``
    assert "recorders.prompts" in graph["recorders.sim.lerobot_env"]  # absolute, inside a method
    assert "recorders.sim" in graph["models.eval.jobs"]  # ``from recorders.sim import load_room``: the package


def test_cycles_finds_a_cycle_and_only_the_cycle():
    graph = {"a": {"b": [1]}, "b": {"c": [1]}, "c": {"a": [1]}, "d": {"a": [1]}, "e": {}}
    assert cycles(graph) == [frozenset("abc")]
    assert cycles({"a": {"b": [1]}, "b": {}}) == []


# ------------------------------------------------------------------------------------------------ the rules
def test_no_import_cycles():
    graph = import_graph()
    found = cycles(graph)
    new = [c for c in found if c not in ALLOWED_CYCLES]
    assert not new, "import cycles (cut them by moving the function to the lower module):\n" + "\n".join(
        _describe(c, graph) for c in new
    )
    gone = [sorted(c) for c in ALLOWED_CYCLES if c not in found]
    assert not gone, f"these cycles are gone; remove them from ALLOWED_CYCLES: {gone}"


def test_packages_import_only_downward():
    graph = import_graph()
    upward = [
        (a, b, lines)
        for a, edges in graph.items()
        for b, lines in edges.items()
        if _package(b) not in MAY_IMPORT[_package(a)] and (a, b) not in UPWARD_EXCEPTIONS
    ]
    rule = "models -> recorders -> lcla_data; hub_cards -> all"
    assert not upward, f"imports against the layering ({rule}):\n" + "\n".join(
        f"  {a} -> {b} (line {', '.join(map(str, lines))})" for a, b, lines in upward
    )


def test_upward_exceptions_are_still_needed():
    graph = import_graph()
    stale = [edge for edge in UPWARD_EXCEPTIONS if edge[1] not in graph.get(edge[0], {})]
    assert not stale, f"no longer imported; remove from UPWARD_EXCEPTIONS: {stale}"


def test_lcla_data_imports_no_other_package():
    graph = import_graph()
    leaks = [
        (a, b) for a, edges in graph.items() if _package(a) == "lcla_data" for b in edges if _package(b) != "lcla_data"
    ]
    assert not leaks, leaks


def test_every_sim_module_has_a_layer():
    names = {m.removeprefix("recorders.sim.") for m in modules() if m.startswith("recorders.sim.")} | {"__init__"}
    layered = {name for layer in SIM_LAYERS for name in layer}
    assert names == layered, f"unlayered: {sorted(names - layered)}; gone: {sorted(layered - names)}"


def test_sim_layers_import_only_downward():
    graph = import_graph()
    upward = [
        f"  {a} (layer {_sim_layer(a)}) -> {b} (layer {_sim_layer(b)}), line {', '.join(map(str, lines))}"
        for a, edges in graph.items()
        if _sim_layer(a) is not None
        for b, lines in edges.items()
        if _sim_layer(b) is not None and _sim_layer(b) > _sim_layer(a)
    ]
    assert not upward, "recorders/sim imports against its layers (SIM_LAYERS):\n" + "\n".join(upward)


def test_the_backbone_packages_import_only_what_their_table_allows():
    graph = import_graph()
    wrong = [
        f"  {a} -> {b}, line {', '.join(map(str, lines))}"
        for a, edges in graph.items()
        if (package := _models_package(a)) is not None
        for b, lines in edges.items()
        if not any(_within(b, allowed) for allowed in (package, *MODELS_MAY_IMPORT[package]))
    ]
    assert not wrong, "imports against MODELS_MAY_IMPORT (the backbone interface imports no simulator):\n" + "\n".join(
        wrong
    )


def test_every_models_package_in_the_table_exists():
    missing = [package for package in MODELS_MAY_IMPORT if package not in modules()]
    assert not missing, f"MODELS_MAY_IMPORT names modules that are gone: {missing}"


# ------------------------------------------------------------------------------------------------ lazy imports
def test_lazy_marks_see_through_lazy_packages_and_package_inits():
    assert "torch" in heavy_at_import("models.backbones.base")
    assert "torch" not in heavy_at_import("models.backbones")  # its names load on first use
    assert _lazy_exports("models.backbones")["load_backbone"] == "models.backbones.loading"
    assert "mujoco" in heavy_at_import("recorders.sim.config")  # recorders/sim/__init__.py imports mujoco
    assert heavy_at_import("lcla_data.cli") == frozenset()


def test_lcla_train_and_lcla_dataset_import_no_numpy_before_their_command():
    assert "numpy" not in heavy_at_import("models.train")  # --help in 0.3 s, not 0.5 s (DEFERRABLE)
    assert "numpy" not in heavy_at_import("lcla_data.dataset_cli")


def test_function_level_first_party_imports_name_the_heavy_library_they_defer():
    """A first-party import inside a function is one that would make its module import a ``HEAVY`` library it does
    not import already (``# lazy: torch``) or an ``UPWARD_EXCEPTIONS`` arrow (``# lazy: upward``); every other one
    belongs at the top of the module (docs/conventions.md)."""
    wrong: list[str] = []
    unmarked: dict[str, int] = {}
    for module, path in {**modules(), **_scripts()}.items():
        lines = path.read_text().splitlines()
        own = heavy_at_import(module)
        for node in _inside_functions(_tree(path)):
            targets = set(_targets(module, node)) - {module}
            if not targets:
                continue
            where = f"  {path.relative_to(REPO)}:{node.lineno}: {lines[node.lineno - 1].strip()}"
            marks = [m.group(1) for line in lines[node.lineno - 1 : node.end_lineno] if (m := LAZY_MARK.search(line))]
            deferred = set().union(*(heavy_at_import(m) for m in _loads(module, node))) - own
            upward = any((module, target) in UPWARD_EXCEPTIONS for target in targets)
            if not marks:
                unmarked[module] = unmarked.get(module, 0) + 1
                if module not in UNMARKED_LAZY_IMPORTS:
                    deferred |= {"upward"} if upward else set()
                    wrong.append(
                        f"{where}\n    move it to the top, or mark the heavy library it defers: "
                        f"# lazy: {' / '.join(sorted(deferred)) or '<none: it defers none, move it up>'}"
                    )
            elif marks[0] == "upward":
                if not upward:
                    wrong.append(f"{where}\n    not an UPWARD_EXCEPTIONS arrow")
            elif marks[0] == "__main__":
                if path.name != "__init__.py" or not targets <= set(SCRIPT_MODULES):
                    wrong.append(f"{where}\n    not a package importing one of its console-script modules")
            elif marks[0] not in deferred:
                imports = ", ".join(sorted(deferred)) or f"none of {', '.join(DEFERRABLE)}"
                wrong.append(f"{where}\n    defers {imports} (not {marks[0]}, or it is imported at the top already)")
    assert not wrong, "function-level first-party imports (docs/conventions.md, Imports):\n" + "\n".join(wrong)
    grown = {m: n for m, n in unmarked.items() if m in UNMARKED_LAZY_IMPORTS and n > UNMARKED_LAZY_IMPORTS[m]}
    assert not grown, f"more unmarked function-level imports than UNMARKED_LAZY_IMPORTS allows: {grown}"
    shrunk = {m: unmarked.get(m, 0) for m, n in UNMARKED_LAZY_IMPORTS.items() if unmarked.get(m, 0) < n}
    assert not shrunk, f"fewer unmarked imports now; lower UNMARKED_LAZY_IMPORTS to: {shrunk}"
