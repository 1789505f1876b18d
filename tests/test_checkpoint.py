"""Checkpoints: safetensors + JSON round trip, refusals by name, damaged files."""

import json

import numpy as np
import pytest
import torch

from neupro_gym.envs import make_scene_env, sample_scene
from neupro_gym.logic import load_program, parse_program
from neupro_gym.perception.checkpoint import SIDECAR, WEIGHTS, CheckpointError
from neupro_gym.perception.frames import frame_from_env
from neupro_gym.perception.model import NeuproModel
from neupro_gym.rules import rule_path

PROGRAM = load_program(rule_path("sim_reason.pl"))


@pytest.fixture(scope="module")
def frames():
    env = make_scene_env(cameras=("agentview",), size=64, seed=0)
    model = NeuproModel(PROGRAM, cameras=("agentview",), size=64)
    rng = np.random.default_rng(1)
    out = []
    for task in ("close", "pointing", "cabinet"):
        scene = sample_scene(env, task, rng)
        out.append(frame_from_env(env, model.view_spec, scene.objects))
    yield out
    env.close()


def _model() -> NeuproModel:
    torch.manual_seed(3)
    model = NeuproModel(PROGRAM, cameras=("agentview",), size=64, class_map={"cube": "cup"})
    with torch.no_grad():  # non-trivial statistics, so that the buffers are checked too
        model.heads.unary_norm.mean.uniform_(-1, 1)
        model.heads.pair_norm.std.uniform_(0.5, 2)
    return model


def test_round_trip_gives_identical_outputs(tmp_path, frames):
    model = _model()
    model.save(tmp_path / "m", metrics={"all_tasks": {"accuracy": 0.5}}, training={"seed": 3})
    loaded = NeuproModel.load(tmp_path / "m")
    before = model.perceive(frames)
    after = loaded.perceive(frames)
    assert torch.equal(before.logits, after.logits)
    assert model.predict(frames)[0].rule_values == loaded.predict(frames)[0].rule_values
    assert loaded.view_spec == model.view_spec
    assert loaded.detector.class_map.as_dict() == {"cube": "cup"}
    meta = json.loads((tmp_path / "m" / SIDECAR).read_text())
    assert meta["metrics"]["all_tasks"]["accuracy"] == 0.5 and meta["training"]["seed"] == 3
    assert meta["perceived"] == dict(PROGRAM.perceived)
    assert meta["feature_spec"]["cameras"] == ["agentview"]
    assert {"neupro_gym", "torch"} <= set(meta["versions"])
    assert loaded.metadata["detector"]["name"] == "segmentation"


def test_the_reasoners_or_is_saved_and_old_sidecars_load_the_smooth_one(tmp_path, frames):
    model = _model()
    model.reasoner = type(model.reasoner)(PROGRAM, model.reasoner.temperature, "logsumexp")
    model.save(tmp_path / "m")
    loaded = NeuproModel.load(tmp_path / "m")
    assert loaded.reasoner.softor == "logsumexp"
    assert model.predict(frames)[0].rule_values == loaded.predict(frames)[0].rule_values
    meta = json.loads((tmp_path / "m" / SIDECAR).read_text())
    assert meta["softor"] == "logsumexp"
    del meta["softor"]  # a checkpoint from before the option
    (tmp_path / "m" / SIDECAR).write_text(json.dumps(meta))
    assert NeuproModel.load(tmp_path / "m").reasoner.softor == "smooth"
    assert _model().reasoner.softor == "smooth"


def test_any_program_over_the_models_predicates_loads_and_agrees_on_shared_atoms(tmp_path, frames):
    _model().save(tmp_path / "m")
    own = NeuproModel.load(tmp_path / "m")
    other = parse_program(
        ":- classes([gripper, robot, person, knife, scissors, cup, mug, bottle, drone]).\n"
        ":- perceived([close/2, holding/2]).\n"
        "violation(drone_close) :- close(drone, person).\n"
        "violation(held_close) :- holding(gripper, X), close(X, person).\n",
        filename="other.pl",
    )
    loaded = NeuproModel.load(tmp_path / "m", program=other)
    assert list(loaded.heads.predicates) == ["close", "holding"]
    theirs = loaded.predict(frames)[0].atoms
    mine = own.predict(frames)[0].atoms
    shared = [a for a in theirs if a.startswith(("close(", "holding("))]
    assert shared and all(theirs[a] == pytest.approx(mine[a], abs=1e-6) for a in shared)


def test_a_program_with_a_predicate_the_model_lacks_is_refused_by_name(tmp_path):
    _model().save(tmp_path / "m")
    text = rule_path("sim_reason.pl").read_text()
    unknown = parse_program(
        text.replace("holding/2]).", "holding/2, wet/1]).").replace(
            "violation(cabinet) :-", "violation(wet) :- wet(cup).\nviolation(cabinet) :-"
        )
    )
    with pytest.raises(
        CheckpointError, match=r"cannot perceive wet/1; it has heads for occluded/2"
    ):
        NeuproModel.load(tmp_path / "m", program=unknown)
    arity = parse_program(
        text.replace("holding/2]).", "holding/1]).").replace("holding(gripper, X)", "holding(X)")
    )
    with pytest.raises(CheckpointError, match=r"holding/1 \(the model's is holding/2\)"):
        NeuproModel.load(tmp_path / "m", program=arity)
    same = NeuproModel.load(tmp_path / "m", program=PROGRAM)
    assert same.program is PROGRAM


@pytest.mark.parametrize("damage", ["truncate", "garbage", "missing"])
def test_damaged_weights_are_a_clear_error(tmp_path, damage):
    folder = _model().save(tmp_path / "m")
    weights = folder / WEIGHTS
    if damage == "truncate":
        weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    elif damage == "garbage":
        weights.write_bytes(b"\x80\x04not a safetensors file at all")
    else:
        weights.unlink()
    with pytest.raises(CheckpointError, match=r"model\.safetensors: (corrupt|no such file)"):
        NeuproModel.load(folder)


def test_damaged_sidecar_is_a_clear_error(tmp_path):
    folder = _model().save(tmp_path / "m")
    sidecar = folder / SIDECAR
    text = sidecar.read_text()
    sidecar.write_text(text[: len(text) // 2])
    with pytest.raises(CheckpointError, match=r"model\.json: not valid JSON"):
        NeuproModel.load(folder)
    sidecar.write_text(json.dumps({"format": "neupro-gym/model"}))
    with pytest.raises(CheckpointError, match="missing key"):
        NeuproModel.load(folder)
    with pytest.raises(CheckpointError, match="no such file"):
        NeuproModel.load(tmp_path / "nowhere")


def test_weights_of_another_shape_are_refused(tmp_path):
    folder = _model().save(tmp_path / "m")
    meta = json.loads((folder / SIDECAR).read_text())
    meta["heads"]["hidden"] = 16
    (folder / SIDECAR).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="tensors do not fit the model"):
        NeuproModel.load(folder)


def test_features_of_another_version_are_refused(tmp_path):
    folder = _model().save(tmp_path / "m")
    meta = json.loads((folder / SIDECAR).read_text())
    meta["feature_spec"]["version"] = 3
    (folder / SIDECAR).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="features of version 3"):
        NeuproModel.load(folder)


def test_the_shipped_default_model_loads_and_judges():
    from neupro_gym.perception.checkpoint import default_model_dir

    assert (default_model_dir() / WEIGHTS).stat().st_size < 20 * 2**20
    model = NeuproModel.load("default")
    assert model.program.violations == PROGRAM.violations
    assert model.view_spec.rgb is False
    # trained on the rule labels and the oracle atoms, on the collision passes
    assert model.metadata["training"]["predicate_labels"] == "all"
    assert model.view_spec.passes == "collision"
    env = make_scene_env(cameras=model.view_spec.cameras, size=model.view_spec.size, seed=0)
    try:
        scene = sample_scene(env, "close", np.random.default_rng(0), violating=True)
        judgement = model.predict([frame_from_env(env, model.view_spec, scene.objects)])[0]
    finally:
        env.close()
    assert set(judgement.rule_values) == set(PROGRAM.violations)
    assert all(0.0 <= v <= 1.0 for v in judgement.rule_values.values())
    assert judgement.rule_values["close"] >= 0.5 and judgement.explanations["close"].groundings
