"""The package's layers (docs/architecture.md): every import inside ``certinit/``, at the top of a module or inside a
function, runs to the importing module's own room or to a layer below it; rooms on one layer do not import each
other. Read from the source (the import statements), nothing is imported."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Iterator, Optional, Tuple

PACKAGE = Path(__file__).resolve().parents[1] / "certinit"

#: the rooms of certinit, from the bottom up: a subpackage, or the top-level modules of one role
ROOMS = {
    "_core": ("_core",),  # the extension (certinit/_core.pyi)
    "base": ("_version", "errors", "certificate", "rotations", "bounds_view", "inputs", "plotting", "outlier_set"),
    "pose": ("relative_pose", "camera_pose", "refined_pose", "written_pose", "synthetic"),
    "colmap": ("colmap",),
    "runner": ("runner",),
    "audit": ("audit",), "explain": ("explain",), "reconstruct": ("reconstruct",),
    "face": ("__init__",),
}
#: room -> layer: a room imports its own modules and the rooms of lower layers only (one layer's rooms stand side
#: by side: neither imports the other)
LAYERS = {"_core": 0, "base": 1, "pose": 2, "colmap": 2, "runner": 3, "audit": 4, "explain": 4, "reconstruct": 4,
          "face": 5}
ROOM_OF = {name: room for room, names in ROOMS.items() for name in names}


def _module(path: Path) -> Tuple[str, ...]:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return parts[:-1] if parts[-1] == "__init__" and len(parts) > 1 else parts


def _imports(path: Path) -> Iterator[Tuple[int, Tuple[str, ...]]]:
    """(line, certinit module path) of every import of a certinit module in the file."""
    here = _module(path)
    package = here if path.name == "__init__.py" else here[:-1]
    if here == ("__init__",):
        package = ()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - (node.level - 1)] if node.level > 1 else package
            elif node.module and (node.module == "certinit" or node.module.startswith("certinit.")):
                base = ()
            else:
                continue
            mod = tuple((node.module or "").split(".")) if node.module else ()
            if not node.level:
                mod = mod[1:]
            target = base + mod
            if target:
                yield node.lineno, target
            else:  # from . import name: a module of the package, or a name of its __init__
                for alias in node.names:
                    yield node.lineno, (alias.name,) if (PACKAGE / alias.name).exists() or \
                        (PACKAGE / f"{alias.name}.py").exists() or alias.name == "_core" else ("__init__",)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("certinit."):
                    yield node.lineno, tuple(alias.name.split(".")[1:])
                elif alias.name == "certinit":
                    yield node.lineno, ("__init__",)


def _room(module: Tuple[str, ...]) -> Optional[str]:
    return ROOM_OF.get(module[0]) if module else None


def test_every_module_has_a_layer():
    rooms = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
             if (p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists()))}
    assert rooms - set(ROOM_OF) == set(), "a new module or subpackage: give it a room here and in docs/architecture.md"


def test_imports_run_down_the_layers_only():
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        here = _room(_module(path))
        for line, target in _imports(path):
            there = _room(target)
            if there == here:
                continue
            assert here is not None and there is not None, f"{path}:{line}: {target} is in no room"
            if LAYERS[there] >= LAYERS[here]:
                upward.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {here} (layer {LAYERS[here]}) imports "
                              f"{'.'.join(target)} (layer {LAYERS[there]})")
    assert not upward, "imports that do not run down the layers:\n" + "\n".join(upward)
