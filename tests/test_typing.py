"""The package type-checks: ``mypy -p nsb_gym`` (configured in pyproject.toml) reports no error.

mypy comes with the ``dev`` extra. Its incremental cache (``.mypy_cache``) keeps repeated runs
short; a cold run takes a minute or two.
"""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_mypy_package():
    proc = subprocess.run([sys.executable, "-m", "mypy", "-p", "nsb_gym"], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"mypy -p nsb_gym failed:\n{proc.stdout}{proc.stderr}"
