"""Build a mission's public module surface (MPE2-style ``<mission>_v0`` modules), parallel-first."""

from __future__ import annotations

from pettingzoo.utils.conversions import aec_wrapper_fn

from .centralized import CentralizedEnv
from .parallel import NSBParallelEnv

__all__ = ["mission_api", "vector_api"]


def mission_api(scenario_cls, module_name: str):
    """Return ``(raw_env, GymEnv, parallel_env, env)`` for ``scenario_cls``.

    ``raw_env`` is the PettingZoo ``ParallelEnv`` class, ``GymEnv`` the centralized Gymnasium
    class, ``parallel_env(**kwargs)`` builds the former and ``env(**kwargs)`` its AEC conversion.
    The classes are given ``module_name`` so they pickle by reference.
    """
    doc = (scenario_cls.__module__ and __import__(scenario_cls.__module__, fromlist=["_"]).__doc__) or ""
    raw_env = type("raw_env", (NSBParallelEnv,), {"scenario_cls": scenario_cls, "__module__": module_name,
                                                  "__doc__": doc})
    gym_env = type("GymEnv", (CentralizedEnv,), {"scenario_cls": scenario_cls, "__module__": module_name,
                                                 "__doc__": doc})

    def parallel_env(**kwargs):
        return raw_env(**kwargs)

    parallel_env.__doc__ = f"{scenario_cls.name} as a PettingZoo ParallelEnv (kwargs: the mission config)."
    parallel_env.__module__ = module_name
    return raw_env, gym_env, parallel_env, aec_wrapper_fn(parallel_env)


def vector_api(batch_cls, module_name: str, mixin=None):
    """The native batched Gymnasium class (``gym.make_vec``'s ``vector_entry_point``) of the
    batched mission ``batch_cls``, named ``VectorEnv`` in ``module_name``; ``mixin``: an optional
    class of mission attributes (e.g. MANET's ``robot_position``) put before the base."""
    from .vector import NSBVectorEnv

    doc = (batch_cls.__module__ and __import__(batch_cls.__module__, fromlist=["_"]).__doc__) or ""
    bases = (NSBVectorEnv,) if mixin is None else (mixin, NSBVectorEnv)
    return type("VectorEnv", bases, {"scenario_cls": batch_cls, "__module__": module_name,
                                     "__doc__": doc})
