"""The packages import downward only (the layer order of docs/architecture.md).

Two checks per layer: every ``import`` statement in its source (deferred imports inside
functions included) names nothing above it, and importing the layer in a fresh
interpreter loads nothing above it (what the statements pull in transitively).
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Bottom to top; a layer may import itself and anything before it. app.cli sits with the
# commands it dispatches to, and the bare ``app`` package (its __init__) imports nothing.
LAYERS = [
    "nav_core",
    "robot_link",
    "app.common",
    "app.study",
    "app.control",
    "app.store",
    "app.view",
    "app.recording",
    "app.analysis",
    "app.sweep",
    "app.lab",
    "app.web",
    "app.commands",
]
TOP = {"app.cli": "app.commands"}


def layer_of(module: str) -> str | None:
    """The layer ``module`` belongs to (None: outside the project, or the bare ``app``)."""
    if module in TOP:
        return TOP[module]
    for layer in LAYERS:
        if module == layer or module.startswith(layer + "."):
            return layer
    return None


def above(layer: str) -> list[str]:
    return LAYERS[LAYERS.index(layer) + 1:]


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_names(path: Path, root: Path = ROOT) -> set[str]:
    """Every module an import statement in ``path`` names (relative ones resolved)."""
    here = module_name(path, root).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = ".".join([*base, *(node.module.split(".") if node.module else [])])
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def sources(layer: str) -> list[Path]:
    top = ROOT / Path(*layer.split("."))
    files = sorted(top.rglob("*.py")) if top.is_dir() else [top.with_suffix(".py")]
    extra = [ROOT / Path(*m.split(".")).with_suffix(".py") for m, owner in TOP.items() if owner == layer]
    return files + extra


def test_the_layer_list_covers_every_package_of_the_project():
    packages = {module_name(p.parent) for p in ROOT.glob("*/**/__init__.py")
                if p.relative_to(ROOT).parts[0] in ("app", "nav_core", "robot_link")}
    unplaced = sorted(p for p in packages if p != "app" and layer_of(p) is None)
    assert not unplaced, f"packages missing from LAYERS: {unplaced}"


@pytest.mark.parametrize("layer", LAYERS)
def test_no_import_statement_points_up_a_layer(layer):
    forbidden = above(layer)
    upward = []
    for path in sources(layer):
        for name in sorted(imported_names(path)):
            target = layer_of(name)
            if target in forbidden:
                upward.append(f"{path.relative_to(ROOT)} imports {name} ({target})")
    assert not upward, "\n".join(upward)


@pytest.mark.parametrize("layer", LAYERS)
def test_importing_a_layer_loads_nothing_above_it(layer):
    modules = [module_name(p) for p in sources(layer) if p.name != "__main__.py"]
    probe = ("import importlib, json, sys\n"
             f"for m in {modules!r}:\n"
             "    importlib.import_module(m)\n"
             "print(json.dumps(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True,
                         timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    loaded = json.loads(out.stdout.splitlines()[-1])
    upward = sorted(m for m in loaded if layer_of(m) in above(layer))
    assert not upward, f"importing {layer} loaded {upward}"


def test_the_checker_sees_an_upward_import(tmp_path):
    """The static check is not vacuous: a deferred upward import in a function is found."""
    pkg = tmp_path / "nav_core"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    bad = pkg / "bad.py"
    bad.write_text("def f():\n    from app.web import server\n    from . import ok\n")
    names = imported_names(bad, root=tmp_path)
    assert "app.web.server" in names and "nav_core.ok" in names
    assert layer_of("app.web.server") in above("nav_core")
