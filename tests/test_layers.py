"""The layer order and the absence of import circles, as import-linter contracts.

The contracts are in pyproject.toml ([tool.importlinter]), the one place the layer order is
written; this test runs them over a copy of the tree in which ``bridge/`` sits where it is
imported, ``acms_fmu/bridge`` (the install maps it there; import-linter reads folders). Every
import counts, also one inside a function.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
CONFIG = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]


def packages() -> list[str]:
    """Every package of the tree by import name (bridge/ is acms_fmu.bridge)."""
    names = [".".join(p.parent.relative_to(REPO).parts) for p in sorted((REPO / "acms_fmu").rglob("__init__.py"))]
    return sorted(names + ["acms_fmu.bridge"])


def test_the_import_contracts_hold(tmp_path):
    lint = Path(sys.executable).with_name("lint-imports")
    assert lint.exists(), "import-linter is not installed (the test extra: pip install -e '.[test]')"
    tree = tmp_path / "tree"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(REPO / "acms_fmu", tree / "acms_fmu", ignore=ignore)
    shutil.copytree(REPO / "bridge", tree / "acms_fmu" / "bridge", ignore=ignore)
    r = subprocess.run(
        [str(lint), "--no-cache", str(REPO / "pyproject.toml")],
        cwd=tree,
        capture_output=True,
        text=True,
        timeout=300,
        env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"},
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 broken" in r.stdout and "ignored" not in r.stdout.lower(), r.stdout


def test_the_contracts_have_no_exemptions_and_every_package_has_a_layer():
    contracts = CONFIG["contracts"]
    assert not [c["name"] for c in contracts if c.get("ignore_imports") or c.get("skip_descendants")]
    layers = next(c for c in contracts if c["type"] == "layers")["layers"]
    placed = {name.strip() for layer in layers for name in layer.split("|")}
    top = {".".join(p.split(".")[:2]) for p in packages() if p != "acms_fmu"}
    modules = {f"acms_fmu.{p.stem}" for p in (REPO / "acms_fmu").glob("*.py") if p.name != "__init__.py"}
    assert top | modules == placed, (
        f"not in a layer: {sorted((top | modules) - placed)}; no such package: {sorted(placed - top - modules)}"
    )
    acyclic = [c for c in contracts if c["type"] == "acyclic_siblings"]
    assert acyclic and acyclic[0]["ancestors"] == ["acms_fmu"]


def test_each_package_says_what_it_is_for_and_what_it_may_import():
    for package in packages():
        init = (REPO / "bridge" if package == "acms_fmu.bridge" else REPO.joinpath(*package.split("."))) / "__init__.py"
        lines = (ast.get_docstring(ast.parse(init.read_text())) or "").splitlines()
        assert len(lines) >= 2 and lines[1].startswith("May import"), f"{init.relative_to(REPO)}: {lines[:2]}"


def test_the_documented_layout_names_every_module_of_the_tree():
    text = (REPO / "docs" / "development.md").read_text()
    section = re.search(r"\n## Layout\n(.*?)\n##", text, re.S).group(1)
    block = "".join(re.findall(r"```\n(.*?)```", section, re.S))
    words = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", block))
    missing = []
    for folder in (REPO / "acms_fmu", REPO / "bridge"):
        for path in folder.rglob("*.py"):
            if "__pycache__" in path.parts or path.name in ("__init__.py", "__main__.py"):
                continue
            if path.stem not in words:
                missing.append(str(path.relative_to(REPO)))
        for sub in folder.rglob("__init__.py"):
            if sub.parent.name not in words:
                missing.append(str(sub.parent.relative_to(REPO)) + "/")
    assert not missing, f"the layout in docs/development.md does not name {missing}"


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_module_uses_another_modules_private_names():
    """A name with a leading underscore belongs to its module: no module of acms_fmu/ or bridge/
    imports one from another project module (``from .x import _y``) or reads one off an
    imported project module or object (``x._y``, ``x`` bound by an import). What another module
    needs is public and documented where it is defined. Private names of the standard library or
    of other packages are not checked (``os._exit`` has no public twin), and tests are exempt:
    they may check a module's private helpers."""
    found = []
    for path in sorted([*(REPO / "acms_fmu").rglob("*.py"), *(REPO / "bridge").rglob("*.py")]):
        tree = ast.parse(path.read_text(), str(path))
        imported = set()  # local names bound to project modules or to names imported from them
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (
                node.level or (node.module or "").split(".")[0] in ("acms_fmu", "bridge")
            ):
                for alias in node.names:
                    if _private(alias.name):
                        found.append(f"{path.relative_to(REPO)}:{node.lineno}: imports {alias.name}")
                    imported.add(alias.asname or alias.name)
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] in ("acms_fmu", "bridge"):
                        imported.add(alias.asname or alias.name.split(".")[0])
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and _private(node.attr):
                root = node.value
                while isinstance(root, ast.Attribute):
                    root = root.value
                if isinstance(root, ast.Name) and root.id in imported:
                    found.append(f"{path.relative_to(REPO)}:{node.lineno}: reads {ast.unparse(node)}")
    assert not found, "private names used across modules (make them public where they are defined):\n" + "\n".join(
        found
    )
