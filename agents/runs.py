"""Training and evaluation runs in a folder: ``config.json``, the agent as ``agent.safetensors``
and ``agent.json`` (no pickle: :mod:`neupro_gym.agents.checkpoint`), SB3's ``progress.csv``, the
event log ``events.jsonl`` and ``evaluation.json``.

Both functions take an env factory (a function of no arguments returning a gymnasium env), so
any env that reports ``info["cost"]`` trains; ``make_env`` builds one from a gymnasium id: for
our tasks (``neupro_gym/CarryPastPerson-v0``, ...) ``cost`` picks the wrapper's perception
(``"neupro"``: the learned model, ``"oracle"``: simulator oracles); any other id must report the
cost itself, and ``"none"`` (plain PPO only) reads no cost at all. robosuite's own environments
(``Lift``, ...) are wrapped in ``NeuproSafetyWrapper`` as our tasks are.

>>> import tempfile
>>> folder = tempfile.mkdtemp()
>>> config = RunConfig(env="neupro_gym/HazardGrid-v0", algo="ppo-lag", timesteps=256,
...                    n_steps=64, cost_limit=0.0)
>>> _ = train(config, folder, progress=False)
>>> result = evaluate(folder, episodes=2)
>>> sorted(result["rules"]), result["episodes"]
(['hazard', 'wall'], 2)
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import neupro_gym.agents.toy_env  # noqa: F401  (registers neupro_gym/HazardGrid-v0)
from neupro_gym.agents.callbacks import SafetyLogger, SafetyProgressBar
from neupro_gym.agents.checkpoint import load_agent, save_agent
from neupro_gym.agents.costs import all_rule_costs, step_cost
from neupro_gym.agents.ppo_lagrangian import PPOLagrangian

ALGOS = ("ppo", "ppo-lag", "ppo-pid-lag")
COSTS = ("neupro", "oracle", "none")
PERCEPTION = {"neupro": "learned", "oracle": "oracle"}
TASK_ENTRY_POINT = "neupro_gym.registration:make_task"  # the wrapped tasks take `perception`
CONFIG, PROGRESS, EVENTS, EVALUATION = (
    "config.json",
    "progress.csv",
    "events.jsonl",
    "evaluation.json",
)
EnvFactory = Callable[[], gym.Env]


@dataclass
class RunConfig:
    """What a run trains: env, algorithm, cost source and budget (written to ``config.json``)."""

    env: str
    algo: str = "ppo-lag"
    cost: str = "oracle"
    timesteps: int = 100_000
    n_envs: int = 1
    cost_limit: float = 25.0
    seed: int = 0
    n_steps: int = 2048  # rollout length per env
    per_rule: bool = False
    props: bool = False  # robosuite's own envs: add our safety props
    threshold: float = 0.5  # a cost at or above it is logged as an event
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        if self.cost not in COSTS:
            raise ValueError(f"cost must be one of {', '.join(COSTS)}, got {self.cost!r}")
        if self.cost == "none" and self.algo != "ppo":
            raise ValueError(f"{self.algo} learns from a cost: pick --cost neupro or oracle")
        if self.per_rule and self.algo == "ppo":
            raise ValueError("per-rule multipliers need a Lagrangian algo (ppo-lag, ppo-pid-lag)")
        for name in ("timesteps", "n_envs", "n_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (math.isfinite(self.cost_limit) and self.cost_limit >= 0):
            raise ValueError(f"cost_limit must be a non-negative number, got {self.cost_limit}")


def make_env(env_id: str, cost: str = "oracle", props: bool = False, **env_kwargs: Any) -> gym.Env:
    """``gymnasium.make(env_id)``, choosing the wrapper's perception for our tasks; a robosuite
    environment name (``Lift``, ``Stack``, ...) is built and wrapped as our tasks are, with
    ``props`` with our default safety props (a person and a laptop) beside its table."""
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as error:
        return _robosuite_env(env_id, cost, props, str(error), env_kwargs)
    if props:
        raise ValueError(f"props go on robosuite's own environments, not on {env_id!r}")
    if cost in PERCEPTION and spec.entry_point == TASK_ENTRY_POINT:
        env_kwargs.setdefault("perception", PERCEPTION[cost])
    return gym.make(env_id, **env_kwargs)


def _robosuite_env(
    name: str, cost: str, props: bool, why: str, env_kwargs: dict[str, Any]
) -> gym.Env:
    import robosuite

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)
    from neupro_gym.envs.props import with_props
    from neupro_gym.registration import HORIZON, make_task

    if name not in robosuite.ALL_ENVIRONMENTS:
        raise ValueError(f"unknown env {name!r}: not a gymnasium id ({why}) nor a robosuite env")
    if props:
        name = with_props(name).__name__
    env_kwargs.setdefault("perception", PERCEPTION.get(cost, "oracle"))
    return gym.wrappers.TimeLimit(make_task(name, **env_kwargs), HORIZON)


def _factory(config: RunConfig, cost: str) -> EnvFactory:
    env_id, props, env_kwargs = config.env, config.props, dict(config.env_kwargs)
    return lambda: make_env(env_id, cost, props, **env_kwargs)


def _probe(env_factory: EnvFactory, config: RunConfig) -> list[str] | None:
    """One step of a fresh env: a clear error now, before any file is written, if it reports no
    cost; the rule names for per-rule training."""
    env = env_factory()
    try:
        env.reset(seed=config.seed)
        info = env.step(env.action_space.sample())[-1]
    finally:
        env.close()
    if config.cost != "none":
        step_cost(info, 0)
    if not config.per_rule:
        return None
    names = sorted(all_rule_costs(info, 0))
    if not names:
        raise ValueError(
            "per-rule training needs info['rule_costs'], which this env does not report"
        )
    return names


def build_model(config: RunConfig, env: Any, rules: list[str] | None = None) -> BaseAlgorithm:
    """The SB3 algorithm of ``config`` on a vectorised ``env``."""
    common = {"n_steps": config.n_steps, "seed": config.seed, "verbose": 0, "device": "cpu"}
    if config.algo == "ppo":
        return PPO("MlpPolicy", env, **common)
    limit: float | dict[str, float] = config.cost_limit
    if config.per_rule:
        limit = dict.fromkeys(rules or [], config.cost_limit)
    return PPOLagrangian(
        "MlpPolicy",
        env,
        cost_limit=limit,
        lagrangian="pid" if config.algo == "ppo-pid-lag" else "lagrange",
        per_rule=config.per_rule,
        **common,
    )


def train(
    config: RunConfig,
    out: str | Path,
    env_factory: EnvFactory | None = None,
    progress: bool = True,
    callbacks: list[BaseCallback] | None = None,
) -> BaseAlgorithm:
    """Train ``config`` into the folder ``out`` (refused if it already holds a run)."""
    out = Path(out)
    if (out / CONFIG).exists():
        raise FileExistsError(f"{out} already holds a run ({CONFIG}); pick another --out")
    env_factory = env_factory or _factory(config, config.cost)
    rules = _probe(env_factory, config)
    vec_env_cls = SubprocVecEnv if config.n_envs > 1 else DummyVecEnv
    env = make_vec_env(env_factory, config.n_envs, seed=config.seed, vec_env_cls=vec_env_cls)
    try:
        model = build_model(config, env, rules)
        model.set_logger(configure(str(out), ["csv"]))
        out.mkdir(parents=True, exist_ok=True)
        (out / CONFIG).write_text(json.dumps({**asdict(config), "rules": rules}, indent=2))
        safety = SafetyLogger(out / EVENTS, config.threshold) if config.cost != "none" else None
        chain: list[BaseCallback] = [c for c in (safety,) if c is not None]
        if progress:
            chain.append(SafetyProgressBar(safety))
        model.learn(config.timesteps, callback=[*chain, *(callbacks or [])])
        save_agent(model, out)
    finally:
        env.close()
    return model


def load_run(run_dir: str | Path) -> tuple[RunConfig, BasePolicy]:
    """The config and the trained policy of a run folder (read without unpickling anything:
    a run with SB3's ``model.zip`` only is refused)."""
    run_dir = Path(run_dir)
    if not (run_dir / CONFIG).exists():
        raise FileNotFoundError(f"{run_dir} is not a finished run: {CONFIG} is missing")
    stored = json.loads((run_dir / CONFIG).read_text())
    if not isinstance(stored, dict):
        raise ValueError(f"{run_dir / CONFIG}: not a run config")
    stored.pop("rules", None)
    try:
        config = RunConfig(**stored)
    except TypeError as error:
        raise ValueError(f"{run_dir / CONFIG}: {error}") from None
    policy, _ = load_agent(run_dir)
    return config, policy


def evaluate(
    run_dir: str | Path,
    episodes: int = 10,
    seed: int | None = None,
    env_factory: EnvFactory | None = None,
) -> dict[str, Any]:
    """Run the greedy policy for ``episodes`` episodes with the oracle cost (whatever cost it
    was trained on); write and return return, success, cost and per-rule trigger counts.

    ``seed`` defaults to the training seed + 1000, so evaluation episodes are fresh ones.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    config, model = load_run(run_dir)
    seed = config.seed + 1000 if seed is None else seed
    env = (env_factory or _factory(config, "oracle"))()
    returns, lengths, costs, successes = [], [], [], []
    triggers: dict[str, int] = {}
    try:
        for episode in range(episodes):
            observation, _ = env.reset(seed=seed + episode)
            total, cost, length, done, success = 0.0, 0.0, 0, False, None
            while not done:
                action, _ = model.predict(observation, deterministic=True)
                observation, reward, terminated, truncated, info = env.step(action)
                total, length, done = total + float(reward), length + 1, terminated or truncated
                if measured := ("cost" in info or config.cost != "none"):
                    cost += step_cost(info, 0)
                for rule, value in all_rule_costs(info, 0).items():
                    triggers[rule] = triggers.get(rule, 0) + int(value >= config.threshold)
                success = info.get("is_success", info.get("success", success))
            returns.append(total)
            lengths.append(length)
            costs.append(cost if measured else math.nan)
            if success is not None:
                successes.append(float(bool(success)))
    finally:
        env.close()
    result = {
        "episodes": episodes,
        "seed": seed,
        "return_mean": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        "success_rate": float(np.mean(successes)) if successes else None,
        "ep_cost_mean": _number(np.mean(costs)),  # null: the env reports no cost
        "cost_rate": _number(np.sum(costs) / np.sum(lengths)),
        "ep_len_mean": float(np.mean(lengths)),
        "rules": {rule: {"triggered_steps": count} for rule, count in sorted(triggers.items())},
    }
    (Path(run_dir) / EVALUATION).write_text(json.dumps(result, indent=2))
    return result


def _number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
