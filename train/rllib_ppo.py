#!/usr/bin/env python
"""Multi-agent PPO with one policy shared by all robots, through Ray RLlib (new API stack).

    python train/rllib_ppo.py --mission rigid_formation [--variant V] [--env-kwargs JSON]
        [--iterations N] [--num-env-runners K] [--address auto|HOST:PORT] [--seed S] [--out DIR]

Needs the ``rllib`` extra (``pip install torch==2.13.0 && pip install -e .[rllib]``). Every robot
is an agent of the mission's PettingZoo parallel env (``nsb_gym.envs.<mission>_v0.parallel_env``,
or a revision's with an id: ``--mission nsb_gym/RigidFormation-v1``),
wrapped in RLlib's ``ParallelPettingZooEnv``; every agent id maps to the one RLModule ``shared``,
so robots that are lost and come back as new agents (escort with ``remove_failed``: ``robot_0``
then ``robot_0_r1``) need nothing special. PPO learns from scratch (no NSB residual).

Without ``--address`` a local Ray instance is started (``ray.init(address="local")``: it never
joins a cluster it happens to find); ``--address auto`` (or ``HOST:6379``) joins an existing
cluster started with ``ray start --head`` (every node needs nsb_gym and the extra installed).

The run folder ``--out`` gets ``checkpoint/`` (``Algorithm.save_to_path``; restore with
``ray.rllib.algorithms.algorithm.Algorithm.from_checkpoint``), ``results.csv`` (one row per
iteration: episode return mean, env and agent steps sampled, wall time, steps per second) and
``config.json`` (the options). RLlib smooths ``episode_return_mean`` over the last 100 episodes
and its sampling timer (``sample_time_s_ema``) as an EMA (coefficient 0.01; exact in iteration 1);
``time_this_iter_s`` is the iteration's own wall time. In RLlib's multi-agent metrics an *env
step* is one step of the whole team and an *agent step* one robot's step (env steps x live
robots); ``episode_return_mean`` is the sum over agents of their returns (the team reward times
the robots, for a shared reward), ``agent_return_mean`` the mean over agent ids of one agent's.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import sys
import time

__all__ = ["build_parser", "make_env", "build_config", "train", "main"]

CSV_FIELDS = ("iteration", "episode_return_mean", "agent_return_mean", "episode_len_mean",
              "num_episodes", "env_steps_sampled", "agent_steps_sampled",
              "env_steps_sampled_lifetime", "time_this_iter_s", "sample_time_s_ema",
              "env_steps_per_s", "agent_steps_per_s", "time_total_s")


def build_parser(prog="rllib_ppo.py") -> argparse.ArgumentParser:
    """Command-line options (``--help`` lists them with their defaults)."""
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--mission", "--env", dest="mission", default="rigid_formation",
                    help="mission name (nsb_gym.MISSIONS: its v0 env) or a Gymnasium id of it, "
                         "v0 or a revision, e.g. escort or nsb_gym/Escort-v2")
    ap.add_argument("--variant", default=None, help="mission variant (default: the mission's)")
    ap.add_argument("--env-kwargs", default="{}",
                    help='JSON dict of extra mission kwargs, e.g. \'{"duration": 20}\'')
    ap.add_argument("--iterations", type=int, default=10,
                    help="PPO iterations (algo.train() calls)")
    ap.add_argument("--num-env-runners", type=int, default=1,
                    help="remote EnvRunner actors sampling in parallel (0: sample in the driver)")
    ap.add_argument("--num-envs-per-env-runner", type=int, default=1,
                    help="envs stepped together (one batched forward pass) by each EnvRunner")
    ap.add_argument("--sample-timeout-s", type=float, default=600.0,
                    help="wait this long for the remote EnvRunners' samples (0: no limit); RLlib's "
                         "default 60 s silently drops a slow runner's whole batch")
    ap.add_argument("--address", default=None,
                    help="Ray cluster to join (auto, or HEAD:6379); default: start a local Ray")
    ap.add_argument("--num-cpus", type=int, default=None,
                    help="CPUs of the local Ray (default: all the machine's); "
                         "ignored with --address")
    ap.add_argument("--torch-threads", type=int, default=1,
                    help="torch threads of the driver (its learner and, with 0 env runners, "
                         "sampling); Ray gives each remote EnvRunner OMP_NUM_THREADS=1")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="run folder (default runs/rllib-<mission>-s<seed>)")
    ppo = ap.add_argument_group("PPO")
    ppo.add_argument("--train-batch-size", type=int, default=4000,
                     help="env steps per iteration (RLlib counts env steps; "
                          "agent steps = env steps x robots)")
    ppo.add_argument("--minibatch-size", type=int, default=256,
                     help="agent steps per SGD minibatch")
    ppo.add_argument("--num-epochs", type=int, default=5)
    ppo.add_argument("--lr", type=float, default=3e-4)
    ppo.add_argument("--gamma", type=float, default=0.99)
    ppo.add_argument("--lambda", dest="lambda_", type=float, default=0.95)
    ppo.add_argument("--clip-param", type=float, default=0.2)
    ppo.add_argument("--vf-clip-param", type=float, default=math.inf,
                     help="value-loss clip (RLlib's default 10 is tiny for these returns)")
    ppo.add_argument("--entropy-coeff", type=float, default=0.0)
    ppo.add_argument("--net-arch", default="64,64", help="hidden sizes, comma separated")
    ppo.add_argument("--obs-filter", action=argparse.BooleanOptionalAction, default=True,
                     help="running mean/std normalization of observations (MeanStdFilter)")
    return ap


def _mission_name(name: str) -> str:
    """The mission name of a name or an nsb_gym id (v0 or a revision)."""
    return _mission_module(name)[0]


def _mission_module(name: str):
    """``(mission name, module)`` of a mission name or an nsb_gym id.

    A name gives its v0 module, an id its revision's (``nsb_gym/RigidFormation-v1`` ->
    ``rigid_formation_v1``).
    """
    from nsb_gym.envs.registry import GYM_IDS, MISSIONS, REVISIONS, load, resolve

    if name in MISSIONS:
        return name, load(name)
    if name in GYM_IDS or name in REVISIONS:
        return resolve(name)
    raise SystemExit(f"unknown mission {name!r}; expected one of {sorted(MISSIONS)} "
                     f"or {sorted(GYM_IDS) + sorted(REVISIONS)}")


def env_kwargs(args) -> dict:
    """The mission kwargs of the options (``--env-kwargs`` plus ``--variant``)."""
    kw = json.loads(args.env_kwargs)
    if not isinstance(kw, dict):
        raise SystemExit(f"--env-kwargs: expected a JSON dict, got {args.env_kwargs!r}")
    if args.variant:
        kw["variant"] = args.variant
    return kw


def make_env(env_config: dict):
    """RLlib env creator: ``{"mission": name or id, **mission kwargs}`` -> a ``MultiAgentEnv``.

    A name gives the mission's v0 env, an id such as ``nsb_gym/RigidFormation-v1`` that revision.

    ``ParallelPettingZooEnv`` takes its agents and spaces from the agents alive at its first
    reset; a mission whose robots come back as new agents (``remove_failed``) lists them in the
    env's ``possible_agents``, so those and their spaces are copied over (RLlib builds every
    episode's spaces from ``possible_agents``).
    """
    import gymnasium as gym
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    cfg = dict(env_config)
    par = _mission_module(cfg.pop("mission"))[1].parallel_env(**cfg)

    class NSBParallelPettingZooEnv(ParallelPettingZooEnv):
        def __init__(self, env):
            super().__init__(env)
            self.possible_agents = list(env.possible_agents)
            self.observation_spaces = {a: env.observation_space(a) for a in self.possible_agents}
            self.action_spaces = {a: env.action_space(a) for a in self.possible_agents}
            self.observation_space = gym.spaces.Dict(self.observation_spaces)
            self.action_space = gym.spaces.Dict(self.action_spaces)
            self.agents = list(env.agents)

        def reset(self, *, seed=None, options=None):
            out = super().reset(seed=seed, options=options)
            self.agents = list(self.par_env.agents)
            return out

        def step(self, action_dict):
            out = super().step(action_dict)
            self.agents = list(self.par_env.agents)
            return out

    return NSBParallelPettingZooEnv(par)


def build_config(args):
    """The ``PPOConfig`` of the options (one RLModule ``shared`` for every agent)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    register_env("nsb_gym_parallel", make_env)
    _mission_name(args.mission)  # checked here; an id keeps its revision in the env config
    env_config = dict(env_kwargs(args), mission=args.mission)
    hiddens = [int(h) for h in args.net_arch.split(",") if h.strip()]
    runners = dict(num_env_runners=args.num_env_runners,
                   num_envs_per_env_runner=args.num_envs_per_env_runner,
                   sample_timeout_s=args.sample_timeout_s or None)
    if args.obs_filter:
        from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter

        runners["env_to_module_connector"] = lambda env, spaces=None, device=None: \
            MeanStdFilter(multi_agent=True)
    return (
        PPOConfig()
        .environment("nsb_gym_parallel", env_config=env_config)
        .env_runners(**runners)
        .multi_agent(policies={"shared"},
                     policy_mapping_fn=lambda agent_id, *a, **k: "shared")
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec()}),
                   model_config=DefaultModelConfig(fcnet_hiddens=hiddens, vf_share_layers=False))
        .training(train_batch_size_per_learner=args.train_batch_size,
                  minibatch_size=args.minibatch_size, num_epochs=args.num_epochs, lr=args.lr,
                  gamma=args.gamma, lambda_=args.lambda_, clip_param=args.clip_param,
                  vf_clip_param=args.vf_clip_param, entropy_coeff=args.entropy_coeff)
        .debugging(seed=args.seed)
    )


def _total(v):
    """A metric that RLlib reports either as a number or as a dict per agent / module."""
    if isinstance(v, dict):
        return float(sum(_total(x) for x in v.values()))
    return float("nan") if v is None else float(v)


def _row(result: dict) -> dict:
    from ray.rllib.utils.metrics import (
        ENV_RUNNER_RESULTS,
        ENV_RUNNER_SAMPLING_TIMER,
        EPISODE_LEN_MEAN,
        EPISODE_RETURN_MEAN,
        NUM_AGENT_STEPS_SAMPLED,
        NUM_ENV_STEPS_SAMPLED,
        NUM_ENV_STEPS_SAMPLED_LIFETIME,
        NUM_EPISODES,
        TIMERS,
    )

    er = result.get(ENV_RUNNER_RESULTS, {})
    agent_returns = er.get("agent_episode_returns_mean") or {}
    env_steps = _total(er.get(NUM_ENV_STEPS_SAMPLED, 0))
    agent_steps = _total(er.get(NUM_AGENT_STEPS_SAMPLED, 0))
    wall = float(result.get("time_this_iter_s", float("nan")))
    return dict(
        iteration=int(result["training_iteration"]),
        episode_return_mean=_total(er.get(EPISODE_RETURN_MEAN)),
        agent_return_mean=(sum(agent_returns.values()) / len(agent_returns)
                           if agent_returns else float("nan")),
        episode_len_mean=_total(er.get(EPISODE_LEN_MEAN)),
        num_episodes=_total(er.get(NUM_EPISODES, 0)),
        env_steps_sampled=env_steps,
        agent_steps_sampled=agent_steps,
        env_steps_sampled_lifetime=_total(result.get(NUM_ENV_STEPS_SAMPLED_LIFETIME,
                                                     er.get(NUM_ENV_STEPS_SAMPLED_LIFETIME))),
        time_this_iter_s=wall,
        sample_time_s_ema=_total(result.get(TIMERS, {}).get(ENV_RUNNER_SAMPLING_TIMER)),
        env_steps_per_s=env_steps / wall if wall > 0 else float("nan"),
        agent_steps_per_s=agent_steps / wall if wall > 0 else float("nan"),
        time_total_s=float(result.get("time_total_s", float("nan"))),
    )


def train(args) -> dict:
    """Run ``args.iterations`` PPO iterations; write the run folder; return the last CSV row."""
    import ray
    import torch

    torch.set_num_threads(args.torch_threads)
    mission = _mission_name(args.mission)
    out = args.out or os.path.join("runs", f"rllib-{mission}-s{args.seed}")
    os.makedirs(out, exist_ok=True)
    if args.address:
        ray.init(address=args.address, include_dashboard=False)
    else:
        ray.init(address="local", num_cpus=args.num_cpus, include_dashboard=False)
    try:
        import gymnasium

        with open(os.path.join(out, "config.json"), "w") as f:
            json.dump(dict(vars(args), mission=mission, env_kwargs=env_kwargs(args),
                           versions=dict(ray=ray.__version__, gymnasium=gymnasium.__version__,
                                         python=platform.python_version()),
                           cluster_cpus=ray.cluster_resources().get("CPU")), f, indent=2)
        algo = build_config(args).build_algo()
        row = {}
        with open(os.path.join(out, "results.csv"), "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
            w.writeheader()
            for _ in range(args.iterations):
                row = _row(algo.train())
                w.writerow(row)
                f.flush()
                print(f"iter {row['iteration']:4d}  return {row['episode_return_mean']:12.1f}  "
                      f"(per agent {row['agent_return_mean']:10.1f})  "
                      f"env steps {row['env_steps_sampled']:7.0f}  "
                      f"agent steps {row['agent_steps_sampled']:7.0f}  "
                      f"{row['time_this_iter_s']:6.1f} s  "
                      f"{row['env_steps_per_s']:7.0f} env steps/s  "
                      f"{row['agent_steps_per_s']:7.0f} agent steps/s", flush=True)
        ckpt = algo.save_to_path(os.path.abspath(os.path.join(out, "checkpoint")))
        print(f"checkpoint: {ckpt}\nresults: {os.path.join(out, 'results.csv')}", flush=True)
        algo.stop()
        return row
    finally:
        ray.shutdown()


def main(argv=None) -> int:
    """Entry point."""
    args = build_parser().parse_args(argv)
    try:
        import ray.rllib  # noqa: F401
    except ImportError:
        print("train/rllib_ppo.py needs Ray RLlib: pip install torch==2.13.0 && "
              "pip install -e '.[rllib]'", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    train(args)
    print(f"wall {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
