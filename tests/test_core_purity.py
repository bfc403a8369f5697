"""csa_cli.core must import with nothing but numpy and scipy (STYLE.md)."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import csa_cli.core

BLOCKED = ["pybullet", "trimesh", "rerun", "mcap", "yaml", "click", "matplotlib", "pybullet_data"]

SCRIPT = """
import importlib, sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ImportError("blocked for the purity test: " + name)
        return None
sys.meta_path.insert(0, Block())
for mod in {mods!r}:
    importlib.import_module(mod)
print("ok", len({mods!r}))
"""


def test_core_imports_only_numpy_and_scipy():
    mods = [f"csa_cli.core.{m.name}" for m in pkgutil.iter_modules(csa_cli.core.__path__)]
    assert "csa_cli.core.surface" in mods
    code = SCRIPT.format(blocked=BLOCKED, mods=mods)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("ok")


def test_cli_help_does_not_import_heavy_modules():
    code = (
        "import sys; from csa_cli import cli; "
        "heavy = [m for m in ('pybullet', 'trimesh', 'rerun', 'mcap', 'matplotlib', 'scipy') "
        "if m in sys.modules]; print(heavy)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
