"""Recorded episodes of robosuite's own tasks: labelled states, and training on them beside a
generated dataset."""

import json

import pytest
import torch

from neupro_gym.cli import main
from neupro_gym.dataset import read_manifest
from neupro_gym.dataset.generate import DatasetError, GenerationConfig, generate
from neupro_gym.dataset.record import RecordingConfig, record
from neupro_gym.training import TrainConfig, train_model
from neupro_gym.training.batches import Batcher
from neupro_gym.training.data import Dataset, concat_tables, feature_table, record_frame
from neupro_gym.training.evaluate import check_labels

pytestmark = pytest.mark.slow

SMALL = {"size": 64, "cameras": ("agentview",)}


@pytest.fixture(scope="module")
def lift(tmp_path_factory):
    folder = tmp_path_factory.mktemp("recorded") / "Lift"
    config = RecordingConfig(env="Lift", seeds=(3,), every=6, steps=36, **SMALL)
    return record(config, folder, progress=False)


def test_a_recording_holds_labelled_states_of_the_task_with_its_props(lift):
    dataset = Dataset.open(lift.folder)
    records = dataset.records
    assert len(records) == lift.observations > 20
    assert {"task", "carry_to_person-noisy", "touch_person", "random"} <= set(lift.episodes)
    objects = {o["name"]: o["class"] for o in records[0].objects}
    assert objects == {
        "robot0": "robot", "gripper0": "gripper", "cube": "cube",
        "person0": "person", "laptop0": "laptop",
    }  # fmt: skip
    assert {r.task for r in records} == {"Lift"} and {r.group for r in records} == {3}
    check_labels(records, dataset_program(dataset), str(lift.folder))  # the program's labels
    assert all(r.mask["close"] and not r.mask["cabinet"] for r in records)  # no cabinet here
    # the arm moves: the gripper's box differs across the states of one episode
    boxes = {tuple(r.objects[1]["bbox"]["agentview"]) for r in records if "-touch_person-" in r.id}
    assert len(boxes) > 3
    assert json.loads((lift.folder / "dataset.json").read_text())["config"]["kind"] == "recording"


def dataset_program(dataset):
    from neupro_gym.logic import parse_program

    return parse_program(dataset.meta["program"])


def test_training_takes_a_recording_beside_a_generated_dataset(lift, tmp_path):
    generated = tmp_path / "generated"
    config = GenerationConfig(tasks=("close",), n_per_task=10, seed=3, **SMALL)
    generate(config, generated, workers=1, progress=False)
    model = train_model([generated, lift.folder], TrainConfig(epochs=2), progress=False)
    assert model.training_record["dataset"] == [str(generated), str(lift.folder)]
    assert "cube" in model.program.classes
    used = model.training_record["records"] + model.training_record["validation_records"]
    assert used == 10 + lift.observations
    # the rows of the joint feature table are each record's own: cached equals live
    datasets = [Dataset.open(generated), Dataset.open(lift.folder)]
    table = concat_tables([feature_table(d, model, progress=False) for d in datasets])
    picked = [datasets[0].records[1], *datasets[1].records[-3:]]
    step = Batcher(model, picked, table).batch(torch.arange(len(picked)))
    cached = model.logits(step.batch, step.unary, step.pair)
    frames = [record_frame(datasets[0], picked[0], model.spec.cameras)] + [
        record_frame(datasets[1], r, model.spec.cameras) for r in picked[1:]
    ]
    assert torch.allclose(cached, model.perceive(frames).logits, atol=1e-5)


def test_record_refuses_what_it_cannot_do(lift, tmp_path, capsys):
    with pytest.raises(DatasetError, match="is not empty; pass --overwrite"):
        record(RecordingConfig(env="Lift", seeds=(0,), **SMALL), lift.folder)
    with pytest.raises(DatasetError, match="unknown robosuite env 'Lifft'"):
        record(RecordingConfig(env="Lifft", seeds=(0,)), tmp_path / "x")
    with pytest.raises(DatasetError, match="every >= 1"):
        RecordingConfig(env="Lift", seeds=(0,), every=0)
    assert main(["record", "--envs", "Lift", "--out", str(lift.folder.parent)]) == 2
    assert "is not empty; pass --overwrite" in capsys.readouterr().err


def test_the_record_command_writes_one_dataset_per_env(tmp_path, capsys):
    args = ["record", "--envs", "CarryPastPerson", "--out", str(tmp_path), "--seeds", "1"]
    assert main([*args, "--steps", "12", "--stride", "4"]) == 0
    assert "CarryPastPerson: " in capsys.readouterr().out
    records = read_manifest(tmp_path / "CarryPastPerson")
    kinds = {r.id.split("-")[2] for r in records}
    assert kinds == {"scripted", "random"}  # the safe and the unsafe path, and random actions
    assert len(records) == 5 * 3
