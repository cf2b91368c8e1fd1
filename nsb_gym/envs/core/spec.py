"""``env.spec.max_episode_steps``: the env's own cutoff, without a ``TimeLimit`` that could cut it.

The ids are registered without ``max_episode_steps``: ``gym.make`` would wrap every env in a
``TimeLimit`` of one fixed length, which cuts a longer variant (barycenter-variance "schedule"
runs 950 steps, MANET "building" 2000, against 400 and 800 by default) or a ``duration=``
override short. Every env truncates itself after its variant's ``duration`` instead, and its
``spec`` (the one ``gym.make`` sets) reports that cutoff, ``duration / dt`` control steps, as
``max_episode_steps``, for the tools that read the horizon there (``gym.make(env.spec)`` then
adds a ``TimeLimit`` of the same length, which never cuts).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .config import GroundConfig

__all__ = ["CutoffSpec"]


class CutoffSpec:
    """Mixin of the single Gymnasium envs: ``spec.max_episode_steps`` is ``config.max_steps``."""

    _spec = None
    if TYPE_CHECKING:  # given by the env class it mixes into
        config: GroundConfig

    @property
    def spec(self):
        """The ``EnvSpec`` ``gym.make`` set, with this env's ``max_episode_steps`` (None before)."""
        return self._spec

    @spec.setter
    def spec(self, value) -> None:
        if value is not None and value.max_episode_steps is None:
            value = dataclasses.replace(value, max_episode_steps=int(self.config.max_steps))
        self._spec = value
