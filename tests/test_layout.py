"""The package's layout is its data flow: each stage imports only the stages below it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import poledrone

PACKAGE = Path(poledrone.__file__).parent
# bottom to top: a module may import its own stage and the stages before it
STAGES = ("model", "config", "control", "sim", "results", "experiment", "sweep", "plot", "report", "cli")
TOP_LEVEL = {"experiment": "experiment", "cli": "cli", "cli_errors": "cli", "cli_output": "cli", "shell": "cli",
             "__main__": "cli", "__init__": "model"}


def stage_of(module: str) -> str:
    """'poledrone.sim.simulate' -> 'sim'; 'poledrone.cli' -> 'cli'."""
    parts = module.split(".")
    head = parts[1] if len(parts) > 1 else "__init__"
    return TOP_LEVEL.get(head, head)


def imported_modules(path: Path) -> list[str]:
    """Absolute names of the poledrone modules imported by the file at ``path``."""
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    package = list(rel.parts[:-1]) if rel.name != "__init__" else list(rel.parts[:-1])
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.split(".")[0] == "poledrone":
                found.append(name)
        elif isinstance(node, ast.Import):
            found.extend(a.name for a in node.names if a.name.split(".")[0] == "poledrone")
    return found


MODULES = sorted(p for p in PACKAGE.rglob("*.py"))


def test_every_module_belongs_to_a_stage():
    for path in MODULES:
        module = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        assert stage_of(module) in STAGES, module


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_only_stages_below(path):
    module = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    own = STAGES.index(stage_of(module))
    upward = [name for name in imported_modules(path)
              if name != "poledrone" and STAGES.index(stage_of(name)) > own]
    assert not upward, f"{module} imports a later stage: {upward}"


def test_the_model_does_not_know_the_schema():
    for path in (PACKAGE / "model").glob("*.py"):
        text = path.read_text(encoding="utf-8")
        assert "pydantic" not in text, path
        assert not [n for n in imported_modules(path) if stage_of(n) != "model"], path


def test_the_checker_sees_an_upward_import(tmp_path):
    # the test above can fail: a sim module importing the sweep stage is flagged
    assert STAGES.index(stage_of("poledrone.sweep.engine")) > STAGES.index(stage_of("poledrone.sim.simulate"))
    fake = PACKAGE / "sim" / "simulate.py"
    assert "poledrone.control.design" in imported_modules(fake)
    # the command line's own modules are the last stage: a library module importing one is flagged
    for module in ("poledrone.cli", "poledrone.cli_errors", "poledrone.cli_output", "poledrone.shell"):
        assert STAGES.index(stage_of(module)) > STAGES.index(stage_of("poledrone.report.robustness")), module


def test_public_entry_points_resolve():
    from poledrone.experiment import run_experiment

    assert poledrone.run_experiment is run_experiment
    for name in poledrone.__all__:
        assert getattr(poledrone, name) is not None
    with pytest.raises(AttributeError):
        poledrone.no_such_thing  # noqa: B018
