"""The package's layers: a module never imports a higher layer (ARCHITECTURE.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import nfp

PACKAGE = Path(nfp.__file__).parent
# Lowest first. A module may import its own layer and the layers below it.
LAYERS = ("base", "physics", "io", "capture", "learn", "testing", "evaluation", "app", "api")
BASE = {"nfp.errors", "nfp.registry", "nfp.plugins", "nfp._resources"}


def layer_of(module: str) -> int:
    """The rank of module ``nfp.X...`` in :data:`LAYERS`."""
    if module == "nfp":
        return LAYERS.index("api")
    if module in BASE:
        return 0
    if module == "nfp.__main__":
        return LAYERS.index("app")
    top = module.split(".")[1]
    if top not in LAYERS:
        raise AssertionError(f"{module} belongs to no layer: add it to LAYERS or BASE")
    return LAYERS.index(top)


def module_name(file: Path) -> str:
    parts = file.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(source: str) -> list[tuple[int, str]]:
    """``(line, nfp module)`` of every import in ``source``, nested ones included."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "nfp"]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and (
                node.module.split(".")[0] == "nfp"):
            if node.module == "nfp":  # `from nfp import io`: the submodules themselves
                found += [(node.lineno, f"nfp.{a.name}") for a in node.names
                          if a.name != "__version__"]
            else:
                found.append((node.lineno, node.module))
    return found


def violations(sources: dict[str, str]) -> list[str]:
    """One line per upward import in ``{module name: source}``."""
    bad = []
    for own, source in sources.items():
        for line, target in imports(source):
            if layer_of(target) > layer_of(own):
                bad.append(f"{own}:{line}: ({LAYERS[layer_of(own)]}) imports {target} "
                           f"({LAYERS[layer_of(target)]})")
    return bad


def test_no_module_imports_a_higher_layer() -> None:
    sources = {module_name(f): f.read_text() for f in sorted(PACKAGE.rglob("*.py"))}
    assert len(sources) > 30
    assert violations(sources) == []


def test_the_check_sees_an_upward_import() -> None:
    """The check itself can fail: a physics module that imports the app is caught, also
    when the import is nested in a function; the layer's own and lower imports are not."""
    source = ("from nfp.errors import ConfigError\nfrom nfp.physics import svbrdf\n"
              "def f():\n    from nfp.app.runner import run\n    return run\n")
    assert violations({"nfp.physics.probe": source}) == [
        "nfp.physics.probe:4: (physics) imports nfp.app.runner (app)"]
