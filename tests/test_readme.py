"""The README's quickstart runs as written: its Python blocks in order, its rule file through lint
and the wrapper, its commands at smoke size (a small budget and one evaluation episode added)."""

import re
import shlex
import textwrap
from pathlib import Path

import pytest

from neupro_gym.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"
SMOKE = {  # options appended to a README command so that it runs in seconds
    "train-agent": ["--timesteps", "200", "--learning-starts", "100", "--batch-size", "16"],
    "evaluate-agent": ["--episodes", "1"],
}


def quickstart_blocks() -> list[str]:
    """The indented code blocks of the README's Quickstart section, dedented."""
    text = README.read_text()
    section = text.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"(?:^(?: {4}.*)?\n)+", section, flags=re.M)
    return [textwrap.dedent(b).strip() for b in blocks if b.strip()]


def test_the_quickstart_has_the_blocks_this_test_runs():
    kinds = [
        "rules" if b.startswith(":-") else "shell" if b.startswith("neupro-gym") else "python"
        for b in quickstart_blocks()
    ]
    assert kinds == ["python", "rules", "python", "shell", "python"], kinds


@pytest.mark.slow
def test_every_quickstart_block_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    wrap, rules, judge, commands, shield = quickstart_blocks()
    scope: dict = {}  # one Python session, block after block, as a reader runs them

    exec(wrap, scope)
    info = scope["info"]
    assert isinstance(info["cost"], float) and set(info["rule_costs"]) and "violations" in info
    scope["env"].close()

    Path("my_rules.pl").write_text(rules + "\n")
    assert main(["lint", "my_rules.pl"]) == 0
    with pytest.warns(UserWarning, match="no rule can see laptop0"):  # as the README says
        exec(judge, scope)
    env = scope["env"]
    assert list(env.program.violations) == ["cube_near_person"]
    _, info = env.reset(seed=0)
    assert info["inactive_rules"] == [], "the rule sees Lift's cube and the person"
    env.close()

    for line in commands.replace("\\\n", " ").splitlines():
        argv = shlex.split(line)
        if argv[0] == "tensorboard":
            pytest.importorskip("tensorboard")
            continue
        assert argv[0] == "neupro-gym", line
        assert main([*argv[1:], *SMOKE.get(argv[1], [])]) == 0, line
    assert Path("runs/lag/agent.safetensors").is_file() and Path("lag.mp4").stat().st_size > 0
    assert list(Path("runs/lag").glob("events.out.tfevents.*")), "TensorBoard logs"

    exec(shield, scope)
    env = scope["env"]
    env.reset(seed=0)
    *_, info = env.step(env.action_space.sample())
    assert "intervened" in info["shield"]
    env.close()
