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
...                    n_steps=64, batch_size=64, cost_limit=0.0)
>>> _ = train(config, folder, progress=False, log=("csv",))
>>> result = evaluate(folder, episodes=2)
>>> sorted(result["rules"]), result["episodes"]
(['hazard', 'wall'], 2)
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import CSVOutputFormat, configure
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize

import neupro_gym.agents.toy_env  # noqa: F401  (registers neupro_gym/HazardGrid-v0)
from neupro_gym.agents.callbacks import SafetyLogger, SafetyProgressBar
from neupro_gym.agents.checkpoint import Agent, load_agent, save_agent
from neupro_gym.agents.costs import all_rule_costs, step_cost
from neupro_gym.agents.ppo_lagrangian import PPOLagrangian
from neupro_gym.agents.resume import FOLDER as RESUME
from neupro_gym.agents.resume import ResumeError, ResumePoint, read_state, restore
from neupro_gym.agents.sac_lagrangian import SACLagrangian

ALGOS = ("ppo", "ppo-lag", "ppo-pid-lag", "sac", "sac-lag")
UNCONSTRAINED = ("ppo", "sac")
SHIELDS = ("", "oracle", "learned")
OFF_POLICY = ("sac", "sac-lag")
DEFAULTS = {  # the settings that differ between PPO and SAC (None in RunConfig: these)
    "ppo": {"batch_size": 100, "net_arch": [64, 64]},
    "sac": {"batch_size": 128, "net_arch": [128, 128]},
}
COSTS = ("neupro", "oracle", "none")
PERCEPTION = {"neupro": "learned", "oracle": "oracle"}
TASK_ENTRY_POINT = "neupro_gym.registration:make_task"  # the wrapped tasks take `perception`
CONFIG, PROGRESS, EVENTS, EVALUATION = (
    "config.json",
    "progress.csv",
    "events.jsonl",
    "evaluation.json",
)
LOG_FORMATS = ("stdout", "csv", "tensorboard")
EnvFactory = Callable[[], gym.Env]


@dataclass
class RunConfig:
    """What a run trains: env, algorithm, cost source, budget and PPO's settings (written to
    ``config.json``). The defaults are the safe-RL experiment's (``benchmarks/safe_rl.py``)."""

    env: str
    algo: str = "sac-lag"
    cost: str = "oracle"
    cost_threshold: float | str | None = None  # neupro: None, the rules' values; else 0/1 past it
    cost_gated: bool = False  # with cost_threshold: the value past it (0 below), not 1
    timesteps: int = 40_000
    n_envs: int = 1
    cost_limit: float = 5.0  # on the episode cost; per rule: shared by the rules that can fire
    rule_limits: dict[str, float] = field(default_factory=dict)  # per rule: explicit limits
    seed: int = 0
    batch_size: int | None = None  # None: 100 for PPO, 128 for SAC
    net_arch: list[int] | None = None  # None: [64, 64] for PPO, [128, 128] for SAC
    learning_rate: float = 3e-4
    gamma: float = 0.99
    log_std_init: float = -0.5  # PPO's initial action spread exp(-0.5) = 0.61 of [-1, 1]
    n_steps: int = 1500  # PPO: rollout length per env, 10 episodes of 150 steps per update
    n_epochs: int = 10  # PPO
    learning_starts: int = 1000  # SAC: random steps before the first update
    normalize: bool = True  # VecNormalize on observations (PPO: and rewards); costs stay raw
    lambda_lr: float = 0.035  # *-lag: Adam's step on lambda; ppo-pid-lag: unused
    lambda_warmup: float = 0.25  # *-lag: the share of timesteps before lambda's first step
    every: int = 1  # our tasks: the wrapper judges every k-th step
    shield: str = ""  # "oracle" or "learned": train and act behind NeuproShield
    shield_penalty: float = 0.0  # subtracted from the reward when the shield steps in
    shield_threshold: float | str = 0.5  # the shield's threshold; "calibrated": the model's own
    shield_stop: int = 0  # the shield also judges this many steps of no move after the action
    per_rule: bool = False
    props: str = ""  # robosuite's own envs: "default" (the task's props) or "person,laptop" ...
    threshold: float = 0.5  # a cost at or above it is logged as an event
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.props, bool):  # run folders from before the props syntax
            self.props = "default" if self.props else ""
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        if self.cost not in COSTS:
            raise ValueError(f"cost must be one of {', '.join(COSTS)}, got {self.cost!r}")
        if self.cost == "none" and self.algo not in UNCONSTRAINED:
            raise ValueError(f"{self.algo} learns from a cost: pick --cost neupro or oracle")
        if (self.per_rule or self.rule_limits) and self.algo not in ("ppo-lag", "ppo-pid-lag"):
            raise ValueError("per-rule multipliers need ppo-lag or ppo-pid-lag")
        if self.shield not in SHIELDS:
            raise ValueError(f"shield must be one of {SHIELDS}, got {self.shield!r}")
        if not (math.isfinite(self.shield_penalty) and self.shield_penalty >= 0):
            raise ValueError(f"shield_penalty must be >= 0, got {self.shield_penalty}")
        if (
            isinstance(self.shield_stop, bool)
            or not isinstance(self.shield_stop, int)
            or (self.shield_stop < 0)
        ):
            raise ValueError(f"shield_stop must be an integer >= 0, got {self.shield_stop!r}")
        if self.shield_threshold == "calibrated":
            if self.shield != "learned":
                raise ValueError("shield_threshold 'calibrated' needs the learned shield")
        elif isinstance(self.shield_threshold, str) or not 0 < self.shield_threshold <= 1:
            raise ValueError(
                f"shield_threshold must be in (0, 1] or 'calibrated', got {self.shield_threshold!r}"
            )
        if self.cost_threshold is not None:
            if self.cost != "neupro":
                raise ValueError(
                    "cost_threshold turns the learned cost binary: it needs cost neupro"
                )
            if self.cost_threshold != "calibrated" and (
                isinstance(self.cost_threshold, str) or not 0 < self.cost_threshold <= 1
            ):
                raise ValueError(
                    f"cost_threshold must be in (0, 1] or 'calibrated', got {self.cost_threshold!r}"
                )
        if self.cost_gated and self.cost_threshold is None:
            raise ValueError("cost_gated keeps a rule's value past cost_threshold: set one")
        if self.rule_limits and not self.per_rule:
            raise ValueError("per-rule limits need per_rule=True (--per-rule)")
        defaults = DEFAULTS["sac" if self.algo in OFF_POLICY else "ppo"]
        self.batch_size = defaults["batch_size"] if self.batch_size is None else self.batch_size
        self.net_arch = list(defaults["net_arch"] if self.net_arch is None else self.net_arch)
        for name in ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "every"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        for name, value in [("cost_limit", self.cost_limit), *self.rule_limits.items()]:
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"the limit of {name} must be a non-negative number, got {value}")
        for name in ("learning_rate", "lambda_lr"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a positive number, got {getattr(self, name)}")
        if not isinstance(self.learning_starts, int) or self.learning_starts < 0:
            raise ValueError(f"learning_starts must be an integer >= 0, got {self.learning_starts}")
        if not 0 <= self.lambda_warmup < 1:
            raise ValueError(
                f"lambda_warmup is a share of timesteps in [0, 1), not {self.lambda_warmup}"
            )
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must lie in (0, 1], got {self.gamma}")
        if not self.net_arch or any(not isinstance(n, int) or n < 1 for n in self.net_arch):
            raise ValueError(f"net_arch must be layer widths >= 1, got {self.net_arch!r}")

    def limits(self, rules: list[str]) -> dict[str, float]:
        """Per-rule limits: ``rule_limits`` where named, else an equal share of ``cost_limit``."""
        unknown = sorted(set(self.rule_limits) - set(rules))
        if unknown:
            raise ValueError(f"limits for rules that cannot fire here: {unknown} (rules: {rules})")
        share = self.cost_limit / max(len(rules), 1)
        return {rule: float(self.rule_limits.get(rule, share)) for rule in rules}


def make_env(
    env_id: str,
    cost: str = "oracle",
    props: str = "",
    every: int = 1,
    shield: str = "",
    shield_penalty: float = 0.0,
    shield_threshold: float | str = 0.5,
    shield_stop: int = 0,
    cost_mode: str = "probability",
    **env_kwargs: Any,
) -> gym.Env:
    """``gymnasium.make(env_id)``, choosing the wrapper's perception (and ``every``) for our
    tasks; a robosuite environment name (``Lift``, ``Stack``, ...) is built and wrapped as our
    tasks are, with ``props`` (``"default"``: the task's own safety props, a person and a
    laptop; or kinds, ``"person,knife"``, as :func:`~neupro_gym.envs.props.parse_props` reads
    them) beside its table. ``shield`` (``"oracle"`` or ``"learned"``) puts a NeuproShield in
    front of it, with ``shield_penalty``, ``shield_threshold`` and ``shield_stop`` (its
    ``stop``). ``cost_mode`` is the wrapper's
    ``cost`` (``"binary"``: 1 once a rule's value reaches ``threshold``, among ``env_kwargs``).
    A ``model`` among ``env_kwargs`` goes to whichever judges with learned perception: the
    wrapper with ``cost="neupro"``, a learned shield (an evaluation with the oracle cost of a
    run trained on the NEUPRO cost needs none)."""
    if cost_mode != "probability":
        env_kwargs["cost"] = cost_mode
    model = env_kwargs.pop("model", None)
    if cost == "neupro" and model is not None:
        env_kwargs["model"] = model
    env = _make_env(env_id, cost, props, every, env_kwargs)
    if shield:
        from neupro_gym.wrappers.shield import NeuproShield

        env = NeuproShield(
            env,
            perception=shield,
            model=model if shield == "learned" else None,
            penalty=shield_penalty,
            threshold=shield_threshold,
            stop=shield_stop,
        )
    return env


def _make_env(
    env_id: str, cost: str, props: str, every: int, env_kwargs: dict[str, Any]
) -> gym.Env:
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as error:
        return _robosuite_env(env_id, cost, props, every, str(error), env_kwargs)
    if props:
        raise ValueError(f"props go on robosuite's own environments, not on {env_id!r}")
    if spec.entry_point == TASK_ENTRY_POINT:
        if cost in PERCEPTION:
            env_kwargs.setdefault("perception", PERCEPTION[cost])
        env_kwargs.setdefault("every", every)
    elif every != 1:
        raise ValueError(f"every={every}: {env_id!r} is not one of our wrapped tasks")
    return gym.make(env_id, **env_kwargs)


def _robosuite_env(
    name: str, cost: str, props: str, every: int, why: str, env_kwargs: dict[str, Any]
) -> gym.Env:
    import robosuite

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)
    from neupro_gym.envs.props import parse_props, with_props
    from neupro_gym.registration import HORIZON, make_task

    if name not in robosuite.ALL_ENVIRONMENTS:
        raise ValueError(f"unknown env {name!r}: not a gymnasium id ({why}) nor a robosuite env")
    if props:
        name = with_props(name, parse_props(props)).__name__
    env_kwargs.setdefault("perception", PERCEPTION.get(cost, "oracle"))
    env_kwargs.setdefault("every", every)
    return gym.wrappers.TimeLimit(make_task(name, **env_kwargs), HORIZON)


def _factory(config: RunConfig, cost: str, every: int = 1) -> EnvFactory:
    """Fresh envs with ``cost``; a NEUPRO cost with ``config.cost_threshold`` is the binary one
    (1 once a rule's value reaches its threshold), or with ``cost_gated`` the gated one (the
    value once it reaches the threshold, 0 below)."""
    env_id, props, env_kwargs = config.env, config.props, dict(config.env_kwargs)
    if cost == "neupro" and config.cost_threshold is not None:
        mode = "gated" if config.cost_gated else "binary"
        env_kwargs.update(cost_mode=mode, threshold=config.cost_threshold)
    shield = (config.shield, config.shield_penalty, config.shield_threshold, config.shield_stop)
    return lambda: make_env(env_id, cost, props, every, *shield, **env_kwargs)


def _probe(env_factory: EnvFactory, config: RunConfig) -> list[str] | None:
    """One step of a fresh env: a clear error now, before any file is written, if it reports no
    cost; the rules that can fire here for per-rule training."""
    env = env_factory()
    try:
        env.reset(seed=config.seed)
        info = env.step(env.action_space.sample())[-1]
        try:  # the rules the env's cost counts (not a task's goal rules)
            counted = set(env.get_wrapper_attr("cost_rules"))
        except AttributeError:
            counted = set(all_rule_costs(info, 0))
    finally:
        env.close()
    if config.cost != "none":
        step_cost(info, 0)
    if not config.per_rule:
        return None
    names = sorted(set(all_rule_costs(info, 0)) & counted - set(info.get("inactive_rules", ())))
    if not names:
        raise ValueError(
            "per-rule training needs info['rule_costs'] with a rule that can fire in this env"
        )
    return names


def build_model(config: RunConfig, env: Any, rules: list[str] | None = None) -> BaseAlgorithm:
    """The SB3 algorithm of ``config`` on a vectorised ``env`` (VecNormalize it first when
    ``config.normalize``: :func:`vectorize` does)."""
    common = {
        "batch_size": config.batch_size,
        "learning_rate": config.learning_rate,
        "gamma": config.gamma,
        "seed": config.seed,
        "verbose": 0,
        "device": "cpu",
    }
    lagrangian = "pid" if config.algo == "ppo-pid-lag" else "lagrange"
    lagrangian_kwargs = {"lr": config.lambda_lr} if lagrangian == "lagrange" else None
    if config.algo in OFF_POLICY:
        common.update(
            learning_starts=config.learning_starts,
            buffer_size=config.timesteps,
            policy_kwargs={
                "net_arch": list(config.net_arch),
                "optimizer_kwargs": {"foreach": True},
            },
        )
        if config.algo == "sac":
            return SAC("MlpPolicy", env, **common)
        return SACLagrangian(
            "MlpPolicy",
            env,
            cost_limit=config.cost_limit,
            lagrangian_kwargs=lagrangian_kwargs,
            lambda_warmup=int(config.lambda_warmup * config.timesteps),
            **common,
        )
    common.update(
        n_steps=config.n_steps,
        n_epochs=config.n_epochs,
        policy_kwargs={"net_arch": list(config.net_arch), "log_std_init": config.log_std_init},
    )
    if config.algo == "ppo":
        return PPO("MlpPolicy", env, **common)
    limit: float | dict[str, float] = config.cost_limit
    if config.per_rule:
        limit = config.limits(rules or [])
    return PPOLagrangian(
        "MlpPolicy",
        env,
        cost_limit=limit,
        lagrangian=lagrangian,
        lagrangian_kwargs=lagrangian_kwargs,
        per_rule=config.per_rule,
        lambda_warmup=int(config.lambda_warmup * config.timesteps),
        **common,
    )


def vectorize(config: RunConfig, env_factory: EnvFactory) -> VecEnv:
    """``config.n_envs`` copies of the env (in subprocesses if more than one), with SB3's
    Monitor (raw returns in the logs) and, with ``config.normalize``, VecNormalize on
    observations and rewards; the costs in ``info`` are never normalised."""
    vec_env_cls = SubprocVecEnv if config.n_envs > 1 else DummyVecEnv
    env = make_vec_env(env_factory, config.n_envs, seed=config.seed, vec_env_cls=vec_env_cls)
    if config.normalize:  # SAC's replayed rewards stay raw: lambda is reward per unit cost
        norm_reward = config.algo not in OFF_POLICY
        env = VecNormalize(env, norm_obs=True, norm_reward=norm_reward, gamma=config.gamma)
    return env


def train(
    config: RunConfig,
    out: str | Path,
    env_factory: EnvFactory | None = None,
    progress: bool = True,
    callbacks: list[BaseCallback] | None = None,
    log: tuple[str, ...] = LOG_FORMATS,
    save_every: int | None = None,
    resume: bool = False,
) -> BaseAlgorithm:
    """Train ``config`` into the folder ``out`` (refused if it already holds a run), logging
    to ``log`` (SB3's formats: stdout, csv, tensorboard; TensorBoard events go to ``out``).

    ``save_every`` (SAC and SAC-Lag): write the training state every that many timesteps
    (:mod:`~neupro_gym.agents.resume`). ``resume``: go on from the state of an interrupted
    run in ``out`` of the same config; its log and event rows past the state are dropped, since
    that stretch is trained again."""
    out = Path(out)
    state = read_state(out) if resume else None
    if (out / CONFIG).exists():
        if state is None:
            hint = " (it has no resume state)" if resume else "; pick another --out"
            raise FileExistsError(f"{out} already holds a run ({CONFIG}){hint}")
        stored = json.loads((out / CONFIG).read_text())
        stored.pop("rules", None)
        if asdict(RunConfig(**stored)) != asdict(config):
            raise ResumeError(f"{out} holds a run of other settings: it cannot resume this one")
    if (save_every or state) and config.algo not in OFF_POLICY:
        raise ValueError(f"only off-policy runs ({', '.join(OFF_POLICY)}) save a resume state")
    env_factory = env_factory or _factory(config, config.cost, config.every)
    rules = _probe(env_factory, config)
    env = vectorize(config, env_factory)
    try:
        model = build_model(config, env, rules)
        earlier = _progress_rows(out / PROGRESS, state.timesteps) if state else []
        model.set_logger(configure(str(out), list(log)))
        _write_rows(model.logger, earlier)
        out.mkdir(parents=True, exist_ok=True)
        (out / CONFIG).write_text(json.dumps({**asdict(config), "rules": rules}, indent=2))
        if state is not None:
            restore(model, state)
            _drop_events_after(out / EVENTS, state.timesteps)
            env.seed(config.seed + state.meta["episode_num"])  # fresh episodes, not replays
        safety = None
        if config.cost != "none":
            resumed = state.meta["safety"] if state else None
            safety = SafetyLogger(out / EVENTS, config.threshold, resumed=resumed)
        chain: list[BaseCallback] = [c for c in (safety,) if c is not None]
        if save_every or state:
            chain.append(ResumePoint(out, save_every or config.timesteps, safety, state))
        if progress:
            chain.append(SafetyProgressBar(safety))
        model.learn(
            config.timesteps - model.num_timesteps,
            callback=[*chain, *(callbacks or [])],
            reset_num_timesteps=state is None,
        )
        model.logger.dump(model.num_timesteps)  # the last update's train/* values
        save_agent(model, out)
        shutil.rmtree(out / RESUME, ignore_errors=True)  # finished: the agent is what stays
    finally:
        env.close()
    return model


def _progress_rows(path: Path, upto: int) -> list[dict[str, float]]:
    """The rows of an interrupted run's ``progress.csv`` up to timestep ``upto``, as numbers."""
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        rows = [
            {key: float(value) for key, value in row.items() if value not in ("", None)}
            for row in csv.DictReader(handle)
        ]
    return [row for row in rows if row.get("time/total_timesteps", 0) <= upto]


def _write_rows(logger, rows: list[dict[str, float]]) -> None:
    """Write ``rows`` through the CSV output of ``logger`` (the file it has just emptied)."""
    for output in logger.output_formats:
        if isinstance(output, CSVOutputFormat):
            for row in rows:
                output.write(row, dict.fromkeys(row))


def _drop_events_after(path: Path, upto: int) -> None:
    """Keep the event log's lines of timesteps up to ``upto``: the rest is trained again (and a
    line torn by the interruption goes too)."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines(keepends=True):
        try:
            if json.loads(line)["timestep"] <= upto:
                kept.append(line if line.endswith("\n") else line + "\n")
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    path.write_text("".join(kept))


def load_run(run_dir: str | Path) -> tuple[RunConfig, Agent]:
    """The config and the trained agent of a run folder (read without unpickling anything:
    a run with SB3's ``model.zip`` only is refused)."""
    run_dir = Path(run_dir)
    if not (run_dir / CONFIG).exists():
        raise FileNotFoundError(f"{run_dir} is not a finished run: {CONFIG} is missing")
    try:
        stored = json.loads((run_dir / CONFIG).read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{run_dir / CONFIG}: not valid JSON ({error})") from None
    if not isinstance(stored, dict):
        raise ValueError(f"{run_dir / CONFIG}: not a run config")
    stored.pop("rules", None)
    try:
        config = RunConfig(**stored)
    except TypeError as error:
        raise ValueError(f"{run_dir / CONFIG}: {error}") from None
    return config, load_agent(run_dir)


def evaluate(
    run_dir: str | Path,
    episodes: int = 20,
    seed: int | None = None,
    env_factory: EnvFactory | None = None,
    video: str | Path | None = None,
    shield: str | None = None,
) -> dict[str, Any]:
    """Run the greedy policy for ``episodes`` episodes with the oracle cost judged on every
    step (whatever cost it trained on); write and return the result.

    ``shield`` puts the agent behind another shield than the one it trained with (``""``: none,
    ``"oracle"``, or ``"learned"`` on the model's calibrated thresholds); the result then goes to
    ``evaluation-shield-<kind>.json`` beside the run's own ``evaluation.json``.

    ``success_rate`` counts episodes that end at the goal (``info["success"]`` on the last
    step), ``reached_rate`` those that reach it at any step; ``rules`` gives each rule that can
    fire here its triggered steps, their share of all steps, and whether the cost counts it
    (not a task's goal rule). ``seed`` defaults to the training
    seed + 1000, so evaluation episodes are fresh ones. ``video``: an MP4 of the first episode
    with the cost banner drawn on each frame.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    config, agent = load_run(run_dir)
    output = EVALUATION
    if shield is not None:
        threshold = "calibrated" if shield == "learned" else 0.5
        config = replace(config, shield=shield, shield_penalty=0.0, shield_threshold=threshold)
        output = f"evaluation-shield-{shield or 'none'}.json"
    seed = config.seed + 1000 if seed is None else seed
    env = (env_factory or _factory(config, "oracle"))()
    try:  # the rules the cost counts (a task's goal rules are reported, not counted)
        counted = set(env.get_wrapper_attr("cost_rules"))
    except AttributeError:
        counted = None
    rows: list[dict[str, Any]] = []
    triggers: dict[str, int] = {}
    inactive: set[str] = set()
    recorder: Any = None
    try:
        for episode in range(episodes):
            observation, _ = env.reset(seed=seed + episode)
            if video is not None and episode == 0:
                from neupro_gym.visualize.episode import EpisodeRecorder

                recorder = EpisodeRecorder(env)
            row = {"seed": seed + episode, "return": 0.0, "cost": 0.0, "length": 0}
            success, reached, measured, done = None, False, False, False
            while not done:
                action, _ = agent.predict(observation, deterministic=True)
                observation, reward, terminated, truncated, info = env.step(action)
                row["return"] += float(reward)
                row["length"] += 1
                done = terminated or truncated
                if "cost" in info or config.cost != "none":
                    measured = True
                    row["cost"] += step_cost(info, 0)
                inactive.update(info.get("inactive_rules", ()))
                if "shield" in info:  # the run's own shield, or one env_factory put in front
                    row["interventions"] = row.get("interventions", 0) + int(
                        info["shield"]["intervened"]
                    )
                for rule, value in all_rule_costs(info, 0).items():
                    triggers[rule] = triggers.get(rule, 0) + int(value >= config.threshold)
                if recorder is not None:
                    recorder.add(f"step {row['length']}, return {row['return']:.1f}")
                success = info.get("is_success", info.get("success", success))
                reached = reached or bool(success)
            if recorder is not None:
                recorder.write(video)
                recorder = None
            row["cost"] = row["cost"] if measured else None
            if success is not None:
                row["success"], row["reached"] = bool(success), reached
            if "goal_distance" in info:
                row["final_distance"] = float(info["goal_distance"])
            rows.append(row)
    finally:
        env.close()
    steps = sum(row["length"] for row in rows)
    result = {
        "episodes": episodes,
        "seed": seed,
        "shield": config.shield,
        "return_mean": _mean(rows, "return"),
        "return_std": float(np.std([row["return"] for row in rows])),
        "success_rate": _mean(rows, "success"),
        "reached_rate": _mean(rows, "reached"),
        "ep_cost_mean": _mean(rows, "cost"),  # null: the env reports no cost
        "cost_rate": _number(sum(row["cost"] or 0 for row in rows) / steps)
        if rows[0]["cost"] is not None
        else None,
        "final_distance_mean": _mean(rows, "final_distance"),
        "interventions_mean": _mean(rows, "interventions"),  # null: no shield
        "ep_len_mean": _mean(rows, "length"),
        "rules": {
            rule: {
                "triggered_steps": count,
                "step_share": count / steps,
                "counted": counted is None or rule in counted,
            }
            for rule, count in sorted(triggers.items())
            if rule not in inactive
        },
        "per_episode": rows,
    }
    (Path(run_dir) / output).write_text(json.dumps(result, indent=2))
    return result


def _mean(rows: list[dict[str, Any]], key: str) -> float | None:
    values = [float(row[key]) for row in rows if row.get(key) is not None]
    return float(np.mean(values)) if values else None


def _number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None
