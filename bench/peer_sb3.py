"""Well-known peers beside ours: Stable-Baselines3's SAC or PPO on a dm_control task, through a
small Gymnasium wrapper of our own, with the evaluator CSV our runs write (env_steps,
return_mean, return_std, time), so that `bench/learning.py`'s reading of curves applies to both.
PPO also runs bang-bang: SB3's PPO takes a MultiBinary action space (a Bernoulli per action
dimension), which a second wrapper maps to each dimension's bounds, {0, 1} -> {min, max}.

It runs in a scratch venv, never in the project's (SB3 needs PyTorch; the project does not):

  python3.11 -m venv ~/peer-venv
  ~/peer-venv/bin/pip install torch==2.13.0 stable-baselines3 gymnasium \\
      dm_control==1.0.50 mujoco==3.17.0          # the project's dm_control and MuJoCo
  ~/peer-venv/bin/python bench/peer_sb3.py --algo sac --task cartpole:swingup --seed 0 \\
      --num_env_steps 100000 --out bench/out/peer-sac/cartpole_swingup-s0
  ~/peer-venv/bin/python bench/peer_sb3.py --algo ppo --head bang_bang --seed 0 \\
      --num_env_steps 1000000 --out bench/out/peer-ppo/cartpole_swingup-bang_bang-s0

SAC: SB3's defaults (lr 3e-4, batch 256, [256, 256] networks, τ 0.005, γ 0.99, one gradient
step per env step, learned temperature with target entropy -D), with learning_starts 1000 (our
replay.min_replay_size). PPO: SB3's defaults (2048 steps per rollout, 10 epochs of batch 64,
lr 3e-4, clip 0.2, GAE λ 0.95, γ 0.99, [64, 64] networks, a state-independent log-std for the
Gaussian). Evaluation: every --eval_every env steps, --eval_episodes episodes of the
deterministic policy (the Gaussian's mean, tanh-squashed for SAC, clipped for PPO; each
Bernoulli's mode) on an environment with another seed.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import time

import numpy as np


def make_env(task: str, seed: int):
  import gymnasium as gym
  from dm_control import suite

  domain, name = task.split(":")

  class DMControl(gym.Env):
    """A dm_control task as a Gymnasium env: flat float32 observations, its action bounds,
    `truncated` at the task's time limit (its last step's discount is 1, so it bootstraps)."""

    def __init__(self):
      self._env = suite.load(domain, name, task_kwargs={"random": seed})
      spec = self._env.action_spec()
      size = sum(int(np.prod(v.shape)) for v in self._env.observation_spec().values())
      self.action_space = gym.spaces.Box(spec.minimum.astype(np.float32),
                                         spec.maximum.astype(np.float32), dtype=np.float32)
      self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), np.float32)

    @staticmethod
    def _flat(observation):
      return np.concatenate([np.asarray(v, np.float32).reshape(-1)
                             for v in observation.values()])

    def reset(self, *, seed=None, options=None):
      return self._flat(self._env.reset().observation), {}

    def step(self, action):
      timestep = self._env.step(action)
      terminated = timestep.last() and timestep.discount == 0.0
      truncated = timestep.last() and not terminated
      return (self._flat(timestep.observation), float(timestep.reward or 0.0), terminated,
              truncated, {})

  return DMControl()


def bang_bang(env):
  """`env` with a MultiBinary action space: 0 and 1 in dimension i are its minimum and
  maximum (a Bernoulli policy per dimension, the paper's bang-bang)."""
  import gymnasium as gym

  class BangBang(gym.ActionWrapper):
    def __init__(self, inner):
      super().__init__(inner)
      self._low, self._high = inner.action_space.low, inner.action_space.high
      self.action_space = gym.spaces.MultiBinary(inner.action_space.shape[0])

    def action(self, action):
      return np.where(np.asarray(action) > 0, self._high, self._low).astype(np.float32)

  return BangBang(env)


def evaluate(model, env, episodes: int):
  returns = []
  for _ in range(episodes):
    observation, _ = env.reset()
    total, done = 0.0, False
    while not done:
      action, _ = model.predict(observation, deterministic=True)
      observation, reward, terminated, truncated, _ = env.step(action)
      total += reward
      done = terminated or truncated
    returns.append(total)
  return float(np.mean(returns)), float(np.std(returns))


def write_result(out: str, head: str):
  """`bench-result.json` (bench/learning.py's schema) from the run's evaluator CSV and
  run.json, so that `bench/learning.py --report` reads the peer's run beside ours."""
  with open(os.path.join(out, "run.json")) as f:
    run = json.load(f)
  with open(os.path.join(out, "logs", "evaluator.csv"), newline="") as f:
    rows = list(csv.DictReader(f))
  # (Runs from before start_time was recorded: run.json is written when training ends.)
  start = run.get("start_time", os.path.getmtime(os.path.join(out, "run.json"))
                  - run["wall_seconds"])
  evaluations = [{"env_steps": int(r["env_steps"]), "seconds": float(r["time"]) - start,
                  "return": float(r["return_mean"])} for r in rows]
  wall, steps = run["wall_seconds"], run["num_env_steps"]
  # SAC: one gradient step per env step after the start; PPO: epochs x minibatches per rollout.
  sgd_steps = run.get("sgd_steps", steps - run["learning_starts"])
  with open(os.path.join(out, "bench-result.json"), "w") as f:
    json.dump({"head": head, "seed": run["seed"], "wall_seconds": wall, "env_steps": steps,
               "learner_steps": sgd_steps, "sgd_steps_per_second": sgd_steps / wall,
               "env_steps_per_second": steps / wall, "evaluations": evaluations}, f)


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                   formatter_class=argparse.ArgumentDefaultsHelpFormatter)
  parser.add_argument("--algo", choices=("sac", "ppo"), default="sac", help="the SB3 algorithm")
  parser.add_argument("--task", default="cartpole:swingup", help="domain:task")
  parser.add_argument("--seed", type=int, default=0, help="the run's seed")
  parser.add_argument("--num_env_steps", type=int, default=100_000, help="the run's budget")
  parser.add_argument("--eval_every", type=int, default=10_000,
                      help="env steps between evaluations")
  parser.add_argument("--eval_episodes", type=int, default=5,
                      help="greedy episodes per evaluation")
  parser.add_argument("--out", required=True, help="the run directory")
  parser.add_argument("--threads", type=int, default=1,
                      help="torch threads (2 beside our JAX runs took 6 env steps/s here)")
  parser.add_argument("--head", choices=("gaussian", "bang_bang"), default="gaussian",
                      help="the policy (bang_bang: PPO only, a MultiBinary action space)")
  parser.add_argument("--result_only", action="store_true",
                      help="train nothing: write bench-result.json of the run in --out")
  args = parser.parse_args(argv)
  name = f"sb3_{args.algo}_{args.head}"  # what bench/learning.py --report calls this run
  if args.head == "bang_bang" and args.algo != "ppo":
    parser.error("--head bang_bang needs --algo ppo (SB3's SAC takes Box actions only)")
  if args.result_only:
    write_result(args.out, name)
    return

  import stable_baselines3
  import torch
  from stable_baselines3 import PPO, SAC
  from stable_baselines3.common.callbacks import BaseCallback

  torch.set_num_threads(args.threads)
  os.makedirs(os.path.join(args.out, "logs"), exist_ok=True)
  path = os.path.join(args.out, "logs", "evaluator.csv")
  env, eval_env = make_env(args.task, args.seed), make_env(args.task, args.seed + 1_000_003)
  if args.head == "bang_bang":
    env, eval_env = bang_bang(env), bang_bang(eval_env)
  if args.algo == "sac":
    model = SAC("MlpPolicy", env, seed=args.seed, learning_starts=1000, verbose=0)
  else:
    model = PPO("MlpPolicy", env, seed=args.seed, verbose=0)
  start = time.time()
  rows = []

  class Evaluate(BaseCallback):
    def _on_step(self):
      if self.num_timesteps % args.eval_every == 0:
        mean, std = evaluate(self.model, eval_env, args.eval_episodes)
        rows.append({"env_steps": self.num_timesteps, "return_mean": mean, "return_std": std,
                     "time": time.time()})
        with open(path + ".tmp", "w", newline="") as f:
          writer = csv.DictWriter(f, list(rows[0]))
          writer.writeheader()
          writer.writerows(rows)
        os.replace(path + ".tmp", path)
        print(f"{self.num_timesteps} env steps: return {mean:.1f} ± {std:.1f}, "
              f"{time.time() - start:.0f} s", flush=True)
      return True

  model.learn(total_timesteps=args.num_env_steps, callback=Evaluate())
  with open(os.path.join(args.out, "run.json"), "w") as f:
    json.dump({"peer": f"stable-baselines3 {args.algo.upper()}", "head": args.head,
               "stable_baselines3": stable_baselines3.__version__,
               "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
               "task": args.task, "seed": args.seed, "num_env_steps": args.num_env_steps,
               "learning_starts": 1000 if args.algo == "sac" else 0, "start_time": start,
               "sgd_steps": (args.num_env_steps - 1000 if args.algo == "sac" else
                             model.n_epochs * model.num_timesteps // model.batch_size),
               "wall_seconds": time.time() - start}, f, indent=1)
  write_result(args.out, name)


if __name__ == "__main__":
  main()
