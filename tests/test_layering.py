"""The package's rooms import one way (``uavfuse/__init__``'s docstring): read from the sources, lazy
imports inside functions included, so a violation fails here before it becomes a cycle."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "uavfuse"


def imports_of(room: str) -> dict[str, set[str]]:
    """{module path: the ``uavfuse.*`` modules it imports} for every module of ``room`` (a subpackage
    or a module, relative to the package)."""
    path = PACKAGE / room
    files = sorted(path.rglob("*.py")) if path.is_dir() else [path.with_suffix(".py")]
    found = {}
    for file in files:
        names = set()
        for node in ast.walk(ast.parse(file.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module)
        found[str(file.relative_to(PACKAGE))] = {n for n in names if n.startswith("uavfuse.")}
    return found


def rooms_of(modules: set[str]) -> set[str]:
    return {m.split(".")[1] for m in modules}


@pytest.mark.parametrize(
    ("room", "allowed"),
    [
        ("names", set()),
        ("errors", set()),
        ("evidential", {"evidential", "names"}),
        ("metrics", {"metrics"}),
    ],
)
def test_the_lowest_rooms_import_only_what_they_may(room, allowed):
    for module, imported in imports_of(room).items():
        assert rooms_of(imported) <= allowed, f"{module} imports {sorted(imported)}"


@pytest.mark.parametrize("room", ["fusion", "evaluation", "records", "evidential", "metrics", "data"])
def test_the_maths_imports_no_study_machinery_tracker_or_command(room):
    above = {"workflow", "studies", "tracker", "switching", "streaming", "stages", "cli", "bench", "report"}
    for module, imported in imports_of(room).items():
        assert not rooms_of(imported) & above, f"{module} imports {sorted(imported)}"


def test_the_workflow_imports_no_study_and_a_study_no_other_study():
    for module, imported in imports_of("workflow").items():
        assert "studies" not in rooms_of(imported) and "uavfuse.cli" not in imported, module
    studies = ("main", "robustness", "detect_track")
    for study in studies:
        for module, imported in imports_of(f"studies/{study}").items():
            others = {m for m in imported if m.split(".")[2:3] and m.split(".")[2] in set(studies) - {study}}
            assert not others, f"{module} imports {sorted(others)}"


def test_only_the_cli_imports_the_studies():
    for room in [p.stem for p in PACKAGE.iterdir() if p.stem not in ("studies", "cli", "__pycache__")]:
        for module, imported in imports_of(room).items():
            assert "studies" not in rooms_of(imported), f"{module} imports {sorted(imported)}"
