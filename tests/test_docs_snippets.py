"""The docs' code is tested code (issue 25): every ```python block of README.md, docs/*.md and
docs/tutorials/*.md runs.

One test per page: the page's ```python blocks, in order, in one namespace, in a fresh Python
process whose working directory is a temp dir (SDL_VIDEODRIVER=dummy, OPENBLAS_NUM_THREADS=1).
A block that must not run (RLlib without ray, a display) is written as a MyST
```{code-block} python fence, which renders the same and is not run here. A page that needs an
optional extra says so in a MyST comment line ``% needs: minari torch``; the page is skipped when
one of those modules is missing. Pages whose code uses torch must set its thread count
(``torch.set_num_threads(1)``: on a busy 2-core machine torch's default threads make SB3 20x
slower).
"""

from __future__ import annotations

import glob
import importlib.util
import json
import os
import re
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FENCE = re.compile(r"^(`{3,})python\s*$")
NEEDS = re.compile(r"^%\s*needs:\s*(.+)$")
TORCH_USERS = ("torch", "stable_baselines3", "torchrl", "benchmarl", "nsb_gym.wrappers.torchrl",
               "nsb_gym.wrappers.benchmarl", "bc_from_minari", "nsb_gym.training.ppo")


def blocks(path):
    """``[(first line number, code)]`` of the ```python fences of a Markdown file."""
    out, cur, start, ticks = [], None, 0, ""
    with open(path, encoding="utf-8") as f:
        for i, line in enumerate(f, 1):
            line = line.rstrip("\n")
            if cur is None:
                m = FENCE.match(line)
                if m:
                    cur, start, ticks = [], i + 1, m.group(1)
            elif line.strip() == ticks:
                out.append((start, "\n".join(cur) + "\n"))
                cur = None
            else:
                cur.append(line)
    assert cur is None, f"{path}: unclosed ```python fence at line {start - 1}"
    return out


def needs(path):
    """The modules a page's ``% needs:`` comment lines name."""
    mods = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            m = NEEDS.match(line.strip())
            if m:
                mods += m.group(1).replace(",", " ").split()
    return mods


def pages():
    files = [os.path.join(ROOT, "README.md")]
    files += sorted(glob.glob(os.path.join(ROOT, "docs", "*.md")))
    files += sorted(glob.glob(os.path.join(ROOT, "docs", "tutorials", "*.md")))
    return [os.path.relpath(p, ROOT) for p in files if blocks(p)]


# runs the blocks of one page (a JSON list of [page, line, code]) in one namespace
# (guarded: worker processes started by spawn or forkserver re-import the main module)
RUNNER = r"""
import json, sys, time
if __name__ == "__main__":
    ns = {"__name__": "__main__"}
    for page, line, code in json.load(open(sys.argv[1])):
        t0 = time.perf_counter()
        exec(compile("\n" * (line - 1) + code, page, "exec"), ns)
        print(f"block at {page}:{line}: {time.perf_counter() - t0:.1f} s", flush=True)
"""


def run_page(page, tmp_path, timeout=300):
    """Run ``page``'s blocks in a subprocess in ``tmp_path``; returns (seconds, output)."""
    path = os.path.join(ROOT, page)
    job = tmp_path / "blocks.json"
    job.write_text(json.dumps([[path, line, code] for line, code in blocks(path)]))
    runner = tmp_path / "_run_blocks.py"
    runner.write_text(RUNNER)
    pythonpath = [ROOT] + [p for p in [os.environ.get("PYTHONPATH")] if p]
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join(pythonpath))
    work = tmp_path / "work"
    work.mkdir()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, str(runner), str(job)], cwd=work, env=env,
                          capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{page}: a block failed ({wall:.1f} s)\n{out[-6000:]}"
    return wall, out


def test_pages_are_found():
    found = pages()
    assert "README.md" in found and os.path.join("docs", "quickstart.md") in found, found
    tutorials = [p for p in found if p.startswith(os.path.join("docs", "tutorials", ""))]
    assert len(tutorials) >= 4, found  # residual PPO, evaluation, TorchRL/BenchMARL, Minari+BC


@pytest.mark.parametrize("page", pages())
def test_torch_threads_are_set(page):
    """A page whose code imports torch (or a trainer on it) sets torch's thread count."""
    code = "".join(c for _, c in blocks(os.path.join(ROOT, page)))
    uses = [m for m in TORCH_USERS
            if re.search(rf"^\s*(import|from)\s+{re.escape(m)}\b", code, re.M)
            or re.search(rf"^\s*from\s+\S+\s+import\s+.*\b{re.escape(m)}\b", code, re.M)]
    if uses:
        assert "torch.set_num_threads(1)" in code, \
            f"{page} uses {uses} without torch.set_num_threads(1)"


@pytest.mark.parametrize("page", pages())
def test_page_runs(page, tmp_path):
    for mod in needs(os.path.join(ROOT, page)):
        if importlib.util.find_spec(mod) is None:
            pytest.skip(f"{page} needs {mod}, which is not installed")
    wall, out = run_page(page, tmp_path)
    print(f"{page}: {wall:.1f} s\n{out[-2000:]}")
