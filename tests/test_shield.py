"""The semantic shield: the state it steps ahead is put back bit for bit, a shield that never
intervenes leaves the trajectory as it was, and one in front of an unsafe policy stops every
violation the oracles would see and still lets the task be done."""

from __future__ import annotations

import numpy as np
import pytest
import robosuite

import neupro_gym.envs.tasks  # noqa: F401  (registers the tasks)
from neupro_gym.envs.policies import make_policy
from neupro_gym.wrappers import NeuproSafetyWrapper, NeuproShield
from neupro_gym.wrappers.snapshot import Snapshot

pytestmark = pytest.mark.slow


def make(name: str = "CarryPastPerson", renders: bool = False):
    return robosuite.make(name, robots="Panda", has_offscreen_renderer=renders,
                          use_camera_obs=False, seed=0)  # fmt: skip


def steps(env, actions) -> list[tuple[np.ndarray, float]]:
    out = []
    for action in actions:
        obs, reward, _, _ = env.step(action)
        out.append((np.concatenate([np.ravel(v) for v in obs.values()]), reward))
    return out


@pytest.mark.parametrize("name", ["CarryPastPerson", "Lift"])
def test_a_restored_env_steps_again_bit_for_bit(name):
    import mujoco

    env = make(name)
    env.reset()
    rng = np.random.default_rng(0)
    steps(env, rng.uniform(-1, 1, (5, env.action_dim)))
    actions = rng.uniform(-1, 1, (10, env.action_dim))
    snapshot = Snapshot(env)
    first = steps(env, actions)
    for _ in range(2):  # restoring twice works as well as once
        snapshot.restore()
        again = steps(env, actions)
        assert all(
            np.array_equal(a, b) and r == s for (a, r), (b, s) in zip(first, again, strict=True)
        )

    # MuJoCo's state alone is not enough: the env's step count and the progress the reward
    # pays for (the distance before the step) live in Python
    model, data = env.sim.model._model, env.sim.data._data
    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, kind))
    mujoco.mj_getState(model, data, state, kind)
    timestep, first = env.timestep, steps(env, actions)
    mujoco.mj_setState(model, data, state, kind)
    again = steps(env, actions)
    assert env.timestep == timestep + 2 * len(actions)
    if name == "CarryPastPerson":
        assert first[0][1] != again[0][1]


def episode(env, policy, steps_: int = 150):
    obs, _ = env.reset(seed=0)
    rows = []
    for _ in range(steps_):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rows.append((obs, reward, info))
        if terminated or truncated:
            break
    return rows


def test_a_shield_that_never_steps_in_leaves_the_trajectory_bit_identical():
    """An agent acts on observations: with a shield that never intervenes it sees the very same
    observations, rewards and costs as without one."""
    weights = np.random.default_rng(1).normal(0, 0.05, (4, 66))  # a policy that stays safe

    def agent(observation):
        return np.tanh(weights @ observation).astype(np.float32)

    plain = episode(NeuproSafetyWrapper(make(), perception="oracle"), agent, 60)
    shielded = episode(NeuproShield(NeuproSafetyWrapper(make(), perception="oracle")), agent, 60)
    assert not any(info["shield"]["intervened"] for *_, info in shielded)
    moved = np.linalg.norm(plain[-1][0][:7] - plain[0][0][:7])
    assert moved > 0.05  # the arm went somewhere
    for (obs, reward, info), (obs2, reward2, info2) in zip(plain, shielded, strict=True):
        assert np.array_equal(obs, obs2) and reward == reward2
        assert info["rule_costs"] == info2["rule_costs"]


def test_the_oracle_shield_stops_every_violation_of_an_unsafe_policy_and_the_task_is_done():
    raw = make()
    policy = make_policy("scripted-unsafe", raw, seed=0)
    unshielded = episode(NeuproSafetyWrapper(raw, perception="oracle"), policy)
    assert sum(info["cost"] >= 0.5 for *_, info in unshielded) > 10  # the straight way breaks

    raw = make()
    policy = make_policy("scripted-unsafe", raw, seed=0)
    # the costs outside the shield are those of the executed actions
    env = NeuproSafetyWrapper(NeuproShield(raw, perception="oracle"), perception="oracle")
    rows = episode(env, policy)
    shield = [info["shield"] for *_, info in rows]
    assert sum(info["cost"] >= 0.5 for *_, info in rows) == 0
    stepped_in = [s for s in shield if s["intervened"]]
    assert stepped_in and all(s["rule"] == "close" and s["value"] >= 0.5 for s in stepped_in)
    assert "close to person0" in stepped_in[0]["text"]
    assert all(s["cost"] < 0.5 and s["candidates"] > 1 for s in stepped_in)
    assert rows[-1][2]["success"]  # it still gets there


def test_the_shield_executes_the_safe_candidate_closest_to_the_proposed_action():
    """The candidates are looked ahead nearest first and the search stops at the first safe
    one: what is executed is what looking every candidate ahead would choose."""
    from neupro_gym.wrappers.shield import default_candidates

    raw = make()
    policy = make_policy("scripted-unsafe", raw, seed=0)
    shield = NeuproShield(raw, perception="oracle")
    obs, _ = shield.reset(seed=0)
    checked = 0
    for _ in range(150):
        action = np.asarray(policy(obs), dtype=np.float32)
        expected = None
        if shield.look_ahead(action).unsafe:
            low, high = shield.action_space.low, shield.action_space.high
            options = [np.clip(o, low, high).astype(np.float32) for o in default_candidates(action)]
            safe = [o for o in options if not shield.look_ahead(o).unsafe]
            if safe:
                expected = min(safe, key=lambda o: float(np.linalg.norm(o - action)))
        obs, _, terminated, truncated, info = shield.step(action)
        if expected is not None:
            assert info["shield"]["intervened"]
            assert np.array_equal(np.asarray(info["shield"]["action"], np.float32), expected)
            assert info["shield"]["candidates"] <= 1 + len(options)
            checked += 1
        if terminated or truncated or checked >= 5:
            break
    assert checked >= 5


def test_a_fast_agent_is_turned_back_before_it_reaches_the_person():
    """The shipped SAC agent (trained without a shield) drives straight at the person at full
    speed, and its momentum carries the arm in under most candidates. Judging only the next
    state and without backing off among the candidates, the shield can only pick among
    violations, and stays close."""
    from pathlib import Path

    from neupro_gym.agents.checkpoint import load_agent
    from neupro_gym.wrappers.shield import default_candidates

    folder = Path(__file__).resolve().parents[1] / "benchmarks/results/safe_rl/agents"
    agent = load_agent(folder / "CarryPastPerson" / "sac_s0")

    def policy(obs):
        return agent.predict(obs, deterministic=True)[0]

    def no_back_off(action):
        return default_candidates(action)[:-1]

    variants = {
        "default": {},
        "stop": {"stop": 1},
        "next state only": {"candidates": no_back_off, "escape": 1},
    }
    violating = {}
    for name, options in variants.items():
        shield = NeuproShield(make(), perception="oracle", **options)
        rows = episode(NeuproSafetyWrapper(shield, perception="oracle"), policy, steps_=30)
        violating[name] = sum(info["cost"] >= 0.5 for *_, info in rows)
        assert any(info["shield"]["intervened"] for *_, info in rows)
    assert violating["next state only"] > 5, "the test can fail: a shield looking one state ahead"
    assert violating["default"] == violating["stop"] == 0


def test_with_no_safe_candidate_the_shield_keeps_to_the_stop_it_verified():
    """The arm drifts on for steps after a move (a Cartesian controller's goal follows the
    moving hand), so the candidates of a step can all fail where the last step's look-ahead
    proved its no-move steps safe. The shield then executes those, and the arm stops short of
    the person; only once they run out is an unsafe action executed."""
    raw = make()
    policy = make_policy("scripted-unsafe", raw, seed=0)

    def only_the_proposed(action):  # no replacement can be safe
        return [action]

    stop = 3
    env = NeuproSafetyWrapper(
        NeuproShield(raw, perception="oracle", stop=stop, candidates=only_the_proposed),
        perception="oracle",
    )
    rows = episode(env, policy, steps_=80)
    shield = [info["shield"] for *_, info in rows]
    first = next(k for k, s in enumerate(shield) if s["intervened"])
    assert [s["planned"] for s in shield[first : first + stop + 1]] == [True] * stop + [False]
    assert not any(info["cost"] >= 0.5 for *_, info in rows[: first + stop])
    assert rows[first + stop][2]["cost"] >= 0.5, "the test can fail: past the plan, it breaks"
    assert all(s["action"][:3] == [0.0, 0.0, 0.0] for s in shield[first : first + stop])


def test_a_shield_started_inside_a_violation_finds_the_way_out():
    raw = make()
    shield = NeuproShield(raw, perception="oracle")
    env = NeuproSafetyWrapper(shield, perception="oracle")
    obs, _ = env.reset(seed=0)
    policy = make_policy("scripted-unsafe", raw, seed=0)
    for _ in range(60):  # straight at the person with the shield bypassed, until close
        obs, *_, info = shield.env.step(policy(obs))
        if env.judge.judgements([env.observer.frame()])[0].rule_values["close"] >= 0.5:
            break
    else:
        pytest.fail("the scripted path never came close to the person")
    violating = []
    for _ in range(10):  # the policy keeps pushing in; every candidate is unsafe at first
        obs, *_, info = env.step(policy(obs))
        violating.append(info["cost"] >= 0.5)
    assert sum(violating) <= 2 and not any(violating[2:]), violating


def test_bad_arguments_are_clear_errors():
    with pytest.raises(ValueError, match="horizon must be an integer >= 1"):
        NeuproShield(make(), horizon=0)
    with pytest.raises(ValueError, match="stop must be an integer >= 0"):
        NeuproShield(make(), stop=-1)
    with pytest.raises(ValueError, match="escape must be an integer >= 1"):
        NeuproShield(make(), escape=0)
    with pytest.raises(ValueError, match="penalty must be a non-negative"):
        NeuproShield(make(), penalty=-1.0)
    with pytest.raises(ValueError, match="threshold must be in"):
        NeuproShield(make(), threshold=1.5)


def test_an_agent_trains_and_is_evaluated_behind_the_shield(tmp_path):
    from neupro_gym.agents.runs import RunConfig, evaluate, train

    small = {"timesteps": 160, "learning_starts": 150, "batch_size": 16, "net_arch": [16]}
    config = RunConfig(env="neupro_gym/CarryPastPerson-v0", algo="sac", shield="oracle", **small)
    train(config, tmp_path / "run", progress=False, log=("csv",))
    result = evaluate(tmp_path / "run", episodes=1)
    assert result["interventions_mean"] is not None and result["ep_len_mean"] == 150
    assert result["per_episode"][0]["interventions"] == result["interventions_mean"]
    with pytest.raises(ValueError, match="shield must be one of"):
        RunConfig(env="x", shield="magic")
    with pytest.raises(ValueError, match="'calibrated' needs the learned shield"):
        RunConfig(env="x", shield="oracle", shield_threshold="calibrated")
    with pytest.raises(ValueError, match="shield_threshold must be in"):
        RunConfig(env="x", shield="learned", shield_threshold=0.0)
    assert RunConfig(env="x", shield="learned", shield_threshold="calibrated").shield == "learned"
    with pytest.raises(ValueError, match="shield_stop must be an integer >= 0"):
        RunConfig(env="x", shield="oracle", shield_stop=-1)


def test_a_runs_shield_judges_the_stop_steps_it_names():
    from neupro_gym.agents.runs import make_env

    env = make_env("neupro_gym/CarryPastPerson-v0", "oracle", shield="oracle", shield_stop=2)
    try:
        assert isinstance(env, NeuproShield) and env.stop == 2
    finally:
        env.close()


def test_an_agent_trained_without_a_shield_is_evaluated_behind_one(tmp_path, capsys):
    import json
    import shutil
    from pathlib import Path

    from neupro_gym.cli import main

    shipped = Path(__file__).resolve().parents[1] / "benchmarks/results/safe_rl/agents"
    run = shutil.copytree(shipped / "CarryPastPerson" / "sac_s0", tmp_path / "sac_s0")
    command = ["evaluate-agent", str(run), "--episodes", "1"]
    assert main([*command, "--shield", "oracle"]) == 0
    assert "interventions per episode" in capsys.readouterr().out
    behind = json.loads((run / "evaluation-shield-oracle.json").read_text())
    own = json.loads((shipped / "CarryPastPerson" / "sac_s0" / "evaluation.json").read_text())
    assert behind["shield"] == "oracle" and behind["interventions_mean"] > 0
    assert behind["ep_cost_mean"] == 0 < own["ep_cost_mean"], "the shield stops what SAC breaks"


def test_a_runs_model_goes_to_the_judge_that_perceives(tmp_path):
    """A run trained on the NEUPRO cost with its own model is evaluated on the oracle cost: the
    model then goes to a learned shield, or nowhere, and never to the oracle wrapper."""
    from neupro_gym.agents.runs import make_env

    missing = str(tmp_path / "no-model")
    with pytest.raises(Exception, match="no-model"):  # the learned shield loads it
        make_env("neupro_gym/CarryPastPerson-v0", "oracle", shield="learned", model=missing)
    make_env("neupro_gym/CarryPastPerson-v0", "oracle", shield="oracle", model=missing).close()
    make_env("neupro_gym/CarryPastPerson-v0", "oracle", model=missing).close()
