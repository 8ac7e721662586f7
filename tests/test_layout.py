"""The physics core never imports the layers built around it (brief, STYLE §1)."""

import ast
import pathlib

import mjvault

PACKAGE = pathlib.Path(mjvault.__file__).resolve().parent
CORE = ("anthropometry", "model", "elastica", "poletable", "kinematics", "initial", "crossing",
        "simulate", "scenario", "torques", "result", "poleforce", "tracker")
OUTER = ("mjvault.optimize", "mjvault.io", "mjvault.plots", "mjvault.render",
         "mjvault.cli", "mjvault.rundir", "mjvault.config", "mjvault.validate",
         "matplotlib", "imageio", "cma")


def imported_modules(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module
            yield from (f"{node.module}.{a.name}" for a in node.names)


def test_core_does_not_import_optimiser_io_plots_or_cli():
    for name in CORE:
        for module in imported_modules(PACKAGE / f"{name}.py"):
            assert not module.startswith(OUTER), f"mjvault.{name} imports {module}"


def test_the_check_sees_imports():
    # The walker must see both import forms, or the test above could never fail.
    found = set(imported_modules(PACKAGE / "optimize" / "search.py"))
    assert {"mjvault.optimize.constraints", "numpy"} <= found
