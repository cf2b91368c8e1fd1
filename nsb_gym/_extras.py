"""Optional dependencies: one error that names the extra to install (issue 15, item 2)."""

from __future__ import annotations

import importlib

__all__ = ["MissingExtra", "require"]

#: what each extra brings (pyproject's [project.optional-dependencies])
EXTRAS = {"train": ("stable_baselines3", "torch"), "render": ("pygame", "matplotlib", "imageio"),
          "data": ("minari", "h5py", "jax"), "torchrl": ("torch", "torchrl", "tensordict"),
          "benchmarl": ("torch", "torchrl", "benchmarl")}


class MissingExtra(ModuleNotFoundError):
    """An optional dependency is not installed; the message names the extra."""


def require(extra: str, what: str) -> None:
    """Raise :class:`MissingExtra` if a module of ``extra`` is missing, naming ``what`` needs it
    and the install command."""
    for mod in EXTRAS[extra]:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            raise MissingExtra(f"{what} needs the '{extra}' extra ({mod} is not installed): "
                               f"pip install 'nsb-gym[{extra}]'") from exc
