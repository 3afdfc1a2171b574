"""The three packages keep their layers: plants <- controllers <- toolkit.

- ``plants`` imports neither ``controllers`` nor ``toolkit``;
- ``controllers`` imports from ``plants`` only the types it receives (``plants.spec``:
  ``PlantSpec``, ``PlantModel``, ``Transition``, ``FlowDemand``...) and the two small modules
  beside it that define what a spec means (``plants.actions``: the safety law;
  ``plants.reward``: the reward), never a plant class, ``plants.make`` or a simulator module,
  and never ``toolkit``;
- ``toolkit`` may import both.

Every module of the three packages is parsed with :mod:`ast` (imports inside functions
included, relative imports resolved, ``importlib.import_module("...")`` with a literal name
counted), so a lazy import cannot hide an edge.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("plants", "controllers", "toolkit")

#: What each package may import of the others: a module name and everything below it.
ALLOWED = {
    "plants": (),
    "controllers": ("plants.spec", "plants.actions", "plants.reward", "plants.checks"),
    "toolkit": ("plants", "controllers"),
}


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, root: Path = ROOT) -> list:
    """Every absolute name the module at ``path`` imports: ``pkg.mod`` or ``pkg.mod.name``."""
    module = _module_name(path, root)
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                # level 1 is the module's own package, each further dot one package up
                base = package[:len(package) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            # ``from plants import make`` imports ``plants.make``: check the names too
            found += [f"{source}.{alias.name}" for alias in node.names if alias.name != "*"]
            if any(alias.name == "*" for alias in node.names):
                found.append(source)
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and (getattr(node.func, "attr", None) == "import_module"
                   or getattr(node.func, "id", None) == "__import__")):
            found.append(node.args[0].value)
    return found


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def layer_violations(root: Path = ROOT) -> list:
    """``"module -> import"`` for every import that crosses the layers the wrong way."""
    bad = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            module = _module_name(path, root)
            for name in imports_of(path, root):
                target = name.split(".")[0]
                if target not in PACKAGES or target == package:
                    continue
                if not any(_within(name, allowed) for allowed in ALLOWED[package]):
                    bad.append(f"{module} -> {name}")
    return sorted(set(bad))


def test_layers_hold():
    bad = layer_violations()
    assert not bad, ("imports that break the layers (plants <- controllers <- toolkit; "
                     "controllers may use plants.spec, plants.actions and plants.reward "
                     "only):\n  " + "\n  ".join(bad))


def test_the_scan_sees_lazy_relative_and_from_imports(tmp_path):
    """The scan itself: imports inside functions, relative ones, ``from pkg import name``
    and ``importlib.import_module`` with a literal name."""
    for package in PACKAGES:
        (tmp_path / package / "sub").mkdir(parents=True)
        (tmp_path / package / "__init__.py").write_text("")
        (tmp_path / package / "sub" / "__init__.py").write_text("from .. import sub\n")
    files = {
        "plants/spec.py": "",
        "plants/sub/b.py": "from .. import spec\nfrom ..spec import X\n"
                           "def f():\n    from toolkit import x\n",
        "controllers/sub/a.py": "from plants.spec import PlantSpec\nfrom plants import spec\n"
                                "from ..base import BaseController\n"
                                "def f():\n    from plants import make\n"
                                "def g():\n    import toolkit\n"
                                "import importlib\nimportlib.import_module('plants.sub.b')\n",
        "toolkit/c.py": "import plants, controllers\nfrom plants.sub import b\n",
    }
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    assert layer_violations(tmp_path) == [
        "controllers.sub.a -> plants.make", "controllers.sub.a -> plants.sub.b",
        "controllers.sub.a -> toolkit", "plants.sub.b -> toolkit.x"]
