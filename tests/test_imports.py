"""Every ``from uavmeta... import NAME`` in the package names something that exists.

Much of the package imports inside functions (so that ``uavmeta --help`` stays free of
JAX), and a name that a change removed then fails only when that function first runs,
which for the report of ``reproduce all`` is minutes into a run. Linters do not check
what a module exports; this does, for every such statement, without running any of them.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path

import pytest

import uavmeta

SRC = Path(uavmeta.__file__).parent


def _imports() -> list[tuple[str, int, str, str]]:
    """(file, line, module, name) of every absolute ``from uavmeta... import name``."""
    found = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                if node.module.split(".")[0] == "uavmeta":
                    rel = str(path.relative_to(SRC.parent))
                    found += [(rel, node.lineno, node.module, a.name) for a in node.names]
    return found


IMPORTS = _imports()


def test_the_walk_finds_the_lazy_imports():
    assert len(IMPORTS) > 200
    assert any(f.endswith("reproduce/__init__.py") and n == "json_safe" for f, _, _, n in IMPORTS)


@pytest.mark.parametrize("module", sorted({m for _, _, m, _ in IMPORTS}))
def test_every_imported_name_exists(module):
    mod = importlib.import_module(module)
    missing = [
        f"{file}:{line}: from {module} import {name}"
        for file, line, m, name in IMPORTS
        if m == module
        and name != "*"
        and not hasattr(mod, name)
        and importlib.util.find_spec(f"{module}.{name}") is None
    ]
    assert not missing, "\n".join(missing)


def test_windows_is_told_to_use_wsl_at_import_not_failed_later():
    # fcntl, SIGHUP and os.fchmod failed one after another on Windows (trial 39)
    import subprocess
    import sys

    code = "import sys; sys.platform = 'win32'; import uavmeta"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 1 and res.stderr.rstrip().endswith(
        "ImportError: uavmeta runs on Linux and macOS (it needs POSIX file locks and signals); "
        "on Windows, install and run it inside WSL"
    ), res.stderr
