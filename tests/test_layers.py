"""The package's imports flow one way (docs/architecture.md): a module imports only from its own
subpackage or from layers below it; nothing imports the daemon or the command line; the
standard-library-only modules stay so.  Type-only imports (``if TYPE_CHECKING:``) do not count:
they do not run."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "mecanum_drive"

#: Layers, lowest first.  A unit is a subpackage or a top-level module of mecanum_drive.
LAYERS: tuple[frozenset[str], ...] = tuple(
    frozenset(layer.split())
    for layer in (
        "__init__ errors throttle schema plain_data",  # foundations, standard library only
        "core",  # wheel names, SE(2), kinematics
        "config",  # the YAML schema
        "command",  # the command path, pure
        "bus",  # the hardware port and its two ends
        "odometry",  # the feedback path's estimator
        "runtime",  # the thin shell: wiring, loop, health, replay, signals, logs
        "telemetry",  # the drive's data as ROS 2 messages: MCAP, Foxglove
        "ipc",  # local sockets
        "api",  # the daemon's wire schema and client
        "sim",  # the simulated boards
        "daemon jog monitor demo ros2",  # the programs
        "cli __main__",  # the command line
    )
)
RANK = {unit: rank for rank, layer in enumerate(LAYERS) for unit in layer}
#: Units of one layer that are separate programs: neither imports the other.
PROGRAMS = frozenset({"daemon", "jog", "monitor", "demo", "ros2"})
#: Modules whose imports must stay in the standard library (the API client is light).
STDLIB_ONLY = ("errors", "schema", "plain_data", "api")


def _unit(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "mecanum_drive":
        return None
    return parts[1] if len(parts) > 1 else "__init__"


def _runtime_imports(tree: ast.Module) -> list[str]:
    """Every module imported where the import runs (not under ``if TYPE_CHECKING:``)."""
    found: list[str] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and ast.unparse(node.test) in (
            "TYPE_CHECKING",
            "typing.TYPE_CHECKING",
        ):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append(node.module)
        elif isinstance(node, ast.Import):
            found.extend(alias.name for alias in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _modules() -> list[tuple[str, list[str]]]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        name = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        out.append((name, _runtime_imports(ast.parse(path.read_text(encoding="utf-8")))))
    return out


def test_layers_name_every_unit_of_the_package() -> None:
    units = {_unit(name) for name, _ in _modules()}
    assert units <= set(RANK), f"not in LAYERS: {sorted(units - set(RANK))}"


def test_imports_flow_one_way() -> None:
    wrong = []
    for name, imports in _modules():
        me = _unit(name)
        assert me is not None
        for target in imports:
            other = _unit(target)
            if other is None or other == me:
                continue
            upward = RANK[other] > RANK[me]
            sideways = other in PROGRAMS and me in PROGRAMS
            if upward or sideways or (other in ("daemon", "cli") and me not in ("cli", "__main__")):
                wrong.append(f"{name} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_firmware_proto_never_imports_mecanum_drive() -> None:
    root = PACKAGE.parent / "firmware_proto"
    wrong = [
        f"{path.name} imports {target}"
        for path in sorted(root.rglob("*.py"))
        for target in _runtime_imports(ast.parse(path.read_text(encoding="utf-8")))
        if _unit(target) is not None
    ]
    assert not wrong, wrong


@pytest.mark.parametrize("unit", STDLIB_ONLY)
def test_light_modules_import_only_the_standard_library_and_each_other(unit: str) -> None:
    import sys

    allowed = set(sys.stdlib_module_names)
    wrong = []
    for name, imports in _modules():
        if _unit(name) != unit:
            continue
        for target in imports:
            top = target.split(".")[0]
            if top == "mecanum_drive":
                if _unit(target) not in (*STDLIB_ONLY, unit):
                    wrong.append(f"{name} imports {target}")
            elif top not in allowed and top != "__future__":
                wrong.append(f"{name} imports {target}")
    assert not wrong, wrong
