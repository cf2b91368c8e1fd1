#!/usr/bin/env python
"""Behaviour cloning from an expert Minari dataset, evaluated against NSB on held-out seeds.

    python train/bc_from_minari.py [--dataset-id ID] [--path DIR] [--mission M --episodes N ...]

1. loads ``--dataset-id`` from ``--path`` (a Minari datasets directory); if it is not there, first
   records it (``--mission``, ``--variant``, ``--method``, ``--episodes``, ``--seed``, as
   ``nsb-gym record``);
2. trains a small torch MLP (normalized observation -> action, tanh output, MSE) for
   ``--epochs`` epochs on every (observation, action) pair of the dataset. ``--arch shared``
   (default): one MLP maps a robot's own observation block to its own action and is applied to
   every robot (the centralized observation is the per-agent observations concatenated in robot
   order, the action the per-robot references), n_robots times the samples and the team's
   permutation symmetry; ``--arch flat``: one MLP on the whole flat observation (it clones far
   worse: the compounding errors of BC);
3. runs the cloned policy and the NSB expert on ``--eval-episodes`` seeds from ``--eval-seed``
   (checked disjoint from the recorded ones) on the env the dataset recovers, and prints a table
   of return and final task errors (mean ± 95 % interval, plus paired differences to NSB), the
   table of ``nsb-gym evaluate``.

Needs the ``data`` extra (Minari) and torch. The defaults (20 episodes of barycenter_variance,
20 epochs, 10 evaluation seeds) run in about a minute and a half on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np


def build_parser():
    """The options (defaults shown by ``--help``)."""
    ap = argparse.ArgumentParser(prog="bc_from_minari.py", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--dataset-id", default=None,
                    help="Minari id (None: nsb_gym/MISSION/VARIANT-METHOD-v0)")
    ap.add_argument("--path", default=os.environ.get("MINARI_DATASETS_PATH") or "runs/minari",
                    help="Minari datasets directory")
    g = ap.add_argument_group("recording, when the dataset is not in --path")
    g.add_argument("--mission", default="barycenter_variance", help="mission to record")
    g.add_argument("--variant", default=None, help="mission variant (None: its first)")
    g.add_argument("--method", default="nsb", help="expert to record")
    g.add_argument("--episodes", type=int, default=20, help="episodes to record")
    g.add_argument("--seed", type=int, default=0, help="seed of the first recorded episode")
    g.add_argument("--duration", type=float, default=None,
                   help="episode length in simulated s (None: the variant's)")
    t = ap.add_argument_group("behaviour cloning")
    t.add_argument("--arch", default="shared", choices=["shared", "flat"],
                   help="one MLP per robot block shared by all robots, or one on the flat obs")
    t.add_argument("--epochs", type=int, default=20)
    t.add_argument("--batch-size", type=int, default=256)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--hidden", type=int, default=128, help="width of the two hidden layers")
    t.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    t.add_argument("--train-seed", type=int, default=0, help="torch seed")
    e = ap.add_argument_group("evaluation")
    e.add_argument("--eval-episodes", type=int, default=10)
    e.add_argument("--eval-seed", type=int, default=10_000,
                   help="first evaluation seed (held out: not a recorded seed)")
    e.add_argument("--final-window", type=float, default=5.0,
                   help="final task errors: mean over the last s of an episode")
    return ap


def get_dataset(args):
    """The dataset ``args`` name, recorded first if it is not in ``args.path``."""
    from nsb_gym.training.record import default_dataset_id, load, record_dataset

    ds_id = args.dataset_id
    if ds_id is None:
        from nsb_gym.envs.registry import latest_id, load_latest

        # the mission's newest revision is what record_dataset records (version: its revision)
        cfg = load_latest(args.mission).GymEnv.scenario_cls.config_cls
        ds_id = default_dataset_id(args.mission, args.variant or cfg.VARIANTS[0], args.method,
                                   int(latest_id(args.mission).rsplit("-v", 1)[1]))
    try:
        return load(ds_id, path=args.path)
    except FileNotFoundError:
        print(f"recording {ds_id} into {args.path}", flush=True)
        kwargs = {} if args.duration is None else {"duration": args.duration}
        return record_dataset(args.mission, args.episodes, variant=args.variant,
                              method=args.method, seed=args.seed, dataset_id=ds_id,
                              path=args.path, env_kwargs=kwargs, progress=True)


def transitions(dataset, n_robots=1):
    """(observations, actions) float32 arrays of every step (the last observation of each
    episode, which has no action, is dropped); with ``n_robots`` > 1, one row per robot and
    step (each robot's observation block and action)."""
    obs, act = [], []
    for ep in dataset.iterate_episodes():
        obs.append(np.asarray(ep.observations[:-1], np.float32))
        act.append(np.asarray(ep.actions, np.float32))
    obs, act = np.concatenate(obs), np.concatenate(act)
    return obs.reshape(-1, obs.shape[1] // n_robots), act.reshape(-1, act.shape[1] // n_robots)


class BCPolicy:
    """A cloned policy: normalization statistics and the MLP; ``act`` as the evaluator wants it
    (the flat action of the centralized env). With ``n_robots`` > 1 the MLP acts per robot."""

    def __init__(self, net, mean, std, spec, label="bc", n_robots=1):
        self.net, self.mean, self.std, self.spec, self.label = net, mean, std, spec, label
        self.n_robots = n_robots

    def act(self, obs):
        """The flat action (d n,) of the cloned policy at the flat observation ``obs``."""
        import torch

        x = np.asarray(obs, np.float32).reshape(self.n_robots, -1)
        with torch.no_grad():
            a = self.net(torch.from_numpy((x - self.mean) / self.std)).numpy()
        return a.reshape(-1)


def train_bc(obs, act, epochs, batch_size, lr, hidden, seed=0, log=print):
    """An MLP obs -> action (two tanh hidden layers, tanh output) fitted by MSE; returns
    ``(net, mean, std, final_loss)``."""
    import torch
    from torch import nn

    torch.manual_seed(seed)
    mean = obs.mean(0)
    std = obs.std(0) + 1e-6
    x = torch.from_numpy((obs - mean) / std)
    y = torch.from_numpy(act)
    net = nn.Sequential(nn.Linear(x.shape[1], hidden), nn.Tanh(), nn.Linear(hidden, hidden),
                        nn.Tanh(), nn.Linear(hidden, y.shape[1]), nn.Tanh())
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    loss = float("nan")
    for epoch in range(epochs):
        perm = torch.randperm(x.shape[0], generator=gen)
        total = 0.0
        for i in range(0, x.shape[0], batch_size):
            idx = perm[i:i + batch_size]
            lb = nn.functional.mse_loss(net(x[idx]), y[idx])
            opt.zero_grad()
            lb.backward()
            opt.step()
            total += float(lb.detach()) * idx.numel()
        loss = total / x.shape[0]
        if epoch == 0 or (epoch + 1) % max(1, epochs // 5) == 0 or epoch == epochs - 1:
            log(f"epoch {epoch + 1}/{epochs}: train MSE {loss:.3g}")
    net.eval()
    return net, mean, std, loss


def main(argv=None):
    """Run the example; returns ``{"summary": [...], "table": str, "train_mse": float}``."""
    args = build_parser().parse_args(argv)
    from nsb_gym._extras import require

    require("data", "bc_from_minari.py")
    require("train", "bc_from_minari.py")
    import torch

    from nsb_gym.training.evaluate import EXPERTS, aggregate, markdown_table, run_episode
    from nsb_gym.training.record import episode_seeds

    torch.set_num_threads(max(1, args.threads))
    t0 = time.time()
    ds = get_dataset(args)
    env = ds.recover_environment()
    n = env.unwrapped.n_robots if args.arch == "shared" else 1
    env.close()
    obs, act = transitions(ds, n)
    print(f"dataset {ds.id}: {ds.total_episodes} episodes, {ds.total_steps} steps; "
          f"{args.arch} MLP on {obs.shape[0]} samples, obs {obs.shape[1]} -> action {act.shape[1]}"
          f" ({time.time() - t0:.1f} s)", flush=True)
    t1 = time.time()
    net, mean, std, mse = train_bc(obs, act, args.epochs, args.batch_size, args.lr, args.hidden,
                                   seed=args.train_seed)
    print(f"trained in {time.time() - t1:.1f} s", flush=True)
    env_spec = ds.env_spec
    spec = {"env": env_spec.id, "env_kwargs": dict(env_spec.kwargs), "residual": None}
    recorded = set(s for s in episode_seeds(ds) if s is not None)
    seeds = list(range(args.eval_seed, args.eval_seed + args.eval_episodes))
    if recorded.intersection(seeds):
        raise SystemExit(f"--eval-seed: seeds {sorted(recorded.intersection(seeds))} are in the "
                         "dataset; choose held-out ones")
    expert = (ds.storage.metadata.get("nsb_gym") or {}).get("method", "nsb")
    methods = ["nsb"] + ([expert] if expert in EXPERTS and expert != "nsb" else [])
    policy = BCPolicy(net, mean, std, spec, label=f"bc {args.arch} ({expert})", n_robots=n)
    t2 = time.time()
    rows = []
    for s in seeds:
        for m in methods:
            rows.append(run_episode(m, spec, s).metrics(final_window=args.final_window))
        rows.append(run_episode(policy.label, spec, s, policy=policy)
                    .metrics(final_window=args.final_window))
    summary = aggregate(rows)
    kw = f" {spec['env_kwargs']}" if spec["env_kwargs"] else ""
    title = (f"{env_spec.id}{kw}: BC from {ds.id} ({ds.total_episodes} episodes) vs NSB, "
             f"{len(seeds)} held-out seeds {seeds[0]}-{seeds[-1]}")
    table = markdown_table(summary, title=title)
    print(f"evaluated in {time.time() - t2:.1f} s (total {time.time() - t0:.1f} s)\n")
    print(table)
    return {"summary": summary, "table": table, "train_mse": mse}


if __name__ == "__main__":
    main()
    sys.exit(0)
