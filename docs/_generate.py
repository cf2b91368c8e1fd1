"""Write the docs' generated pages: one page per mission (its card, ids, variants and a frame of
its newest revision's expert) and the API reference's module list. Run by ``conf.py``."""

from __future__ import annotations

import dataclasses
import importlib
import os

HERE = os.path.dirname(os.path.abspath(__file__))

TITLES = {
    "barycenter_variance": "Barycenter and variance (mission 1)",
    "rigid_formation": "Rigid formation (mission 2)",
    "circular_formation": "Switching circular formation (mission 3)",
    "escort": "Escort (mission 4)",
    "vessel_fleet": "Marine vessel fleet (5.1)",
    "manet": "MANET antennas (5.2)",
    "move_to_goal": "Move to goal (3.4.2)",
    "kick_to_goal": "Kick to goal (3.5)",
}


def _frame(name, path, steps=120):
    """A PNG of the newest revision's default variant after ``steps`` expert steps (drawn at
    every build, so a changed renderer or mission never leaves a stale picture; the frames are
    deterministic, the files change only when the picture does)."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import imageio.v3 as iio

    from nsb_gym.envs.registry import load_latest

    env = load_latest(name).GymEnv(render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(steps):
        env.step(env.expert_action())
    iio.imwrite(path, env.render())
    env.close()


def _cell(v):
    text = repr(v) if not isinstance(v, float) else f"{v:g}"
    return text.replace("|", "\\|")


def mission_page(name):
    from nsb_gym.envs.registry import MISSIONS, REVISIONS, load

    mod = load(name)
    scen = mod.VectorEnv.scenario_cls
    cfg_cls = scen.config_cls
    card = importlib.import_module(scen.__module__)
    gid = MISSIONS[name]
    base = gid.rsplit("-v", 1)[0]
    png = f"{name}.png"
    _frame(name, os.path.join(HERE, "_static", "missions", png))
    lines = [f"# {TITLES[name]}", "",
             f"![{name}: the newest revision's NSB expert after 12 s of seed 0]"
             f"(../_static/missions/{png})", "",
             "## Ids", "",
             "| id | module | kwargs over v0 |", "|---|---|---|",
             f"| `{gid}` | `nsb_gym.envs.{name}_v0` | |"]
    for rid, m in sorted(REVISIONS.items()):
        if rid.rsplit("-v", 1)[0] == base:
            kw = importlib.import_module(f"nsb_gym.envs.{m}").V0_KWARGS
            lines.append(f"| `{rid}` | `nsb_gym.envs.{m}` | "
                         + ", ".join(f"`{k}={_cell(v)}`" for k, v in kw.items()) + " |")
    from nsb_gym.envs.registry import load_latest

    newest = load_latest(name).__name__.rsplit(".", 1)[1]
    nid = next((r for r, m in REVISIONS.items() if m == newest), gid)
    lines += ["", "```python", "import gymnasium as gym", "import nsb_gym", "",
              f'env = gym.make("{nid}", render_mode="rgb_array")',
              f'venv = gym.make_vec("{nid}", num_envs=64,',
              '                    vectorization_mode="vector_entry_point")', "",
              f"from nsb_gym.envs import {newest}", f"par = {newest}.parallel_env()",
              "```", "", "## Variants", "",
              f"`variant=` (default `{cfg_cls.VARIANTS[0]}`); each changes these fields of "
              f"`{cfg_cls.__name__}`:", "",
              "| variant | fields |", "|---|---|"]
    from nsb_gym.envs.core.config import config_from_kwargs

    defaults = getattr(scen, "variant_defaults", {}) or {}
    base_cfg = config_from_kwargs(cfg_cls, {}, defaults)
    for v in cfg_cls.VARIANTS:
        cfg = config_from_kwargs(cfg_cls, {"variant": v}, defaults)
        kw = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg_cls)
              if f.name != "variant" and getattr(cfg, f.name) != getattr(base_cfg, f.name)}
        text = ", ".join(f"`{k}={_cell(x)}`" for k, x in kw.items()) or "(the defaults)"
        lines.append(f"| `{v}` | {text} |")
    fields = [f for f in dataclasses.fields(cfg_cls)]
    lines += ["", f"`{cfg_cls.__name__}` has {len(fields)} fields (every constructor kwarg); "
              "the mission's own are documented in the card below, the shared ones in "
              "[GroundConfig](../api/envs.md).", "",
              "## Mission card", "", "```{eval-rst}", f".. automodule:: {card.__name__}",
              "   :no-members:", "```", ""]
    return "\n".join(lines)


def main():
    from nsb_gym.envs.registry import MISSIONS

    out = os.path.join(HERE, "missions")
    os.makedirs(out, exist_ok=True)
    from nsb_gym.envs.registry import REVISIONS, load_latest

    index = ["# Missions", "", "Every mission is a PettingZoo parallel env, a Gymnasium id and a "
             "native batched env (`gym.make_vec`); the newest revision of each is what "
             "`nsb-gym demo` runs.", "", "| mission | newest id (first: v0) | picture |",
             "|---|---|---|"]
    for name in MISSIONS:
        text = mission_page(name)
        with open(os.path.join(out, f"{name}.md"), "w") as f:
            f.write(text)
        newest = load_latest(name).__name__.rsplit(".", 1)[1]
        nid = next((r for r, m in REVISIONS.items() if m == newest), MISSIONS[name])
        index.append(f"| [{TITLES[name]}]({name}.md) | `{nid}` | "
                     f"![](../_static/missions/{name}.png) |")
    index += ["", "```{toctree}", ":hidden:", ""] + list(MISSIONS) + ["```", ""]
    with open(os.path.join(out, "index.md"), "w") as f:
        f.write("\n".join(index))
