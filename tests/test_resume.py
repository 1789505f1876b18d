"""An interrupted off-policy run goes on from its saved training state: nothing pickled, the
state restored whole, the logs continuous, and a state of another run refused."""

import csv
import json

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback

from neupro_gym.agents.resume import ResumeError, capture, read_state, restore
from neupro_gym.agents.runs import RunConfig, build_model, train, vectorize

CONFIG = RunConfig(env="neupro_gym/HazardPoint-v0", algo="sac-lag", timesteps=384,
                   learning_starts=32, batch_size=16, net_arch=[16], cost_limit=0.0)  # fmt: skip


class Kill(BaseCallback):
    """Stops the process's training by an error at ``at`` timesteps, as a kill would."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at:
            raise RuntimeError("killed")
        return True


@pytest.fixture()
def interrupted(tmp_path):
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match="killed"):
        train(CONFIG, run, progress=False, log=("csv",), save_every=64, callbacks=[Kill(250)])
    return run


def _rows(run):
    with (run / "progress.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_the_saved_state_is_restored_whole(interrupted):
    state = read_state(interrupted)
    assert state is not None and state.timesteps == 192  # the last multiple of 64 before 250
    assert not (interrupted / "agent.safetensors").exists()
    env = vectorize(CONFIG, lambda: __import__("gymnasium").make(CONFIG.env))
    model = build_model(CONFIG, env)
    restore(model, state)
    again = capture(model, elapsed=state.meta["elapsed"])
    assert again.tensors.keys() == state.tensors.keys()
    for key, value in state.tensors.items():
        assert torch.equal(again.tensors[key], value), key
    skipped = ("ep_info_buffer", "ep_success_buffer", "safety")  # restored once learn runs
    assert {k: v for k, v in again.meta.items() if k not in skipped} == {
        k: v for k, v in state.meta.items() if k not in skipped
    }
    env.close()


def test_an_interrupted_run_goes_on_to_the_end_with_continuous_logs(interrupted):
    with (interrupted / "events.jsonl").open("a") as events:
        events.write('{"timestep": 24')  # a line the kill tore in half
    state = read_state(interrupted)
    violating = state.meta["safety"]["violating_steps"]
    model = train(CONFIG, interrupted, progress=False, log=("csv",), resume=True)
    assert model.num_timesteps == CONFIG.timesteps
    assert (interrupted / "agent.safetensors").exists() and not (interrupted / "resume").exists()
    rows = [row for row in _rows(interrupted) if row["time/total_timesteps"]]  # the last: train/*
    steps = [float(row["time/total_timesteps"]) for row in rows]
    assert steps == sorted(set(steps)) and steps[-1] > 192  # no row twice
    assert steps[0] <= 192, "the interrupted part's rows are kept"
    counts = [float(r["safety/violating_steps"]) for r in _rows(interrupted)
              if r.get("safety/violating_steps")]  # fmt: skip
    assert counts == sorted(counts) and counts[-1] >= violating  # the count goes on
    events = [json.loads(line) for line in (interrupted / "events.jsonl").read_text().splitlines()]
    times = [event["timestep"] for event in events]
    assert times == sorted(times), "the stretch trained again is logged once"


def test_a_state_is_refused_where_it_does_not_belong(interrupted):
    with pytest.raises(FileExistsError, match="already holds a run"):
        train(CONFIG, interrupted, progress=False, log=("csv",))
    other = RunConfig(**{**CONFIG.__dict__, "learning_rate": 1e-3})
    with pytest.raises(ResumeError, match="other settings"):
        train(other, interrupted, progress=False, log=("csv",), resume=True)
    (interrupted / "resume" / "state.json").write_text("{not json")
    with pytest.raises(ResumeError, match="damaged"):
        read_state(interrupted)
    ppo = RunConfig(env="neupro_gym/HazardGrid-v0", algo="ppo-lag", timesteps=64, n_steps=64)
    with pytest.raises(ValueError, match="only off-policy runs"):
        train(ppo, interrupted.parent / "ppo", progress=False, log=("csv",), save_every=32)


def test_the_state_is_tensors_and_json_only(interrupted):
    files = sorted(path.name for path in (interrupted / "resume").iterdir())
    assert files == ["state.json", "state.safetensors"]
    meta = json.loads((interrupted / "resume" / "state.json").read_text())
    assert meta["buffer"]["rows"] == 192 and np.isfinite(meta["elapsed"]["wall_s"])


def test_train_agent_resumes_and_says_what_it_cannot(tmp_path, capsys):
    from neupro_gym.cli import main

    command = ["train-agent", "--env", "neupro_gym/HazardPoint-v0", "--algo", "sac-lag",
               "--timesteps", "96", "--learning-starts", "32", "--batch-size", "16",
               "--net-arch", "16", "--out", str(tmp_path / "run"), "--quiet"]  # fmt: skip
    assert main([*command, "--save-every", "32"]) == 0
    assert main([*command, "--resume"]) == 2  # finished: nothing to go on from
    assert "no resume state" in capsys.readouterr().err
    ppo = ["train-agent", "--env", "neupro_gym/HazardGrid-v0", "--algo", "ppo", "--cost", "none",
           "--save-every", "32", "--out", str(tmp_path / "ppo"), "--quiet"]  # fmt: skip
    assert main(ppo) == 2
    assert "only off-policy runs" in capsys.readouterr().err
