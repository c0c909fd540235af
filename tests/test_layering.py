"""The packages import each other only downwards: profiles -> fab -> drivers, calibration ->
commands (each may use those before it), with one arrow upwards, profiles/printer_loader.py
reading the ALPS opcode table; and no two modules import each other."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("profiles", "fab", "drivers", "calibration", "commands")
#: What each package may import from the others.
ALLOWED = {"profiles": set(), "fab": {"profiles"}, "drivers": {"profiles", "fab"},
           "calibration": {"profiles", "fab"}, "commands": set(PACKAGES) - {"commands"}}
EXCEPTIONS = {("profiles.printer_loader", "drivers.alps"), ("profiles.printer_loader", "drivers.alps.opcodes")}


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else [])) if node.level else node.module
            found.add(module)
            found.update(f"{module}.{a.name}" for a in node.names if f"{module}.{a.name}" in modules)
    return {m for m in found if m in modules and m != name}


def test_packages_import_only_downwards():
    modules = _modules()
    wrong = []
    for name, path in modules.items():
        top = name.split(".")[0]
        for target in _imports(name, path, modules):
            other = target.split(".")[0]
            if other != top and other not in ALLOWED[top] and (name, target) not in EXCEPTIONS:
                wrong.append(f"{name} -> {target}")
    assert not wrong, "imports against the layering: " + ", ".join(sorted(wrong))


def test_no_two_modules_import_each_other():
    modules = _modules()
    edges = {name: _imports(name, path, modules) for name, path in modules.items()}
    pairs = sorted({tuple(sorted((a, b))) for a, targets in edges.items() for b in targets
                    if a in edges.get(b, ())})
    assert not pairs, "import circles: " + ", ".join(" <-> ".join(p) for p in pairs)
