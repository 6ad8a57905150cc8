"""The package's layers (ARCHITECTURE.md): each module imports only from its own layer and the
ones below it, lazy imports inside functions included; the core imports no environment."""

from __future__ import annotations

import ast
import os

import pytest

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "sac_jax")
# Lowest first. The top-level modules are the base, except validation, which checks a config
# against the core's choices, the variants of loop/study.py and the environments' names.
LAYERS = ["base", "core", "loop", "run", "tools"]
TOP_LEVEL = {"validation": "loop"}


def layer_of(module: str) -> str | None:
    """`sac_jax.core.agent` -> core; None for what is not sac_jax."""
    parts = module.split(".")
    if parts[0] != "sac_jax":
        return None
    if len(parts) == 1:
        return "base"
    if parts[1] in LAYERS:
        return parts[1]
    return TOP_LEVEL.get(parts[1], "base")


def modules():
    for folder, _, files in os.walk(ROOT):
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                relative = os.path.relpath(path, os.path.dirname(ROOT))[: -len(".py")]
                yield relative.replace(os.sep, ".").removesuffix(".__init__"), path


def imports(path: str) -> list[str]:
    """Every module an import in the file names, at any depth; `from a import b` gives a.b as
    well, since b may be a module."""
    tree = ast.parse(open(path).read())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append(node.module)
            found += [f"{node.module}.{alias.name}" for alias in node.names]
    return found


def upward_imports(module: str, path: str) -> list[str]:
    own = LAYERS.index(layer_of(module))
    bad = []
    for name in imports(path):
        layer = layer_of(name)
        if layer is not None and name != "sac_jax" and LAYERS.index(layer) > own:
            bad.append(name)
        if name.split(".")[0] == "envs" and own <= LAYERS.index("core"):
            bad.append(name)
    return bad


@pytest.mark.parametrize("module, path", list(modules()), ids=[m for m, _ in modules()])
def test_a_module_imports_nothing_from_a_layer_above_its_own(module, path):
    if module == "sac_jax":  # the package's API names, each loaded from its layer on first use
        return
    assert upward_imports(module, path) == []


def test_every_layer_has_modules():
    assert {layer_of(m) for m, _ in modules()} == set(LAYERS)


def test_the_environments_import_nothing_of_sac_jax():
    folder = os.path.join(os.path.dirname(ROOT), "envs")
    paths = [os.path.join(d, f) for d, _, files in os.walk(folder) for f in files if f.endswith(".py")]
    assert paths
    assert [(p, n) for p in paths for n in imports(p) if n.split(".")[0] == "sac_jax"] == []


def test_no_two_modules_import_each_other_even_through_a_chain():
    """No import cycle, counting every import in a file (lazy and type-only ones too)."""
    found = dict(modules())
    graph = {m: {n for n in imports(p) if n in found and n not in (m, "sac_jax")} for m, p in found.items()}
    state: dict[str, str] = {}
    cycles = []

    def visit(module: str, path: list[str]) -> None:
        state[module] = "open"
        for other in sorted(graph[module]):
            if state.get(other) == "open":
                cycles.append([*path[path.index(other) :], other])
            elif other not in state:
                visit(other, [*path, other])
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert cycles == []
