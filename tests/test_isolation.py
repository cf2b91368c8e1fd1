"""The NSB core is pure NumPy: importable without pymunk, gymnasium or pettingzoo, and the
package uses only seeded ``np.random.Generator`` randomness."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "nsb_gym"
BLOCKED = ("pymunk", "gymnasium", "pettingzoo")

_CHILD = textwrap.dedent(
    """
    import importlib, importlib.util, sys, types
    blocked = {blocked!r}
    for name in blocked:
        sys.modules[name] = None  # any import of them raises ImportError
    root = {root!r}
    try:
        ctrl = importlib.import_module("nsb_gym.controllers")
        how = "package"
    except ImportError as exc:
        # nsb_gym/__init__ pulls in a blocked module: load the subpackage under a stub parent
        if not any(b in str(exc) for b in blocked):
            raise
        for key in [k for k in sys.modules if k == "nsb_gym" or k.startswith("nsb_gym.")]:
            del sys.modules[key]
        parent = types.ModuleType("nsb_gym")
        parent.__path__ = [root + "/nsb_gym"]
        sys.modules["nsb_gym"] = parent
        spec = importlib.util.spec_from_file_location(
            "nsb_gym.controllers", root + "/nsb_gym/controllers/__init__.py",
            submodule_search_locations=[root + "/nsb_gym/controllers"])
        ctrl = importlib.util.module_from_spec(spec)
        sys.modules["nsb_gym.controllers"] = ctrl
        spec.loader.exec_module(ctrl)
        how = "stub"
    import numpy as np
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    stack = [(ctrl.ObstacleAvoidance(points=[[0.5, 0.5]], safe_distance=0.3), None),
             (ctrl.Barycenter(), [1.0, 1.0]), (ctrl.AxisVariance(), [0.2, 0.2])]
    for method in ctrl.METHODS:
        assert np.isfinite(ctrl.combine(p, stack, method)).all()
    loaded = [b for b in blocked if sys.modules.get(b) is not None]
    assert not loaded, loaded
    print("OK", how)
    """
)


def test_controllers_import_without_simulation_dependencies():
    code = _CHILD.format(blocked=BLOCKED, root=str(ROOT))
    res = subprocess.run([sys.executable, "-c", code], cwd=str(ROOT), capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().startswith("OK"), res.stdout


def test_blocker_actually_blocks():
    # the mechanism above must be able to fail: a blocked module cannot be imported
    code = "import sys; sys.modules['pymunk'] = None\nimport pymunk"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode != 0
    assert "ModuleNotFoundError" in res.stderr or "ImportError" in res.stderr


def test_controllers_source_has_no_simulation_imports():
    pat = re.compile(r"^\s*(?:import|from)\s+(%s)\b" % "|".join(BLOCKED), re.M)
    for path in sorted((PKG / "controllers").rglob("*.py")):
        hits = pat.findall(path.read_text(encoding="utf-8"))
        assert not hits, f"{path.relative_to(ROOT)} imports {hits}"


_NP_RANDOM = re.compile(r"\b(?:np|numpy)\.random\.(?!default_rng\b|Generator\b)(\w+)")
_STD_RANDOM = re.compile(r"^\s*(?:import\s+random\b|from\s+random\s+import\b)", re.M)
_FROM_NP_RANDOM = re.compile(
    r"^\s*from\s+numpy\.random\s+import\s+(?!(?:default_rng|Generator)(?:\s*,\s*"
    r"(?:default_rng|Generator))*\s*$)", re.M)


def _scan(text):
    found = [f"np.random.{m}" for m in _NP_RANDOM.findall(text)]
    found += ["import random"] * len(_STD_RANDOM.findall(text))
    found += ["from numpy.random import ..."] * len(_FROM_NP_RANDOM.findall(text))
    return found


def test_scanner_catches_legacy_randomness():
    bad = ("x = np.random.rand(3)\nnp.random.seed(0)\nimport random\n"
           "from numpy.random import randn\n")
    assert len(_scan(bad)) == 4
    good = ("rng = np.random.default_rng(0)\ndef f(rng: np.random.Generator): ...\n"
            "from numpy.random import default_rng, Generator\n")
    assert _scan(good) == []


def test_no_global_random_state_in_package():
    files = sorted(PKG.rglob("*.py"))
    assert files
    offenders = {str(f.relative_to(ROOT)): hits for f in files
                 if (hits := _scan(f.read_text(encoding="utf-8")))}
    assert not offenders, offenders
