"""Copies that continue bit for bit: every environment copies and pickles by replay.

``copy.deepcopy(env)`` and ``pickle.loads(pickle.dumps(env))`` give an environment that, fed
the same actions, returns exactly what the original returns, at any point of an episode: the
same observations, rewards, terminations, infos and renderings, bit for bit.

A Pymunk space cannot be copied that exactly once bodies touch (see
:mod:`nsb_gym.envs.core.pmbuffer`), so the state carried by a copy is not the world but what
determines it: the constructor's arguments, the generator states at the last reset (every
draw of the episode comes from them), the reset's ``options`` and the validated actions since
then. Unpickling builds a fresh environment and replays that episode through the same
``reset``/``step`` code, so everything the original computed is computed again, in the same
order, from the same numbers; the replay records itself, so a copy of a copy is exact too.

What this costs and what it leaves out:

* a copy takes the time of the episode so far (a fresh build plus one ``step`` per step since
  the reset; 0.10 s after 500 steps of rigid formation) and its pickle holds the actions
  since the reset (``2 n`` floats per step and env);
* anything done to the environment other than through ``reset`` and ``step`` (changing
  ``env.sim`` or the world by hand) is not in the record, and a copy does not see it;
* the render window or surface is not copied: a copy renders again on its first ``render()``;
* ``spec`` and the Gymnasium seed attribute are carried over as they are.
"""

from __future__ import annotations

import copy

import numpy as np

__all__ = ["ReplayCopy"]

#: attributes of the original that a copy keeps as they are (set from outside, e.g. by gym.make)
#: (``_spec``: where the single Gymnasium envs' ``spec`` property keeps it, see ``spec.py``)
_CARRIED = ("spec", "_spec", "_np_random_seed")


class ReplayCopy:
    """Mixin: ``__getstate__``/``__setstate__`` by replay of the current episode.

    A class using it calls :meth:`_record_reset` in ``reset`` (with the generators about to be
    drawn from, after any seeding) and :meth:`_record_step` in ``step`` (with the validated
    action, after the step succeeded), and defines :meth:`_init_kwargs` (the constructor's
    arguments) and :meth:`_replay` (install the generators, ``reset``, ``step`` each action).
    """

    _record = None

    def _record_reset(self, generators, options) -> None:
        """Start a new record: the states of ``generators`` and a copy of ``options``."""
        self._record = {"rng": [copy.deepcopy(g.bit_generator.state) for g in generators],
                        "options": copy.deepcopy(options), "actions": []}

    def _record_step(self, action: np.ndarray) -> None:
        """Append a copy of the validated ``action`` (float64) to the record."""
        if self._record is not None:
            self._record["actions"].append(np.array(action, dtype=np.float64))

    @staticmethod
    def _generator(state) -> np.random.Generator:
        g = np.random.Generator(getattr(np.random, state["bit_generator"])())
        g.bit_generator.state = state
        return g

    def _init_kwargs(self) -> dict:  # pragma: no cover - defined by each env class
        raise NotImplementedError

    def _replay(self, record) -> None:  # pragma: no cover - defined by each env class
        raise NotImplementedError

    def __getstate__(self):
        carried = {k: self.__dict__[k] for k in _CARRIED if k in self.__dict__}
        return {"init": self._init_kwargs(), "record": self._record, "carried": carried}

    def __setstate__(self, state) -> None:
        type(self).__init__(self, **state["init"])
        if state["record"] is not None:
            self._replay(state["record"])
        self.__dict__.update(state["carried"])
