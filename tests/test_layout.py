"""The house: the import graph follows the pipeline, functions stay short, types register.

docs/architecture.md ("The pipeline") states the rules these tests hold the package to.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

import sotseq
from sotseq.tasks.registry import TASK_TYPES

ROOT = Path(sotseq.__file__).resolve().parent

#: The stages, in pipeline order; a module imports only from its stage or earlier ones.
#: The root modules come first (every stage may use them).
STAGES = [
    "errors",
    "limits",
    "_io",
    "_yaml",
    "_jit",
    "_cache",
    "interrupts",
    "progress",
    "cluster",
    "robot",
    "tasks",
    "control",
    "mission",
    "scene",
    "schedule",
    "simulation",
    "constraints",
    "optimization",
    "execution",
    "outputs",
    "jobs",
    "cli",
]
#: The longest function allowed [lines, decorators excluded].
MAX_FUNCTION_LINES = 120


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _runtime_nodes(tree: ast.AST) -> list[ast.AST]:
    """Every node, except those under ``if TYPE_CHECKING:`` (annotations only, never run)."""
    out, todo = [], [tree]
    while todo:
        node = todo.pop()
        out.append(node)
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            todo.extend(node.orelse)
            continue
        todo.extend(ast.iter_child_nodes(node))
    return out


def _imports() -> dict[str, set[tuple[str, str | None]]]:
    """Each module's sotseq imports that run (module-level and local): (module, name).

    Imports under ``if TYPE_CHECKING:`` serve annotations only and are left out.
    """
    graph: dict[str, set[tuple[str, str | None]]] = defaultdict(set)
    for name, path in MODULES.items():
        for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.ImportFrom)
                and node.module
                and node.module.startswith("sotseq")
            ):
                for alias in node.names:
                    full = f"{node.module}.{alias.name}"
                    if full in MODULES:  # `from sotseq.outputs import plots`
                        graph[name].add((full, None))
                    else:
                        graph[name].add((node.module, alias.name))
            elif isinstance(node, ast.Import):
                graph[name].update(
                    (a.name, None) for a in node.names if a.name.startswith("sotseq")
                )
    return graph


IMPORTS = _imports()


def _stage(module: str) -> int | None:
    parts = module.split(".")
    return STAGES.index(parts[1]) if len(parts) > 1 and parts[1] in STAGES else None


def test_the_checker_sees_the_package() -> None:
    assert {"sotseq.simulation.reference", "sotseq.tasks.gaze", "sotseq.cli.main"} <= set(MODULES)
    assert ("sotseq.simulation.result", "SimulationResult") in IMPORTS[
        "sotseq.simulation.reference"
    ]
    packages = {m.split(".")[1] for m in MODULES if m.count(".") >= 1}
    assert packages <= set(STAGES) | {"scenes"}, packages - set(STAGES)


def test_no_import_cycle() -> None:
    graph = {m: {d for d, _ in deps if d in MODULES} for m, deps in IMPORTS.items()}
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                cycle = [*path[path.index(d) :], d] if d in path else [m, d]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d, [*path, d])
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m, [m])


def test_imports_follow_the_pipeline() -> None:
    upward = [
        f"{m} -> {d}"
        for m, deps in IMPORTS.items()
        for d, _ in deps
        if d in MODULES and (s := _stage(m)) is not None and (t := _stage(d)) is not None and t > s
    ]
    assert not upward, "imports from a later stage: " + "; ".join(sorted(upward))


def test_no_module_imports_another_modules_private_name() -> None:
    private = [
        f"{m} imports {name} from {d}"
        for m, deps in IMPORTS.items()
        for d, name in deps
        if name and name.startswith("_") and not name.startswith("__")
    ]
    assert not private, "; ".join(sorted(private))


def test_functions_are_short() -> None:
    long = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{name}.{node.name} ({lines} lines)")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: " + ", ".join(sorted(long))


def test_the_package_root_exports_the_main_api() -> None:
    for name in sotseq.__all__:
        assert getattr(sotseq, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = sotseq.nope  # type: ignore[attr-defined]


def test_every_task_type_is_in_the_every_task_mission(every_task_mission) -> None:  # type: ignore[no-untyped-def]
    mission, _ = every_task_mission
    assert {t.type for t in mission.tasks} == set(TASK_TYPES)


def test_each_type_is_registered_once_by_its_own_module() -> None:
    from sotseq.tasks import frame, gaze, hinge, joint

    declared = [t.name for module in (joint, frame, gaze, hinge) for t in module.TYPES]
    assert declared == list(TASK_TYPES)
    assert len(set(declared)) == len(declared)
    for module, kernels in (
        (joint, ["joint_error"]),
        (frame, ["frame_error", "frame_tangent_setup", "frame_tangent_dJ"]),
        (gaze, ["gaze_error", "gaze_tangent_setup", "gaze_tangent_dJ"]),
        (hinge, ["hinge_error", "hinge_tangent_setup", "hinge_tangent_dJ"]),
    ):
        for t in module.TYPES:
            assert t.build.__module__ == t.check.__module__ == module.__name__, t.name
        for name in kernels:  # the compiled kernel and tangent beside the reference task
            assert getattr(module, name).py_func.__module__ == module.__name__, name
