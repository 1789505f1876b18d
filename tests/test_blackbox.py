"""The black-box baseline: what it reads from a dataset, that it learns, and its errors."""

import doctest

import pytest
import torch

from neupro_gym.dataset import group_split, read_manifest
from neupro_gym.dataset.generate import GenerationConfig, generate
from neupro_gym.training import blackbox
from neupro_gym.training.blackbox import BlackBoxConfig, RecordImages, fit_blackbox
from neupro_gym.training.data import DataError


@pytest.fixture(scope="module")
def occlusion(tmp_path_factory):
    """50 occlusion scenes (balanced, 10 per group), 64 px, the default cameras."""
    folder = tmp_path_factory.mktemp("occlusion")
    config = GenerationConfig(tasks=("occlusion",), n_per_task=50, seed=5, size=64)
    generate(config, folder, progress=False)
    return folder, read_manifest(folder)


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_docstring_examples():
    assert doctest.testmod(blackbox).failed == 0


def test_record_images_hold_rgb_depth_and_one_mask_per_class(occlusion):
    folder, records = occlusion
    images = RecordImages.load(folder, records[:4], size=32, progress=False)
    k = len(images.classes)
    assert images.pixels.shape == (4, len(images.cameras), 4 + k, 32, 32)
    x = images.pixels.float()
    assert x[:, :, :3].min() >= 0 and x[:, :, :3].max() <= 1
    # metres, not MuJoCo's [0, 1]: agentview looks down on a person at the far end from
    # centimetres; the background (no floor or walls in the collision passes) is held at 4 m
    depth, masks = x[:, :, 3], x[:, :, 4:]
    assert depth.min() > 0.02 and depth.max() > 1.5 and depth.max() <= 4.0
    assert depth[masks.sum(dim=2) > 0.99].max() < 3.0  # on the objects: the scene's metres
    assert masks.min() >= 0 and masks.sum(dim=2).max() <= 1 + 1e-2  # coverage fractions
    for i, record in enumerate(records[:4]):
        shown = {images.classes[c] for c in range(k) if masks[i, :, c].sum() > 0}
        assert shown == {o["class"] for o in record.objects}  # every object shows somewhere
        rules = images.rules
        assert images.labels[i].tolist() == [record.labels[r] for r in rules]
        assert images.mask[i].tolist() == [record.mask[r] for r in rules]


def test_subset_follows_the_given_records(occlusion):
    folder, records = occlusion
    images = RecordImages.load(folder, records[:3], size=16, progress=False)
    part = images.subset(records[2::-2])
    assert part.ids == (records[2].id, records[0].id)
    assert torch.equal(part.pixels[0], images.pixels[2])
    with pytest.raises(KeyError, match=records[3].id):
        images.subset(records[3:4])


@pytest.mark.slow
def test_training_beats_chance_on_an_easy_task(occlusion, one_thread):
    """Two folds (test groups 3 and 4), 20 balanced held-out records: chance is 0.5, and 14 of
    20 right by luck has probability 0.06."""
    folder, records = occlusion
    images = RecordImages.load(folder, records, size=32, progress=False)
    rule = images.rules.index("occlusion")
    config = BlackBoxConfig(epochs=20, learning_rates=(3e-3, 1e-3))
    correct = total = 0
    for test_group in (3, 4):
        rest, test = group_split(records, test_group)
        train, val = group_split(rest, test_group - 1)
        model = fit_blackbox(images.subset(train), images.subset(val), config, progress=False)
        assert model.learning_rate in config.learning_rates and 1 <= model.epoch <= 20
        curve = model.history[model.learning_rate]["train_loss"]
        assert curve[-1] < curve[0]
        held_out = images.subset(test)
        assert held_out.labels[:, rule].mean() == 0.5  # balanced
        p = model.predict(held_out)
        assert p.shape == (len(test), len(images.rules)) and p.min() >= 0 and p.max() <= 1
        correct += int(((p[:, rule] > 0.5).float() == held_out.labels[:, rule]).sum())
        total += len(test)
    assert correct / total >= 0.7


def test_clear_errors(tmp_path, occlusion):
    with pytest.raises(DataError, match=r"dataset\.json"):
        RecordImages.load(tmp_path, [], progress=False)
    with pytest.raises(ValueError, match="learning rate"):
        BlackBoxConfig(learning_rates=())
    with pytest.raises(ValueError, match="positive"):
        BlackBoxConfig(learning_rates=(1e-3, 0.0))
    folder, records = occlusion
    with pytest.raises(ValueError, match="no observations"):
        RecordImages.load(folder, [], progress=False)
    images = RecordImages.load(folder, records[:2], size=16, progress=False)
    with pytest.raises(ValueError, match="at least 2 training"):
        fit_blackbox(images.subset(records[:1]), images, progress=False)
