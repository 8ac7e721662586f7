"""The package's layers import only downward, and nothing private crosses a package.

The layers are read off the package itself (every module under mjvault/, found by
walking it), not from a hand-kept list, so a new module is checked from the start.
docs/ARCHITECTURE.md draws the same picture.
"""

import ast
import importlib
import importlib.util
import pathlib

import mjvault

PACKAGE = pathlib.Path(mjvault.__file__).resolve().parent
ROOT = PACKAGE.parent
# The checkout these tests run from: its scripts (benchmarks, the notes' experiments)
# are not installed with the package.
REPO = pathlib.Path(__file__).resolve().parents[1]
SCRIPT_FOLDERS = ("benchmarks", "docs/notes/data", "examples")

# What each layer may import from mjvault (besides itself). `core.pole` and
# `core.vaulter` are layers of their own inside the core: the pole knows no vaulter,
# and neither knows the simulator.
ALLOWED = {
    "core": {"resources"},
    "core.pole": {"core.base", "resources"},
    "core.vaulter": {"core.base", "core.pole", "resources"},
    "core.sim": {"core.base", "core.pole", "core.vaulter", "resources"},
    "core.base": {"core.base"},
    "io": {"core", "resources"},
    "reference": {"core", "io", "resources"},
    "optimize": {"core", "io", "resources"},
    "sweep": {"core", "io", "optimize", "resources"},
    "viz": {"core", "io", "optimize", "sweep", "resources"},
    "cli": {"core", "io", "optimize", "sweep", "reference", "viz", "resources"},
    "resources": set(),
}
# Libraries only the outer layers use: the distributed engine only in the sweep (and
# the command line above it).
OUTER_LIBRARIES = {"core": ("matplotlib", "imageio", "cma", "tqdm", "dask"),
                   "io": ("dask",), "optimize": ("dask",), "reference": ("dask",),
                   "viz": ("dask",)}


def layer_of(module: str) -> str:
    """The layer of a dotted module name inside mjvault."""
    parts = module.split(".")[1:]
    if not parts or parts[0] in ("__init__", "__main__"):
        return "cli"  # the package's face and entry point sit on top
    if parts[0] == "core":
        if len(parts) > 1 and parts[1] in ("pole", "vaulter", "sim"):
            return f"core.{parts[1]}"
        return "core.base"  # scenario, controls, result: the core's vocabulary
    return parts[0]


def allowed(importer: str, imported: str) -> bool:
    a, b = layer_of(importer), layer_of(imported)
    if a == b:
        return True
    ok = ALLOWED.get(a, set())
    if a.startswith("core") and b.startswith("core"):
        return b in ok or (b == "core.base")
    return b in ok or b.split(".")[0] in ok


def module_name(path: pathlib.Path) -> str:
    base = ROOT if path.is_relative_to(ROOT) else REPO  # the package may be installed
    rel = path.relative_to(base).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def imports(source: str, importer: str):
    """(imported module, names) for every import in `source`, relative ones resolved."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, ()
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = importer.split(".")[: -node.level]
                base = ".".join(anchor + ([base] if base else []))
            yield base, tuple(a.name for a in node.names)


def violations(source: str, importer: str) -> list[str]:
    found = []
    top = layer_of(importer).split(".")[0]
    for module, names in imports(source, importer):
        if module == "mjvault":  # from mjvault import __version__, or a module
            targets = [f"mjvault.{n}" for n in names if not n.startswith("__")]
        else:
            targets = [module]
        for target in targets:
            if target.startswith("mjvault.") and not allowed(importer, target):
                found.append(f"{importer} imports {target}")
        for lib in OUTER_LIBRARIES.get(top, ()):
            if module == lib or module.startswith(lib + "."):
                found.append(f"{importer} imports {module}")
    return found


def package_modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        yield path, module_name(path)


def test_every_layer_imports_only_downward():
    problems = []
    for path, name in package_modules():
        problems += violations(path.read_text(encoding="utf-8"), name)
    assert not problems, "\n".join(problems)


def test_the_check_fails_on_a_core_module_that_imports_the_optimiser():
    # A deliberate violation, so the test above could fail.
    bad = "from mjvault.optimize.search import optimize\nimport matplotlib\n"
    assert violations(bad, "mjvault.core.sim.simulator") == [
        "mjvault.core.sim.simulator imports mjvault.optimize.search",
        "mjvault.core.sim.simulator imports matplotlib",
    ]
    assert violations("from mjvault.core.sim import simulator\n", "mjvault.core.pole.elastica")
    assert violations("from mjvault.viz import plots\n", "mjvault.optimize.search")
    assert violations("from mjvault.sweep import run\n", "mjvault.optimize.search")
    # The sweep sits below the command line and the figures: it imports neither.
    assert violations("from mjvault.cli import main\n", "mjvault.sweep.run")
    assert violations("from mjvault.viz import sweepplots\n", "mjvault.sweep.summary")
    assert not violations("from mjvault.sweep.strategy import STRATEGIES\n",
                          "mjvault.viz.sweepplots")
    assert violations("import dask.distributed\n", "mjvault.optimize.workers")
    assert not violations("from mjvault.optimize.search import optimize\n", "mjvault.sweep.task")
    assert not violations("from mjvault.core.pole import elastica\n", "mjvault.core.sim.simulator")
    assert not violations("from ..pole import elastica\n", "mjvault.core.sim.simulator")
    assert violations("from ...optimize import seed\n", "mjvault.core.sim.simulator")


def test_the_walk_sees_every_layer():
    layers = {layer_of(name) for _, name in package_modules()}
    assert {"core.pole", "core.vaulter", "core.sim", "core.base", "io", "optimize",
            "sweep", "reference", "viz", "cli"} <= layers


# --- private names ------------------------------------------------------------------


def _owner(module: str) -> str:
    """The package a module belongs to (its parent), for the private-name rule."""
    return module.rsplit(".", 1)[0] if "." in module else module


def private_uses(source: str, importer: str) -> list[str]:
    """`_private` names of mjvault modules used from outside the module's package."""
    tree = ast.parse(source)
    found = []
    aliases = {}  # local name -> mjvault module it is bound to
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mjvault"):
            for a in node.names:
                private = a.name.startswith("_") and not a.name.startswith("__")
                if private and _owner(node.module) != _owner(importer):
                    found.append(f"{importer} imports {node.module}.{a.name}")
                aliases[a.asname or a.name] = f"{node.module}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("mjvault") and a.asname:
                    aliases[a.asname] = a.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            module = aliases[node.value.id]
            if _owner(module) != _owner(importer) and module != importer:
                found.append(f"{importer} uses {module}.{node.attr}")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            # monkeypatch.setattr("mjvault.x._y", ...) and the like
            text = node.value
            if text.startswith("mjvault.") and " " not in text:
                last = text.rsplit(".", 1)[-1]
                if last.startswith("_") and not last.startswith("__"):
                    found.append(f"{importer} names {text}")
    return found


def test_no_private_name_crosses_a_package():
    problems = []
    for folder in (PACKAGE, REPO / "benchmarks", REPO / "tests"):
        for path in sorted(folder.rglob("*.py")):
            problems += private_uses(path.read_text(encoding="utf-8"), module_name(path))
    assert not problems, "\n".join(problems)


def missing_imports(source: str) -> list[str]:
    """The names a script imports from mjvault that mjvault does not have."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "mjvault":
            if importlib.util.find_spec(node.module) is None:
                found.append(node.module)
                continue
            module = importlib.import_module(node.module)
            for alias in node.names:
                if not (hasattr(module, alias.name) or hasattr(module, "__path__")
                        and importlib.util.find_spec(f"{node.module}.{alias.name}")):
                    found.append(f"{node.module}.{alias.name}")
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.split(".")[0] == "mjvault"
                      and importlib.util.find_spec(a.name) is None]
    return found


def test_every_name_a_script_imports_from_mjvault_exists():
    # The scripts run outside the test suite, so a rename in the package would leave
    # them broken unseen.
    paths = [p for folder in SCRIPT_FOLDERS for p in sorted((REPO / folder).rglob("*.py"))]
    assert len(paths) >= 10, "the scripts were not found next to the tests"
    problems = [f"{p.relative_to(REPO)}: {name}" for p in paths
                for name in missing_imports(p.read_text(encoding="utf-8"))]
    assert not problems, "\n".join(problems)


def test_the_import_check_sees_a_missing_name():
    assert missing_imports("from mjvault.core.sim.simulator import simulate\n")
    assert missing_imports("import mjvault.core.nowhere\n")
    assert missing_imports("from mjvault.core.nowhere import x\n")
    assert not missing_imports("from mjvault.core.sim.simulator import Simulator\n"
                               "from mjvault.core import scenario\nimport mjvault.cli\n")


def test_the_private_check_sees_each_form():
    assert private_uses("from mjvault.optimize.search import _State\n", "tests.test_optimize")
    assert private_uses("from mjvault.optimize import search\nsearch._load(1)\n",
                        "benchmarks.bench_polish")
    assert private_uses("x = 'mjvault.core.sim.simulator._integrate'\n", "tests.test_simulate")
    # Inside its own package a private name is the package's business.
    assert not private_uses("from mjvault.optimize.cmaes import _Normal\n",
                            "mjvault.optimize.search")
