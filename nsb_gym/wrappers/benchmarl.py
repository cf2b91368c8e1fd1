"""BenchMARL tasks of the nsb_gym missions, on the batched TorchRL env (as BenchMARL runs VMAS).

:class:`NSBTask` enumerates the missions; ``NSBTask.RIGID_FORMATION.get_task(config={...})``
gives the BenchMARL task, whose ``config`` is the mission config (``variant``, ``duration``, ...)
and optionally ``"env"``, the id of a revision of that mission (``"nsb_gym/RigidFormation-v1"``;
default: its v0 env).
Each of BenchMARL's ``num_envs`` is one environment of one :class:`~nsb_gym.wrappers.torchrl.NSBTorchRLEnv`
(B environments per NumPy call), one agent group ``"agents"`` of the mission's robots.
Continuous actions only (velocities in [-1, 1] per robot). Example::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from nsb_gym.wrappers.benchmarl import NSBTask

    task = NSBTask.RIGID_FORMATION.get_task(config={"variant": "drift"})
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
               seed=0, config=ExperimentConfig.get_from_yaml()).run()

Needs the ``benchmarl`` extra (``pip install nsb-gym[benchmarl]``).
"""

from __future__ import annotations

import copy
from typing import Any, Callable

from .._extras import require

require("benchmarl", "nsb_gym.wrappers.benchmarl")

from benchmarl.environments.common import Task, TaskClass  # noqa: E402
from torchrl.data import Composite  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

from .torchrl import NSBTorchRLEnv  # noqa: E402

__all__ = ["NSBTask", "NSBTaskClass"]


class NSBTaskClass(TaskClass):
    """BenchMARL's task class of an nsb_gym mission (``name``: the :class:`NSBTask` member)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        """A constructor of the mission's batched TorchRL env of ``num_envs`` environments."""
        if not continuous_actions:
            raise ValueError("nsb_gym tasks have continuous actions only (velocities per robot); "
                             "use an algorithm with continuous actions")
        config, mission = copy.deepcopy(self.config), self.name.lower()
        env_id = config.pop("env", None)
        if env_id is not None:  # a revision of this mission: "nsb_gym/RigidFormation-v1"
            from ..envs.registry import resolve

            name, _ = resolve(env_id)
            if name != mission:
                raise ValueError(f"config['env']: {env_id!r} is a {name} id, not one of {mission}")
            mission = env_id
        return lambda: NSBTorchRLEnv(mission, num_envs=num_envs, seed=seed, device=device, **config)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        """The episode's steps: the mission's ``duration / dt``."""
        cfg = env.venv.config
        return int(round(cfg.duration / cfg.dt))

    def has_render(self, env: EnvBase) -> bool:
        return False

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {env.group: [f"robot_{i}" for i in range(env.n_agents)]}

    def observation_spec(self, env: EnvBase) -> Composite:
        """The group's ``observation`` only (``alive`` and the infos are not policy inputs)."""
        group = env.group
        spec = env.full_observation_spec_unbatched
        return Composite({group: Composite({"observation": spec[group, "observation"].clone()},
                                           shape=spec[group].shape)})

    def info_spec(self, env: EnvBase) -> Composite | None:
        return None

    def state_spec(self, env: EnvBase) -> Composite | None:
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "nsb_gym"


class NSBTask(Task):
    """The nsb_gym missions as BenchMARL tasks (``get_task(config={...})``; no yaml defaults)."""

    BARYCENTER_VARIANCE = None
    RIGID_FORMATION = None
    CIRCULAR_FORMATION = None
    ESCORT = None
    VESSEL_FLEET = None
    MANET = None
    MOVE_TO_GOAL = None
    KICK_TO_GOAL = None

    @staticmethod
    def associated_class():
        return NSBTaskClass

    def get_task(self, config: dict[str, Any] | None = None) -> TaskClass:
        """The task with mission config ``config`` (None: the mission's defaults)."""
        return NSBTaskClass(name=self.name, config=dict(config or {}))
