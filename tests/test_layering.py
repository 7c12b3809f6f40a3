"""The layering rule: the numeric packages import only numeric libraries and each other.

vidfluid's numeric packages (vision, volume, sph, rigid, correct, surface, grid, region) are plain
functions on arrays (docs/style.md, "What vidfluid takes"): no config objects, no stage files, no
YAML, no mesh or video files, no CLI. What reads and writes files lives in store/ and io/, what
turns config into parameters lives in stages/, and the validation scenes live in scenarios/. The
test walks every import statement of those packages (function-level ones included) with ``ast``
and fails on an arrow that leaves the allowed set, naming module, line and target.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "vidfluid_cli"
NUMERIC = ("vision", "volume", "sph", "rigid", "correct", "surface", "grid", "region")
#: third-party libraries a numeric package may use: array in, array out.
#: scikit-image stands beside scipy: its marching cubes is the 'skimage' mesher.
NUMERIC_LIBRARIES = {"numpy", "numba", "scipy", "skimage"}


def _numeric_modules() -> list[Path]:
    return sorted(p for name in NUMERIC if (PACKAGE / name).is_dir()
                  for p in (PACKAGE / name).rglob("*.py"))


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute dotted target) of every import in ``path``, at any depth."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if node.module is None:
                # `from .. import x` may name a submodule: resolve each name below the base
                out += [(node.lineno, f"{target}.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, target))
    return out


def _allowed(target: str) -> bool:
    top = target.split(".")[0]
    if top in NUMERIC_LIBRARIES or top in sys.stdlib_module_names or top == "__future__":
        return True
    parts = target.split(".")
    return len(parts) >= 2 and parts[0] == "vidfluid_cli" and parts[1] in NUMERIC


def _violations() -> dict[tuple[str, str], list[str]]:
    found: dict[tuple[str, str], list[str]] = {}
    for path in _numeric_modules():
        module = _module_name(path)
        for line, target in _imports(path):
            if not _allowed(target):
                key = (module, target.split(".")[0] if not target.startswith("vidfluid_cli")
                       else ".".join(target.split(".")[:2]))
                found.setdefault(key, []).append(
                    f"{path.relative_to(PACKAGE.parent)}:{line}: {module} -> {target}")
    return found


def test_resolver_sees_relative_and_function_level_imports(tmp_path, monkeypatch):
    """The walker itself: a relative import out of the package and a lazy one are caught."""
    pkg = tmp_path / "vidfluid_cli" / "sph"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "bad.py").write_text("import numpy as np\nfrom .kernels import W\n"
                                "from ..config import SimulateConfig\n"
                                "def f():\n    import h5py\n    from .. import store\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", tmp_path / "vidfluid_cli")
    got = sorted(line for lines in _violations().values() for line in lines)
    assert [g.split(": ", 1)[1] for g in got] == [
        "vidfluid_cli.sph.bad -> vidfluid_cli.config", "vidfluid_cli.sph.bad -> h5py",
        "vidfluid_cli.sph.bad -> vidfluid_cli.store"]


def test_numeric_packages_import_only_numeric_libraries_and_each_other():
    found = _violations()
    assert not found, "layering broken:\n" + "\n".join(line for v in found.values() for line in v)
