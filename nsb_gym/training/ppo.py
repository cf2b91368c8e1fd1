"""PPO or SAC (Stable-Baselines3) on any nsb_gym id, learning a residual on top of NSB or from
scratch.

``python train/ppo_residual.py --env nsb_gym/RigidFormation-v0`` (or ``nsb-gym train ...``;
``train/sac_residual.py`` is the same with ``--algo sac``) trains with the defaults below on 2 CPU
cores and writes a run folder::

    DIR/config.json       run spec (env, kwargs, residual, algorithm settings, versions) for evaluate.py
    DIR/model.zip         final policy            DIR/vecnormalize.pkl   normalization statistics
    DIR/monitor.csv       training episodes       DIR/eval/              evaluations.npz, best_model.zip
                                                  (with its config.json and vecnormalize.pkl)
    DIR/checkpoints/      periodic checkpoints    DIR/tb/                TensorBoard logs
    DIR/curve.png         learning curve (training episodes' return against agent steps) with the
                          NSB expert's return on seeds of the same distribution (and, with
                          ``--ideal``, NSB on the ideal variant); DIR/curve.csv its numbers

``--config FILE`` reads a JSON dict of options (``train/configs/*.json``: the settings the README's
results were trained with); options given on the command line win.

The residual policy starts from the expert: SB3 initialises the action head with gain 0.01 (mean
residual ~ 0), and ``--log-std-init`` (default -1.0 for residuals) keeps the initial exploration
noise at ~0.37 * scale, so early episodes are near-NSB rather than random.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from .._help import HelpFormatter

__all__ = ["build_parser", "parse_args", "train", "main", "DEFAULTS", "SAC_DEFAULTS"]

DEFAULTS = dict(timesteps=200_000, n_envs=4, seed=0, residual_scale=0.3, project="null",
                n_steps=256, batch_size=256, n_epochs=5, learning_rate=3e-4, gamma=0.99,
                gae_lambda=0.95, ent_coef=0.0, clip_range=0.2, net_arch="64,64")
#: SAC's own defaults (``--algo sac``): replay buffer, start, updates per vector step, tau
SAC_DEFAULTS = dict(buffer_size=1_000_000, learning_starts=10_000, train_freq=1,
                    gradient_steps=8, tau=0.005, sac_batch_size=512)


def build_parser(prog="ppo_residual.py") -> argparse.ArgumentParser:
    """Command-line options of the trainer (``--help`` lists them with their defaults)."""
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0],
                                 formatter_class=HelpFormatter)
    d = DEFAULTS
    ap.add_argument("--config", default=None,
                    help="JSON file of options (keys: option names with _), e.g. train/configs/*.json; "
                         "command-line options win")
    ap.add_argument("--algo", choices=["ppo", "sac"], default="ppo",
                    help="PPO (on-policy, large batches) or SAC (off-policy)")
    ap.add_argument("--env", default="nsb_gym/RigidFormation-v1",
                    help="registered nsb_gym id (the newest revision of mission 2 by default)")
    ap.add_argument("--ideal", default=None,
                    help="ideal variant: its NSB return is drawn on the learning curve")
    ap.add_argument("--variant", default=None, help="mission variant, e.g. hard (default: the mission's)")
    ap.add_argument("--env-kwargs", default="{}", help="JSON dict of extra mission kwargs")
    ap.add_argument("--timesteps", type=int, default=d["timesteps"], help="training agent-env steps")
    ap.add_argument("--n-envs", type=int, default=d["n_envs"], help="environments stepped in parallel")
    ap.add_argument("--vec", choices=["batched", "dummy", "subproc"], default="batched",
                    help="vectorization: one native batched env of --n-envs environments "
                         "(default), or SB3's DummyVecEnv / SubprocVecEnv of single envs")
    ap.add_argument("--num-workers", type=int, default=1,
                    help="worker processes the batched env is split over (--vec batched)")
    ap.add_argument("--seed", type=int, default=d["seed"], help="training seed (envs, policy)")
    ap.add_argument("--out", default=None, help="run folder (default runs/<env>-<mode>-s<seed>)")
    res = ap.add_mutually_exclusive_group()
    res.add_argument("--no-residual", action="store_true", help="PPO from scratch (no NSB expert)")
    ap.add_argument("--residual-scale", type=float, default=d["residual_scale"],
                    help="largest residual per axis, in action units (fraction of max speed)")
    ap.add_argument("--project", choices=["null", "none"], default=d["project"],
                    help="residual projected into the null space of the protected tasks, or not")
    ap.add_argument("--levels", type=int, default=None,
                    help="protected priority levels (default: all active tasks but the lowest)")
    ap.add_argument("--saturation", choices=["project", "uniform", "robot"], default="project",
                    help="how the command is kept in each robot's speed disc (wrappers.residual)")
    ap.add_argument("--no-expert-obs", action="store_true", help="do not append the expert action")
    ap.add_argument("--multiagent", action="store_true",
                    help="one policy shared by all agents of the PettingZoo env")
    ap.add_argument("--vecnormalize", action=argparse.BooleanOptionalAction, default=True,
                    help="normalize observations and rewards")
    ap.add_argument("--n-steps", type=int, default=d["n_steps"], help="PPO rollout steps per env and update")
    ap.add_argument("--batch-size", type=int, default=d["batch_size"], help="PPO minibatch size")
    ap.add_argument("--n-epochs", type=int, default=d["n_epochs"], help="PPO epochs per update")
    ap.add_argument("--learning-rate", type=float, default=d["learning_rate"], help="Adam step size")
    ap.add_argument("--gamma", type=float, default=d["gamma"], help="discount factor")
    ap.add_argument("--gae-lambda", type=float, default=d["gae_lambda"], help="GAE lambda")
    ap.add_argument("--ent-coef", type=float, default=d["ent_coef"], help="entropy bonus weight")
    ap.add_argument("--clip-range", type=float, default=d["clip_range"], help="PPO ratio clip")
    ap.add_argument("--target-kl", type=float, default=None, help="stop an update's epochs past this KL")
    ap.add_argument("--log-std-init", type=float, default=None,
                    help="initial log std of the policy (default -1.0 residual, 0.0 scratch)")
    ap.add_argument("--net-arch", default=d["net_arch"], help="hidden sizes, comma separated")
    ap.add_argument("--sde", action=argparse.BooleanOptionalAction, default=False,
                    help="generalized state-dependent exploration (smooth in time)")
    ap.add_argument("--sde-sample-freq", type=int, default=-1,
                    help="steps between gSDE noise resamples (-1: once per rollout)")
    ap.add_argument("--eval-freq", type=int, default=20_000, help="timesteps between evaluations (0: off)")
    ap.add_argument("--eval-episodes", type=int, default=4,
                    help="whole episodes (fixed seeds) per evaluation, whatever the entries per env")
    ap.add_argument("--checkpoint-freq", type=int, default=50_000, help="timesteps between checkpoints (0: off)")
    ap.add_argument("--tensorboard", action=argparse.BooleanOptionalAction, default=True,
                    help="write TensorBoard logs to the run folder")
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True,
                    help="progress bars (training, the NSB reference)")
    ap.add_argument("--torch-threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--warm-start", default=None,
                    help="DIR/model.zip of a previous run to start from (its policy and statistics)")
    ap.add_argument("--curve", action=argparse.BooleanOptionalAction, default=True,
                    help="write curve.png / curve.csv (learning curve with the NSB reference)")
    sac = ap.add_argument_group("SAC (--algo sac)")
    sd = SAC_DEFAULTS
    sac.add_argument("--buffer-size", type=int, default=sd["buffer_size"], help="replay buffer transitions")
    sac.add_argument("--learning-starts", type=int, default=sd["learning_starts"],
                     help="transitions collected before the first update")
    sac.add_argument("--train-freq", type=int, default=sd["train_freq"], help="vector steps between updates")
    sac.add_argument("--gradient-steps", type=int, default=sd["gradient_steps"],
                     help="gradient steps per update")
    sac.add_argument("--tau", type=float, default=sd["tau"], help="target network Polyak factor")
    sac.add_argument("--sac-batch-size", type=int, default=sd["sac_batch_size"], help="SAC minibatch size")
    return ap


def parse_args(argv=None, prog="ppo_residual.py", defaults=None):
    """Parse ``argv``; ``--config FILE`` (JSON) replaces the defaults, the command line wins."""
    ap = build_parser(prog)
    if defaults:
        ap.set_defaults(**defaults)
    pre, _ = ap.parse_known_args(argv)
    if pre.config:
        with open(pre.config) as f:
            conf = json.load(f)
        if not isinstance(conf, dict):
            raise ValueError(f"--config {pre.config}: expected a JSON object of options")
        known = {a.dest for a in ap._actions}
        bad = sorted(set(conf) - known)
        if bad:
            raise ValueError(f"--config {pre.config}: unknown options {bad}")
        for k in ("env_kwargs",):
            if isinstance(conf.get(k), dict):
                conf[k] = json.dumps(conf[k])
        ap.set_defaults(**conf)
    return ap.parse_args(argv)


def _spec(args) -> dict:
    try:
        env_kwargs = json.loads(args.env_kwargs)
    except json.JSONDecodeError as e:
        raise ValueError(f"--env-kwargs: not JSON ({e}): {args.env_kwargs!r}") from None
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"--env-kwargs: expected a JSON object, got {args.env_kwargs!r}")
    if args.variant is not None:
        env_kwargs["variant"] = args.variant
    residual = None
    if not args.no_residual:
        residual = dict(scale=args.residual_scale, project=args.project, levels=args.levels,
                        saturation=args.saturation, expert_in_obs=not args.no_expert_obs)
    return {"env": args.env, "env_kwargs": env_kwargs, "residual": residual,
            "multiagent": bool(args.multiagent), "algo": args.algo}


def _warm_start(model, venv, path):
    """Start from a previous run's policy (same observation and action spaces) and, with
    VecNormalize, its normalization statistics (``vecnormalize.pkl`` beside the model)."""
    import pickle

    from stable_baselines3.common.vec_env import VecNormalize

    if not os.path.exists(path):
        raise FileNotFoundError(f"--warm-start: {path} does not exist")
    try:
        model.set_parameters(path, exact_match=True, device="cpu")
    except (ValueError, RuntimeError) as e:
        raise ValueError(f"--warm-start {path}: its policy does not fit this run's spaces ({e})") from e
    stats = os.path.join(os.path.dirname(os.path.abspath(path)), "vecnormalize.pkl")
    if isinstance(venv, VecNormalize) and os.path.exists(stats):
        with open(stats, "rb") as f:
            old = pickle.load(f)
        if old.obs_rms.mean.shape != venv.obs_rms.mean.shape:
            raise ValueError(f"--warm-start {path}: its normalization statistics do not fit")
        venv.obs_rms, venv.ret_rms = old.obs_rms, old.ret_rms


def _default_out(spec, seed):
    from .common import label_of

    name = spec["env"].split("/")[-1]
    from .common import variant_of

    variant = variant_of(spec)
    return os.path.join("runs", f"{name}-{variant}-{label_of(spec)}-s{seed}")


def train(args) -> dict:
    """Train from parsed ``args`` (see :func:`build_parser`); returns a summary dict."""
    import numpy as np
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from .common import label_of, make_vec_env

    if args.timesteps < 1:
        raise ValueError(f"--timesteps: expected >= 1, got {args.timesteps}")
    from ..wrappers.sb3 import set_torch_threads

    set_torch_threads(args.torch_threads)
    spec = _spec(args)
    out = args.out or _default_out(spec, args.seed)
    os.makedirs(out, exist_ok=True)
    venv = make_vec_env(spec, args.n_envs, args.seed, args.vec,
                        monitor_path=os.path.join(out, "monitor.csv"),
                        num_workers=args.num_workers)
    if args.vecnormalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=args.gamma)
    log_std = args.log_std_init if args.log_std_init is not None else (-1.0 if spec["residual"] else 0.0)
    arch = [int(x) for x in args.net_arch.split(",") if x]
    n_entries = venv.num_envs
    tb = os.path.join(out, "tb") if args.tensorboard else None
    if args.algo == "sac":
        from stable_baselines3 import SAC

        batch = args.sac_batch_size
        model: SAC | PPO
        model = SAC("MlpPolicy", venv, learning_rate=args.learning_rate, buffer_size=args.buffer_size,
                    learning_starts=args.learning_starts, batch_size=batch, tau=args.tau,
                    gamma=args.gamma, train_freq=args.train_freq, gradient_steps=args.gradient_steps,
                    use_sde=args.sde, sde_sample_freq=args.sde_sample_freq, seed=args.seed,
                    device="cpu", policy_kwargs=dict(net_arch=arch, log_std_init=log_std),
                    tensorboard_log=tb, verbose=0)
    else:
        batch = min(args.batch_size, args.n_steps * n_entries)
        model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=batch, n_epochs=args.n_epochs,
                    learning_rate=args.learning_rate, gamma=args.gamma, gae_lambda=args.gae_lambda,
                    ent_coef=args.ent_coef, clip_range=args.clip_range, seed=args.seed, device="cpu",
                    use_sde=args.sde, sde_sample_freq=args.sde_sample_freq, target_kl=args.target_kl,
                    policy_kwargs=dict(net_arch=arch, log_std_init=log_std),
                    tensorboard_log=tb, verbose=0)
    if args.warm_start:
        _warm_start(model, venv, args.warm_start)
    callbacks: list[BaseCallback] = []
    eval_seed = args.seed + 10_000
    reference = None
    if args.eval_freq > 0:
        # every evaluation replays whole episodes of the same seeds (all entries of an env are
        # one episode), so the curve compares like with like; the zero action on those seeds is
        # the reference (the NSB expert for residual runs)
        from .callbacks import EpisodeEval, episode_returns

        evaluator = EpisodeEval(spec, eval_seed, args.eval_episodes,
                                max(1, args.eval_freq // n_entries), os.path.join(out, "eval"),
                                norm=venv if isinstance(venv, VecNormalize) else None,
                                verbose=int(bool(args.progress)))
        callbacks.append(evaluator)
        if spec["residual"] is not None:
            if args.progress:
                print("reference: the zero residual (= NSB expert) on the evaluation seeds ...",
                      flush=True)
            ret, _ = episode_returns("zero_residual", spec,
                                     list(range(eval_seed, eval_seed + args.eval_episodes)),
                                     progress="NSB reference" if args.progress else None)
            mean, std = float(ret.mean()), float(ret.std())
            evaluator.reference = mean
            reference = {"zero_residual_return_mean": mean, "zero_residual_return_std": std,
                         "episodes": int(ret.size)}
            if args.progress:
                print(f"reference (zero residual = NSB expert) on the evaluation seeds: {mean:.2f} +/- {std:.2f}")
    if args.checkpoint_freq > 0:
        callbacks.append(CheckpointCallback(max(1, args.checkpoint_freq // n_entries),
                                            os.path.join(out, "checkpoints"), name_prefix="model",
                                            save_vecnormalize=True))
    algo_keys = (("timesteps", "n_envs", "vec", "seed", "vecnormalize", "learning_rate", "gamma",
                  "net_arch", "sde", "sde_sample_freq")
                 + (("buffer_size", "learning_starts", "train_freq", "gradient_steps", "tau")
                    if args.algo == "sac" else
                    ("n_steps", "n_epochs", "gae_lambda", "ent_coef", "clip_range", "target_kl")))
    config = dict(spec, ppo={k: getattr(args, k) for k in algo_keys}, ideal=args.ideal,
                  warm_start=args.warm_start,
        batch_size=batch, log_std_init=log_std, label=label_of(spec),
        versions={"python": platform.python_version(), "torch": torch.__version__,
                  "stable_baselines3": sb3.__version__, "numpy": np.__version__})
    for folder in (out, os.path.join(out, "eval")):
        os.makedirs(folder, exist_ok=True)
        with open(os.path.join(folder, "config.json"), "w") as f:
            json.dump(config, f, indent=2)
    t0 = time.perf_counter()
    model.learn(args.timesteps, callback=CallbackList(callbacks), progress_bar=args.progress,
                tb_log_name=args.algo)
    wall = time.perf_counter() - t0
    model.save(os.path.join(out, "model.zip"))
    if args.vecnormalize:
        venv.save(os.path.join(out, "vecnormalize.pkl"))
    venv.close()
    summary = {"out": out, "label": config["label"], "timesteps": int(model.num_timesteps),
               "wall_s": round(wall, 1), "steps_per_s": round(model.num_timesteps / wall, 1),
               "eval_seed": eval_seed, "reference": reference}
    if args.curve:
        from .curves import learning_curve

        summary["curve"] = learning_curve(out, spec, ideal=args.ideal, n_robots=n_entries // args.n_envs,
                                          progress=args.progress)
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    return summary


def main(argv=None, prog="ppo_residual.py", defaults=None) -> int:
    """Entry point of ``train/ppo_residual.py`` and ``nsb-gym train``."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    args = parse_args(argv, prog, defaults)
    print(json.dumps(train(args), indent=2))
    return 0
