"""The public API: every ``__all__`` name exists, packages export what they import, and
``import maif`` is cheap and registers the Gymnasium view (issue 11 items 1 and 6)."""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import maif

SRC = Path(maif.__file__).resolve().parent.parent


def _all_modules() -> list[str]:
    return ["maif"] + sorted(info.name for info in pkgutil.walk_packages(maif.__path__, "maif."))


def _packages() -> list[str]:
    return ["maif"] + sorted(
        info.name for info in pkgutil.walk_packages(maif.__path__, "maif.") if info.ispkg
    )


@pytest.mark.parametrize("name", _all_modules())
def test_every_all_name_imports(name):
    module = importlib.import_module(name)
    exported = getattr(module, "__all__", None)
    assert exported is not None, f"{name} has no __all__"
    assert len(set(exported)) == len(exported), f"{name}.__all__ lists a name twice"
    missing = [n for n in exported if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ lists names it does not define or import: {missing}"
    namespace: dict = {}
    exec(f"from {name} import *", namespace)  # noqa: S102 - the star import users write
    assert set(exported) <= set(namespace)


@pytest.mark.parametrize("name", _packages())
def test_packages_export_what_they_import(name):
    """A public class or function a package imports from its own submodules is in ``__all__``."""
    package = importlib.import_module(name)
    exported = set(getattr(package, "__all__", ()))
    imported = {
        attr
        for attr, obj in vars(package).items()
        if not attr.startswith("_")
        and (inspect.isclass(obj) or inspect.isfunction(obj))
        and getattr(obj, "__module__", "").startswith(name + ".")
    }
    assert imported <= exported, f"{name} imports but does not export {sorted(imported - exported)}"


def test_import_maif_registers_gym_env_without_torch():
    code = (
        "import sys, gymnasium as gym, maif\n"
        "assert 'torch' not in sys.modules, 'import maif imported torch'\n"
        "assert 'maif.envs' not in sys.modules\n"
        "env = gym.make('maif/MAiF-v0', map_size=12, formation_size=3, num_agents=2)\n"
        "obs, info = env.reset(seed=0)\n"
        "print(obs['observation'].shape)\n"
    )
    path = os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(2, 6, 9, 9)"
