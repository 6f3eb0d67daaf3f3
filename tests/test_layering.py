"""The layers and folders of docs/architecture.md: who may import whom.

Every import of a flymimic module counts, at the top of a file or inside a function.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).parents[1] / "src" / "flymimic"

# a task's subpackages, each with the task subpackages it may import (itself included)
TASK_LAYERS = {
    "drone": {
        "world": {"world"},
        "data": {"data"},
        "policies": {"world", "data", "policies"},
        "eval": {"world", "data", "policies", "eval"},
        "learn": {"world", "data", "policies", "eval", "learn"},
        "benchmark": {"world", "data", "policies", "eval", "learn", "benchmark"},
    },
    "flies": {
        "world": {"world"},
        "reference": {"world", "reference"},
        "data": {"world", "data"},
        "policies": {"world", "reference", "data", "policies"},
        "eval": {"world", "reference", "data", "policies", "eval"},
        "benchmark": {"world", "reference", "data", "policies", "eval", "benchmark"},
    },
}
# the layers below the tasks, each with the top-level packages it may import
BASE_LAYERS = {
    "common": {"common"},
    "deploy": {"deploy"},  # runs exported files on a robot: no torch, no other flymimic code
    "nn": {"common", "nn"},
    "train": {"common", "nn", "train"},
}
# above the tasks: what each may import (packages, or a task's subpackages)
TOP_LAYERS = {
    "export": {
        *BASE_LAYERS,
        "export",
        "drone.data",
        "drone.policies",
        "drone.world",
        "flies.world",
        "flies.data",
        "flies.policies",
    },
}


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        yield path, ".".join(p for p in parts if p != "__init__")


def _imports(path: Path, module: str) -> set[str]:
    """The flymimic modules ``path`` imports, absolute."""
    found = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + [base]
                ).strip(".")
            found |= {base} | {f"{base}.{a.name}" for a in node.names}
    return {m for m in found if m == "flymimic" or m.startswith("flymimic.")}


IMPORTS = {module: _imports(path, module) for path, module in _modules()}


def _violations(allowed_for) -> list[str]:
    bad = []
    for module, imported in IMPORTS.items():
        allowed = allowed_for(module.split("."))
        if allowed is None:
            continue
        for target in imported - {"flymimic"}:  # the root holds the version and save/load
            if not any(target == a or target.startswith(a + ".") for a in allowed):
                bad.append(f"{module} imports {target}")
    return sorted(bad)


def test_base_layers_import_no_task_and_nothing_above_them():
    def allowed(parts):
        if len(parts) > 1 and parts[1] in BASE_LAYERS:
            return {f"flymimic.{p}" for p in BASE_LAYERS[parts[1]]}
        return None

    assert _violations(allowed) == []


@pytest.mark.parametrize("task", sorted(TASK_LAYERS))
def test_task_subpackages_import_only_those_below_them(task):
    layers = TASK_LAYERS[task]

    def allowed(parts):
        if len(parts) > 2 and parts[1] == task and parts[2] in layers:
            inside = {f"flymimic.{task}.{p}" for p in layers[parts[2]]}
            return inside | {f"flymimic.{p}" for p in BASE_LAYERS}
        return None

    assert _violations(allowed) == []


def test_export_imports_only_the_layers_and_task_policies_below_it():
    def allowed(parts):
        if len(parts) > 1 and parts[1] in TOP_LAYERS:
            return {f"flymimic.{p}" for p in TOP_LAYERS[parts[1]]}
        return None

    assert _violations(allowed) == []


def test_no_task_imports_the_other():
    def allowed(parts):
        if len(parts) > 1 and parts[1] in TASK_LAYERS:
            return {f"flymimic.{parts[1]}", *(f"flymimic.{p}" for p in BASE_LAYERS)}
        return None

    assert _violations(allowed) == []


def test_train_names_no_task_even_in_a_string():
    named = []
    for path in (SRC / "train").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                if any(f"flymimic.{task}" in node.value for task in TASK_LAYERS):
                    named.append(f"{path.name}:{node.lineno}")
    assert named == []


@pytest.mark.slow
def test_file_format_modules_import_no_simulator():
    code = (
        "import sys, flymimic.drone.data.recording, flymimic.flies.data.formats;"
        "heavy = ('gymnasium', 'pettingzoo', 'moderngl', 'pybullet',"
        " 'flymimic.drone.world', 'flymimic.flies.world.dish_world');"
        "print(sorted(m for m in sys.modules if m.startswith(heavy)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
