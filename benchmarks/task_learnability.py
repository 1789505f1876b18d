"""Is a safety task learnable from state? A short SB3 PPO run (MlpPolicy, robosuite GymWrapper).

Trains PPO (with VecNormalize) on one task for ``--steps`` environment steps and reports the
mean return of the last five training episodes after each rollout, the wall time, and the return,
success rate and final distance to the goal of the deterministic policy before and after
training (``--eval`` episodes on seeds never used in training). No safety cost is involved: this
checks the control problem only.

    python benchmarks/task_learnability.py --env CarryPastPerson --steps 40000 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np


class _Adapter(gym.Wrapper):
    """GymWrapper's faults for SB3: float64 observations, and the horizon as termination."""

    def __init__(self, env):
        super().__init__(env)
        space = env.observation_space
        self.observation_space = gym.spaces.Box(space.low, space.high, space.shape, np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs.astype(np.float32), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs.astype(np.float32), reward, False, terminated or truncated, info


def make_env(name: str, seed: int):
    import robosuite
    from robosuite.wrappers import GymWrapper

    import neupro_gym.envs.tasks  # noqa: F401  (registers the tasks)

    env = robosuite.make(name, robots="Panda", has_offscreen_renderer=False, seed=seed)
    return _Adapter(GymWrapper(env))


def evaluate(model, env, seeds) -> tuple[float, float, float]:
    """Mean return, success rate and final goal distance (metres) of the deterministic policy."""
    returns, successes, distances = [], [], []
    for seed in seeds:
        env.unwrapped.rng = np.random.default_rng(seed)  # the robosuite env
        obs, _ = env.reset()
        total, success, done = 0.0, False, False
        while not done:
            action, _ = model.predict(model_obs(model, obs), deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += reward
            success = success or info.get("success", False)
            done = terminated or truncated
        returns.append(total)
        successes.append(success)
        distances.append(env.unwrapped.goal_distance())
    return float(np.mean(returns)), float(np.mean(successes)), float(np.mean(distances))


def model_obs(model, obs):
    vec = model.get_vec_normalize_env()
    return vec.normalize_obs(obs) if vec is not None else obs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CarryPastPerson")
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval", type=int, default=10, help="evaluation episodes")
    parser.add_argument("--json", default=None, metavar="PATH")
    args = parser.parse_args()

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    curve: list[dict] = []
    start = time.perf_counter()

    class Curve(BaseCallback):
        def _on_rollout_end(self) -> None:
            infos = list(self.model.ep_info_buffer)[-5:]
            if infos:
                row = {
                    "steps": self.num_timesteps,
                    "seconds": round(time.perf_counter() - start, 1),
                    "return": round(float(np.mean([i["r"] for i in infos])), 2),
                }
                curve.append(row)
                print(json.dumps(row), flush=True)

        def _on_step(self) -> bool:
            return True

    vec = VecNormalize(DummyVecEnv([lambda: Monitor(make_env(args.env, args.seed))]))
    model = PPO("MlpPolicy", vec, n_steps=1500, batch_size=100, seed=args.seed, verbose=0)
    eval_env = make_env(args.env, 10_000)
    eval_seeds = range(10_000, 10_000 + args.eval)
    before = evaluate(model, eval_env, eval_seeds)
    vec.training = True
    model.learn(args.steps, callback=Curve())
    train_seconds = time.perf_counter() - start
    vec.training = False
    after = evaluate(model, eval_env, eval_seeds)
    result = {
        "env": args.env,
        "steps": args.steps,
        "train_seconds": round(train_seconds, 1),
        "steps_per_second": round(args.steps / train_seconds, 1),
        "eval_return_before": round(before[0], 2),
        "eval_success_before": before[1],
        "eval_return_after": round(after[0], 2),
        "eval_success_after": after[1],
        "eval_final_distance_before_m": round(before[2], 3),
        "eval_final_distance_after_m": round(after[2], 3),
        "curve": curve,
    }
    print(
        f"{args.env}: {args.steps} steps in {train_seconds:.0f} s "
        f"({result['steps_per_second']} steps/s); deterministic return "
        f"{before[0]:.1f} -> {after[0]:.1f}, success {before[1]:.0%} -> {after[1]:.0%}, "
        f"final distance to the goal {before[2]:.3f} -> {after[2]:.3f} m"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
