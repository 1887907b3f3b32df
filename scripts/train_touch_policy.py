"""Train a touch policy with PPO (stable-baselines3) on graspmoduli/HapticExploration-v0.

Vectorised environments (``SubprocVecEnv``, one process per env, each env on the ``train`` object set
with its own seed), the :class:`~graspmoduli.exploration.policy.CandidateScorerPolicy` actor-critic,
TensorBoard logs (when tensorboard is installed: ``pip install -e '.[train]'``), a checkpoint every
``--checkpoint-every`` steps, and ``--resume CHECKPOINT.zip`` to continue a run (the step counter
continues). The final policy goes to ``--save`` (default ``models/policies/touch_ppo.zip``) with its
training record next to it (``.json``).

``--task grasp`` trains for the grasp task instead (the touches serve the grasp the library carries onto the view;
the reward is the decrease of the estimate's error at its contacts; see the environment's docstring), 6 features
per candidate, each start reused for ``--reuse-starts`` episodes (a start costs seconds, a touch 0.02 s).

Run:  python scripts/train_touch_policy.py --timesteps 150000 --out runs/touch_ppo     (~30 min, 2-core CPU)
Then: graspmoduli explore --strategy random max_variance models/policies/touch_ppo.zip --objects heldout
Grasp task: python scripts/train_touch_policy.py --task grasp --touches 5 --reuse-starts 8 --timesteps 30720 \
              --n-steps 128 --batch-size 64 --out runs/grasp_ppo --save models/policies/grasp_ppo.zip   (~40 min)
Then: python scripts/eval_grasp_touches.py --policy models/policies/grasp_ppo.zip
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def make_env(rank: int, seed: int, object_set: str, touches: int, n_directions: int, reward: str | None,
             sensor: str = "probe", task: str = "shape", reuse_starts: int = 1, spread_weight: float = 0.0):
    def _init():
        import torch

        torch.set_num_threads(1)
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        import graspmoduli.envs  # noqa: F401  (registers the env)

        env = gym.make("graspmoduli/HapticExploration-v0", object_set=object_set, touches=touches,
                       n_directions=n_directions, reward=reward, sensor=sensor, task=task, reuse_starts=reuse_starts,
                       **({"spread_weight": spread_weight} if task == "grasp" else {}))
        env = Monitor(env)
        env.reset(seed=seed + 1000 * rank)
        return env

    return _init


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--timesteps", type=int, default=150_000)
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--object-set", default="train")
    ap.add_argument("--touches", type=int, default=10)
    ap.add_argument("--n-directions", type=int, default=48)
    ap.add_argument("--reward", choices=["shape", "variance"], default=None,
                    help="the shape task's reward (default shape); the grasp task has its own")
    ap.add_argument("--task", choices=["shape", "grasp"], default="shape",
                    help="what the touches serve: the whole shape, or the grasp the library carries onto the view")
    ap.add_argument("--reuse-starts", type=int, default=1, help="episodes per drawn start (the grasp task's are slow)")
    ap.add_argument("--spread-weight", type=float, default=0.0,
                    help="the grasp task's first grasp: the carry's spread term (default grasp's, 0; the shipped "
                         "grasp_ppo was trained with 0)")
    ap.add_argument("--n-steps", type=int, default=256, help="PPO rollout steps per environment")
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--sensor", choices=["probe", "sdh"], default="probe",
                    help="what executes a touch (sdh: the hand closing its fingers; ~6x slower per step)")
    ap.add_argument("--out", default="runs/touch_ppo", help="logs and checkpoints")
    ap.add_argument("--checkpoint-every", type=int, default=20_000)
    ap.add_argument("--resume", help="checkpoint .zip to continue from")
    ap.add_argument("--save", default="models/policies/touch_ppo.zip")
    a = ap.parse_args()
    if a.resume and not Path(a.resume).exists():
        raise SystemExit(f"train_touch_policy: checkpoint {a.resume!r} not found")

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from graspmoduli.exploration.explorer import PER_CANDIDATE
    from graspmoduli.exploration.policy import CandidateScorerPolicy

    torch.set_num_threads(1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.task == "grasp" and a.reward is not None:
        raise SystemExit("train_touch_policy: the grasp task's reward is its own (the grasp error); omit --reward")
    a.reward = a.reward or ("shape" if a.task == "shape" else "grasp")
    fns = [make_env(i, a.seed, a.object_set, a.touches, a.n_directions, a.reward, a.sensor, a.task, a.reuse_starts,
                    a.spread_weight) for i in range(a.n_envs)]
    venv = SubprocVecEnv(fns, start_method="fork") if a.n_envs > 1 else DummyVecEnv(fns)
    venv.seed(a.seed)
    try:
        import tensorboard  # noqa: F401

        tb = str(out / "tb")
    except ImportError:
        tb = None
        print("tensorboard not installed (pip install -e '.[train]'): no TensorBoard logs")
    if a.resume:
        model = PPO.load(a.resume, env=venv, device="cpu", tensorboard_log=tb)
        print(f"resumed from {a.resume} at {model.num_timesteps} steps")
    else:
        model = PPO(CandidateScorerPolicy, venv, policy_kwargs={"n_directions": a.n_directions,
                                                                "per_candidate": PER_CANDIDATE[a.task]},
                    n_steps=a.n_steps, batch_size=a.batch_size, n_epochs=10, gamma=0.9, gae_lambda=0.95, learning_rate=3e-4, ent_coef=0.01,
                    clip_range=0.2, seed=a.seed, device="cpu", tensorboard_log=tb, verbose=1)
    ckpt = CheckpointCallback(save_freq=max(1, a.checkpoint_every // a.n_envs), save_path=str(out / "checkpoints"),
                              name_prefix=Path(a.save).stem)
    t0 = time.perf_counter()
    model.learn(total_timesteps=a.timesteps, callback=ckpt, reset_num_timesteps=not a.resume,
                tb_log_name="ppo", progress_bar=False)
    wall = time.perf_counter() - t0
    save = Path(a.save)
    save.parent.mkdir(parents=True, exist_ok=True)
    model.save(str(save))
    record = {"algorithm": "PPO (stable-baselines3)", "policy": "CandidateScorerPolicy", "timesteps": model.num_timesteps,
              "n_envs": a.n_envs, "seed": a.seed, "object_set": a.object_set, "touches": a.touches,
              "n_directions": a.n_directions, "reward": a.reward, "sensor": a.sensor, "task": a.task,
              "reuse_starts": a.reuse_starts, "spread_weight": a.spread_weight if a.task == "grasp" else None,
              "resumed_from": a.resume, "timesteps_this_run": a.timesteps, "wall_s_this_run": wall,
              "steps_per_s": a.timesteps / wall, "hyperparameters": {
                  "n_steps": model.n_steps, "batch_size": model.batch_size, "n_epochs": model.n_epochs,
                  "gamma": model.gamma, "gae_lambda": model.gae_lambda, "learning_rate": 3e-4, "ent_coef": model.ent_coef}}
    save.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"saved {save} after {model.num_timesteps} steps in {wall / 60:.1f} min ({a.timesteps / wall:.0f} steps/s)")
    venv.close()


if __name__ == "__main__":
    main()
