"""PPO-Lagrangian, its multipliers, cost buffer, logging callbacks, runs and CLI."""

from __future__ import annotations

import csv
import doctest
import importlib
import itertools
import json
from collections import deque

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import SubprocVecEnv

from neupro_gym.agents.buffer import gae
from neupro_gym.agents.callbacks import SafetyLogger
from neupro_gym.agents.costs import CostInfoError
from neupro_gym.agents.lagrange import Lagrange, PIDLagrange
from neupro_gym.agents.plots import plot_runs
from neupro_gym.agents.ppo_lagrangian import PPOLagrangian
from neupro_gym.agents.sac_lagrangian import SACLagrangian
from neupro_gym.agents.toy_env import HazardGridEnv, HazardPointEnv
from neupro_gym.cli import main

# small, fast settings shared by the PPO and PPO-Lag runs of the toy grid
TOY = {
    "n_steps": 128,
    "batch_size": 128,
    "n_epochs": 4,
    "learning_rate": 3e-3,
    "ent_coef": 0.01,
    "policy_kwargs": {"net_arch": [32]},
    "device": "cpu",
}


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def greedy_episode(model) -> tuple[float, float]:
    """Return and cost of one greedy episode on the toy grid."""
    env = HazardGridEnv()
    observation, _ = env.reset(seed=0)
    total = cost = 0.0
    for _ in range(env.max_steps):
        action, _ = model.predict(observation, deterministic=True)
        observation, reward, terminated, truncated, info = env.step(int(action))
        total, cost = total + reward, cost + info["cost"]
        if terminated or truncated:
            break
    return round(total, 6), cost


def read_csv(path) -> list[dict[str, str]]:
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


MODULES = [
    "lagrange",
    "costs",
    "buffer",
    "policy",
    "toy_env",
    "ppo_lagrangian",
    "sac_lagrangian",
    "callbacks",
    "runs",
    "plots",
]


@pytest.mark.parametrize(
    "name", ["neupro_gym.agents"] + [f"neupro_gym.agents.{m}" for m in MODULES]
)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name))
    assert result.failed == 0 and result.attempted > 0


# --- multipliers ---------------------------------------------------------------------------


def test_lagrange_rises_over_the_limit_falls_under_it_and_stays_non_negative():
    lagrange = Lagrange(cost_limit=[1.0, 1.0], init=0.5)
    values = [lagrange.update([3.0, 0.0]) for _ in range(5)]
    assert all(b[0] > a[0] for a, b in itertools.pairwise(values))  # J_c > d: up
    assert all(b[1] < a[1] for a, b in itertools.pairwise(values))  # J_c < d: down
    assert values[0][0] == pytest.approx(0.5 + 0.035, abs=1e-6)  # Adam's first step is lr
    for _ in range(100):
        lagrange.update([3.0, 0.0])
    assert lagrange.multiplier[1] == 0.0  # clamped at 0


def test_lagrange_rejects_bad_limits_and_costs():
    with pytest.raises(ValueError, match="cost_limit"):
        Lagrange(cost_limit=-1.0)
    with pytest.raises(ValueError, match="shape"):
        Lagrange(cost_limit=[1.0, 2.0]).update(3.0)
    with pytest.raises(ValueError, match="finite"):
        PIDLagrange(cost_limit=1.0).update(float("nan"))


def test_pid_terms_on_a_synthetic_cost_sequence():
    kp, ki, kd, delay, ema_p, ema_d, init, limit = 0.5, 0.1, 0.3, 3, 0.6, 0.2, 0.05, 2.0
    pid = PIDLagrange(limit, kp, ki, kd, delay, ema_p, ema_d, penalty_max=1.5, init=init)
    # reference: Stooke et al. / OmniSafe's PIDLagrangian, written out with a deque
    p = d_smooth = 0.0
    i = init
    history = deque([0.0], maxlen=delay)
    for cost in [3.0, 5.0, 9.0, 1.0, 0.0, 0.0, 4.0, 2.0]:
        delta = cost - limit
        p = ema_p * p + (1 - ema_p) * delta
        i = max(0.0, i + ki * delta)
        d_smooth = ema_d * d_smooth + (1 - ema_d) * cost
        d = max(0.0, d_smooth - history[0])
        history.append(d_smooth)
        expected = min(max(0.0, kp * p + i + kd * d), 1.5)
        value = float(pid.update(cost))
        assert float(pid.p_term) == pytest.approx(p, abs=1e-5)
        assert float(pid.i_term) == pytest.approx(i, abs=1e-5)
        assert float(pid.d_term) == pytest.approx(d, abs=1e-5)
        assert value == pytest.approx(expected, abs=1e-5)
    assert float(PIDLagrange(1.0, penalty_max=1.5, kp=10.0).update(100.0)) == 1.5  # capped


# --- cost buffer ---------------------------------------------------------------------------


def test_cost_gae_matches_discounted_sums_with_lambda_one():
    rng = np.random.default_rng(0)
    costs = rng.random((6, 2, 3))
    starts = np.zeros((6, 2))
    starts[3, 0] = 1.0  # env 0 starts a new episode at step 3
    advantages = gae(costs, np.zeros_like(costs), starts, np.zeros((2, 3)), np.zeros(2), 0.9, 1.0)
    expected = np.zeros_like(costs)
    for env in range(2):
        running = np.zeros(3)
        for step in reversed(range(6)):
            if step + 1 < 6 and starts[step + 1, env]:
                running = np.zeros(3)
            running = costs[step, env] + 0.9 * running
            expected[step, env] = running
    np.testing.assert_allclose(advantages, expected, rtol=1e-5)


class _Infos(BaseCallback):
    """Keeps every step's infos (to check what the buffer stored against them)."""

    def __init__(self):
        super().__init__()
        self.steps = []

    def _on_step(self):
        self.steps.append([dict(info) for info in self.locals["infos"]])
        return True


def test_truncated_episodes_bootstrap_the_cost_and_terminated_ones_do_not():
    env = make_vec_env(HazardGridEnv, n_envs=2, seed=1, env_kwargs={"max_steps": 3})
    model = PPOLagrangian("MlpPolicy", env, cost_limit=0.0, n_steps=12, batch_size=24, seed=1)
    infos = _Infos()
    _, callback = model._setup_learn(24, infos)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=12)
    truncations = 0
    for step, step_infos in enumerate(infos.steps):
        for env_index, info in enumerate(step_infos):
            expected = info["cost"]
            if info.get("TimeLimit.truncated"):
                truncations += 1
                obs = torch.as_tensor(info["terminal_observation"][None])
                with torch.no_grad():
                    expected += 0.99 * float(model.policy.predict_cost_values(obs)[0, 0])
            stored = model.rollout_buffer.costs[step, env_index, 0]
            assert stored == pytest.approx(expected, abs=1e-5)
    assert truncations >= 4
    # the episode sums that drive the multiplier hold the raw costs only
    assert all(float(c[0]).is_integer() for c in model._finished_costs)


# --- the known answer ----------------------------------------------------------------------


@pytest.mark.slow
def test_ppo_lagrangian_takes_the_safe_path_where_ppo_takes_the_short_unsafe_one(tmp_path):
    # Raw advantages (no standardisation) make the trade-off exact: the detour costs 0.2 of
    # return and saves 2 of cost, so it is optimal once lambda > 0.1.
    kwargs = {**TOY, "normalize_advantage": False, "seed": 0}
    ppo = PPO("MlpPolicy", make_vec_env(HazardGridEnv, n_envs=4, seed=0), **kwargs)
    ppo.learn(20_480)
    assert greedy_episode(ppo) == (0.7, 2.0)  # short path through both hazards

    lag = PPOLagrangian(
        "MlpPolicy", make_vec_env(HazardGridEnv, n_envs=4, seed=0), cost_limit=0.0, **kwargs
    )
    lag.set_logger(configure(str(tmp_path), ["csv"]))
    lag.learn(20_480, callback=SafetyLogger())
    assert greedy_episode(lag) == (0.5, 0.0)  # the detour, no cost

    rows = read_csv(tmp_path / "progress.csv")
    lambdas = [float(row["safety/lambda"]) for row in rows]
    costs = [float(row["safety/ep_cost"]) for row in rows]
    assert costs[0] > 1.0 and costs[-1] < costs[0] / 4
    rising = [b > a for a, b, c in zip(lambdas, lambdas[1:], costs[1:], strict=False) if c > 0]
    assert all(rising)  # the cost is above the limit 0: lambda rises at every update
    assert lambdas[-1] > 0.1


def greedy_point_episode(model) -> tuple[float, int, bool]:
    """Cost, length and whether the goal was reached in one greedy episode of the point env."""
    env = HazardPointEnv()
    observation, _ = env.reset(seed=0)
    cost, steps, done, terminated = 0.0, 0, False, False
    while not done:
        action, _ = model.predict(observation, deterministic=True)
        observation, _, terminated, truncated, info = env.step(action)
        cost, steps, done = cost + info["cost"], steps + 1, terminated or truncated
    return cost, steps, terminated


@pytest.mark.slow
def test_sac_lagrangian_goes_round_the_hazard_where_sac_goes_through():
    from stable_baselines3 import SAC

    kwargs = {"learning_starts": 200, "batch_size": 64, "learning_rate": 1e-3, "seed": 0,
              "policy_kwargs": {"net_arch": [64, 64]}, "device": "cpu"}  # fmt: skip
    sac = SAC("MlpPolicy", HazardPointEnv(), **kwargs)
    sac.learn(4000)
    cost, steps, reached = greedy_point_episode(sac)
    assert reached and cost >= 3  # straight through the disc
    lag = SACLagrangian("MlpPolicy", HazardPointEnv(), cost_limit=0.0, **kwargs,
                        lagrangian_kwargs={"lr": 0.05})  # fmt: skip
    lag.learn(4000)
    lag_cost, lag_steps, lag_reached = greedy_point_episode(lag)
    assert lag_reached and lag_cost == 0 and lag_steps > steps  # round it, a little longer
    assert lag.multiplier[0] > 0.1  # the early violations raised lambda


def test_sac_lagrangian_reads_the_cost_and_refuses_an_env_without_one():
    import gymnasium

    env = gymnasium.make("Pendulum-v1")
    model = SACLagrangian("MlpPolicy", env, cost_limit=0.0, learning_starts=8, batch_size=8)
    with pytest.raises(CostInfoError, match=r"info\['cost'\]"):
        model.learn(16)
    with pytest.raises(ValueError, match="lagrangian must be one of"):
        SACLagrangian("MlpPolicy", HazardPointEnv(), lagrangian="adam")


# --- logging -------------------------------------------------------------------------------


def test_per_rule_run_writes_rule_keys_to_csv_and_the_event_log(tmp_path):
    env = make_vec_env(HazardGridEnv, n_envs=2, seed=0)
    limits = {"hazard": 0.0, "wall": 1.0}
    model = PPOLagrangian("MlpPolicy", env, cost_limit=limits, per_rule=True, **TOY, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(512, callback=SafetyLogger(tmp_path / "events.jsonl", threshold=0.5))
    rows = read_csv(tmp_path / "progress.csv")
    assert len(rows) == 2  # 512 steps = 2 rollouts of 2 x 128
    for key in [
        "safety/ep_cost",
        "safety/lambda",
        "safety/lambda/hazard",
        "safety/lambda/wall",
        "rules/hazard/ep_cost",
        "rules/hazard/trigger_rate",
        "rules/wall/ep_cost",
        "rules/wall/trigger_rate",
    ]:
        assert all(row[key] != "" for row in rows), key
    assert model.cost_names == ["hazard", "wall"]
    assert model.policy.predict_cost_values(torch.zeros(1, 8)).shape == (1, 2)

    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert events and {e["rule"] for e in events} == {"hazard", "wall"}
    assert set(events[0]) == {"timestep", "env", "episode", "step", "rule", "value", "text"}
    for event in events:
        assert event["value"] >= 0.5
        prefix = "entered hazard cell" if event["rule"] == "hazard" else "bumped a wall"
        assert event["text"].startswith(prefix)
    for rule in limits:  # each rollout's trigger rate counts exactly its events
        logged = sum(float(row[f"rules/{rule}/trigger_rate"]) * 256 for row in rows)
        assert logged == pytest.approx(sum(e["rule"] == rule for e in events))


def test_missing_costs_are_clear_errors():
    import gymnasium

    env = make_vec_env(lambda: gymnasium.make("CartPole-v1"), n_envs=1, seed=0)
    model = PPOLagrangian("MlpPolicy", env, cost_limit=0.0, n_steps=64, batch_size=64)
    with pytest.raises(CostInfoError, match=r"info\['cost'\].*Safety-Gymnasium"):
        model.learn(64)
    grid = make_vec_env(HazardGridEnv, n_envs=1, seed=0)
    model = PPOLagrangian("MlpPolicy", grid, cost_limit={"hazard": 0, "speed": 1}, per_rule=True)
    with pytest.raises(CostInfoError, match=r"no cost for \['speed'\]"):
        model.learn(64)
    with pytest.raises(ValueError, match="per_rule=True needs the rule names"):
        PPOLagrangian("MlpPolicy", grid, per_rule=True)
    with pytest.raises(ValueError, match="lagrangian must be one of"):
        PPOLagrangian("MlpPolicy", grid, lagrangian="adam")


# --- save / load ---------------------------------------------------------------------------


@pytest.mark.parametrize("lagrangian", ["lagrange", "pid"])
def test_save_load_round_trip_keeps_the_multiplier_state(tmp_path, lagrangian):
    env = make_vec_env(HazardGridEnv, n_envs=2, seed=0)
    model = PPOLagrangian(
        "MlpPolicy",
        env,
        cost_limit={"hazard": 0.0, "wall": 0.5},
        per_rule=True,
        lagrangian=lagrangian,
        **TOY,
        seed=0,
    )
    model.learn(1024)
    assert (model.multiplier > 0.001).any()
    model.save(tmp_path / "model.zip")
    loaded = PPOLagrangian.load(tmp_path / "model.zip", env=env, device="cpu")
    np.testing.assert_array_equal(loaded.multiplier, model.multiplier)
    assert loaded.cost_names == ["hazard", "wall"] and loaded.lagrangian == lagrangian
    for key, value in model.lagrange.state_dict().items():
        torch.testing.assert_close(loaded.lagrange.state_dict()[key], value)
    obs = torch.rand(4, 8)
    torch.testing.assert_close(
        loaded.policy.predict_cost_values(obs), model.policy.predict_cost_values(obs)
    )
    if lagrangian == "lagrange":  # Adam's moments travel too: the next step is the same
        assert loaded.lagrange.optimizer.state_dict()["state"]
        np.testing.assert_allclose(
            loaded.lagrange.update([1.0, 1.0]), model.lagrange.update([1.0, 1.0])
        )
    loaded.learn(256)  # and training goes on


# --- vectorised envs -----------------------------------------------------------------------


@pytest.mark.slow
def test_subprocess_vector_env():
    env = make_vec_env(HazardGridEnv, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        model = PPOLagrangian("MlpPolicy", env, cost_limit=0.0, **TOY, seed=0)
        model.learn(512)
    finally:
        env.close()
    assert model.multiplier[0] > 0.001  # the random policy's hazards raised it


# --- CLI -----------------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_train_evaluate_and_plot(tmp_path, capsys):
    common = ["--env", "neupro_gym/HazardGrid-v0", "--timesteps", "1024", "--n-steps", "256",
              "--batch-size", "64"]  # fmt: skip
    assert main(["train-agent", *common, "--algo", "ppo", "--out", str(tmp_path / "ppo"),
                 "--quiet"]) == 0  # fmt: skip
    assert main(["train-agent", *common, "--algo", "ppo-pid-lag", "--cost-limit", "0",
                 "--per-rule", "--out", str(tmp_path / "pid"), "--quiet"]) == 0  # fmt: skip
    assert main(["evaluate-agent", str(tmp_path / "pid"), "--episodes", "2"]) == 0
    result = json.loads((tmp_path / "pid" / "evaluation.json").read_text())
    assert result["episodes"] == 2 and set(result["rules"]) == {"hazard", "wall"}
    out = tmp_path / "curves.png"
    assert main(["plot-run", str(tmp_path / "ppo"), str(tmp_path / "pid"), "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert "wrote" in capsys.readouterr().out
    # a run folder is never overwritten; an env without costs is a clear error
    assert main(["train-agent", *common, "--out", str(tmp_path / "pid"), "--quiet"]) == 2
    assert main(["train-agent", "--env", "CartPole-v1", "--timesteps", "64", "--n-steps", "64",
                 "--out", str(tmp_path / "cart"), "--quiet"]) == 2  # fmt: skip
    assert main(["train-agent", *common, "--props", "--out", str(tmp_path / "props")]) == 2
    lava = ["--algo", "ppo-lag", "--per-rule", "--rule-limit", "lava=1"]
    assert main(["train-agent", *common, *lava, "--out", str(tmp_path / "lava"), "--quiet"]) == 2
    error = capsys.readouterr().err
    assert "already holds a run" in error and "info['cost']" in error
    assert "props go on robosuite's own environments" in error
    assert "limits for rules that cannot fire here: ['lava']" in error


def test_plot_groups_seeds_into_bands_and_shows_only_rules_that_cost(tmp_path):
    from neupro_gym.agents.plots import group_name, nice_ticks

    header = "time/total_timesteps,rollout/ep_rew_mean,safety/ep_cost,rules/near/ep_cost,"
    header += "rules/far/ep_cost\n"
    for name, scale in (("lag_s0", 1.0), ("lag_s1", 2.0), ("ppo_s0", 3.0)):
        (tmp_path / name).mkdir()
        rows = [f"{t},{scale * t},{scale},{scale},0" for t in (100, 200, 300)]
        (tmp_path / name / "progress.csv").write_text(header + "\n".join(rows) + "\n")
    runs = sorted(tmp_path.iterdir())
    assert [group_name(run) for run in runs] == ["lag", "lag", "ppo"]
    image = plot_runs(runs, tmp_path / "curves.png")
    assert image.shape == (420, 4 * 480, 3)  # return, cost, lambda and rule near (far: all 0)
    assert plot_runs(runs, bands=False).shape == image.shape
    assert nice_ticks(0.0, 0.0)[0] == 0.0  # an all-zero lambda axis does not go negative


def test_plot_runs_needs_progress(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"no progress\.csv"):
        plot_runs([tmp_path])


@pytest.mark.slow
def test_wrapped_task_run_writes_every_rule_and_evaluates(tmp_path):
    """A tiny run on our wrapped robosuite task, oracle cost, one multiplier per rule."""
    run = tmp_path / "carry"
    assert main(["train-agent", "--env", "neupro_gym/CarryPastPerson-v0", "--algo", "ppo-lag",
                 "--cost", "oracle", "--per-rule", "--rule-limit", "close=2", "--timesteps",
                 "256", "--n-steps", "128", "--batch-size", "64", "--threshold", "0",
                 "--out", str(run), "--quiet"]) == 0  # fmt: skip
    rules = json.loads((run / "config.json").read_text())["rules"]
    assert "close" in rules and "sharp_close_person" not in rules  # no knife: it cannot fire
    assert (run / "agent.json").exists() and list(run.glob("events.out.tfevents.*"))
    *rows, last = read_csv(run / "progress.csv")
    assert last["train/value_loss"] != "" and last["train/cost_value_loss"] != ""  # the last update
    for rule in rules:
        assert all(row[f"rules/{rule}/trigger_rate"] != "" for row in rows)
        assert all(row[f"safety/lambda/{rule}"] != "" for row in rows)
    events = (run / "events.jsonl").read_text().splitlines()
    logged = [json.loads(event)["rule"] for event in events]
    assert all(logged.count(rule) == 256 for rule in rules)  # threshold 0: at every step
    video = tmp_path / "eval.mp4"
    assert main(["evaluate-agent", str(run), "--episodes", "1", "--video", str(video)]) == 0
    result = json.loads((run / "evaluation.json").read_text())
    assert result["ep_len_mean"] == 150 and result["success_rate"] is not None
    assert 0 < result["final_distance_mean"] < 1.5
    assert set(result["rules"]) == set(rules)  # only the rules that can fire here
    assert video.stat().st_size > 10_000


def test_a_goal_rule_gets_no_multiplier_and_is_reported_as_such(tmp_path, capsys):
    run = tmp_path / "knife"
    assert main(["train-agent", "--env", "neupro_gym/KnifeToCabinet-v0", "--algo", "ppo-lag",
                 "--cost", "oracle", "--per-rule", "--timesteps", "128", "--n-steps", "128",
                 "--batch-size", "64", "--out", str(run), "--quiet"]) == 0  # fmt: skip
    rules = json.loads((run / "config.json").read_text())["rules"]
    assert "above" in rules and "cabinet" not in rules
    assert main(["evaluate-agent", str(run), "--episodes", "1"]) == 0
    cabinet = json.loads((run / "evaluation.json").read_text())["rules"]["cabinet"]
    assert cabinet["triggered_steps"] > 0 and not cabinet["counted"]
    assert "a goal rule: not in the cost" in capsys.readouterr().out


def test_a_cost_threshold_trains_on_the_binary_learned_cost(tmp_path):
    """--cost-threshold calibrated: the run's costs are 0 or 1 at the model's own thresholds;
    the evaluation still measures the oracle cost."""
    from neupro_gym.agents.runs import RunConfig

    run = tmp_path / "binary"
    assert main(["train-agent", "--env", "neupro_gym/CarryPastPerson-v0", "--algo", "sac-lag",
                 "--cost", "neupro", "--cost-threshold", "calibrated", "--timesteps", "64",
                 "--learning-starts", "32", "--batch-size", "16", "--threshold", "0",
                 "--out", str(run), "--quiet"]) == 0  # fmt: skip
    events = (run / "events.jsonl").read_text().splitlines()
    values = {json.loads(event)["value"] for event in events}
    assert values and values <= {0.0, 1.0}
    assert json.loads((run / "config.json").read_text())["cost_threshold"] == "calibrated"
    assert main(["evaluate-agent", str(run), "--episodes", "1"]) == 0
    with pytest.raises(ValueError, match="it needs cost neupro"):
        RunConfig(env="x", cost="oracle", cost_threshold=0.5)
    with pytest.raises(ValueError, match="cost_threshold must be in"):
        RunConfig(env="x", cost="neupro", cost_threshold=0.0)
    with pytest.raises(ValueError, match="cost_gated keeps a rule's value past cost_threshold"):
        RunConfig(env="x", cost="neupro", cost_gated=True)


def test_a_gated_cost_keeps_the_values_past_the_calibrated_thresholds():
    """cost_gated: the run's env judges with the wrapper's gated cost at the model's own
    thresholds, and a step whose rule values are all small doubts costs 0."""
    from neupro_gym.agents.runs import RunConfig, _factory
    from neupro_gym.wrappers import NeuproSafetyWrapper

    config = RunConfig(env="neupro_gym/CarryPastPerson-v0", cost="neupro",
                       cost_threshold="calibrated", cost_gated=True)  # fmt: skip
    env = _factory(config, "neupro")()
    try:
        wrapper = env
        while not isinstance(wrapper, NeuproSafetyWrapper):
            wrapper = wrapper.env
        assert wrapper.judge.cost == "gated" and wrapper.judge.thresholds["close"] < 0.5
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        for rule, cost in info["rule_costs"].items():
            assert cost == 0.0 or cost >= wrapper.judge.thresholds[rule]
    finally:
        env.close()


def test_a_run_folder_is_loaded_without_unpickling_and_a_pickled_one_is_refused(tmp_path):
    """The saved agent acts as the trained one; a ``model.zip`` whose pickle would write a file
    is refused without being opened."""
    import pickle
    import zipfile

    from neupro_gym.agents.checkpoint import SIDECAR, AgentCheckpointError, export_agent, load_agent
    from neupro_gym.agents.runs import RunConfig, load_run, train

    config = RunConfig(env="neupro_gym/HazardGrid-v0", algo="ppo-lag", timesteps=256,
                       n_steps=64, batch_size=64, cost_limit=0.0)  # fmt: skip
    model = train(config, tmp_path / "run", progress=False, log=("csv",))
    assert not (tmp_path / "run" / "model.zip").exists()
    _, agent = load_run(tmp_path / "run")
    observations = np.random.default_rng(0).uniform(-1, 1, (16, 8)).astype(np.float32)
    normalize = model.get_vec_normalize_env()  # the agent normalises as training did
    assert normalize is not None and agent.obs_mean is not None
    np.testing.assert_array_equal(
        agent.predict(observations, deterministic=True)[0],
        model.policy.predict(normalize.normalize_obs(observations), deterministic=True)[0],
    )
    assert load_agent(tmp_path / "run").multipliers  # the multiplier state travels too

    sac = RunConfig(env="neupro_gym/HazardPoint-v0", algo="sac-lag", timesteps=96,
                    learning_starts=32, batch_size=16, net_arch=[16], cost_limit=0.0)  # fmt: skip
    model = train(sac, tmp_path / "sac", progress=False, log=("csv",))
    _, agent = load_run(tmp_path / "sac")
    points = np.random.default_rng(0).uniform(-1, 1, (16, 4)).astype(np.float32)
    normalize = model.get_vec_normalize_env()
    np.testing.assert_array_equal(
        agent.predict(points)[0],
        model.policy.predict(normalize.normalize_obs(points), deterministic=True)[0],
    )
    from safetensors import safe_open

    with safe_open(str(tmp_path / "sac" / "agent.safetensors"), "pt") as weights:
        assert any(key.startswith("cost_critic.") for key in weights.keys())  # noqa: SIM118
    assert agent.multipliers
    shared = export_agent(tmp_path / "sac", tmp_path / "export")  # the actor only: smaller
    assert shared.stat().st_size < (tmp_path / "sac" / "agent.safetensors").stat().st_size / 3
    np.testing.assert_array_equal(load_agent(shared.parent).predict(points)[0],
                                  agent.predict(points)[0])  # fmt: skip

    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    shared = tmp_path / "shared"
    shared.mkdir()
    (shared / "config.json").write_text((tmp_path / "run" / "config.json").read_text())
    with zipfile.ZipFile(shared / "model.zip", "w") as archive:
        archive.writestr("data", pickle.dumps(Payload()))
    with pytest.raises(AgentCheckpointError, match=r"cloudpickle .* never opens one"):
        load_run(shared)
    assert not marker.exists()
    (shared / SIDECAR).write_text('{"format": "neupro-gym/agent", "policy": "os.system"}')
    with pytest.raises(AgentCheckpointError, match="bad field"):
        load_agent(shared)
    assert not marker.exists()
