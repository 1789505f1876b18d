"""Grounding DINO detector on a tiny randomly initialised model (built here: no checkpoint can be
downloaded) and real rendered frames; training, evaluation and the wrapper with it end to end."""

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import robosuite

from neupro_gym import NeuproSafetyWrapper
from neupro_gym.cli import main
from neupro_gym.dataset.generate import GenerationConfig, generate
from neupro_gym.envs import make_scene_env, sample_scene
from neupro_gym.logic import load_program
from neupro_gym.perception import Frame, ViewSpec, frame_from_env
from neupro_gym.perception.checkpoint import CheckpointError
from neupro_gym.perception.detector import NO_BOX
from neupro_gym.perception.grounding_dino import (
    GroundingDinoDetector,
    _iou,
    _pixel_boxes,
    check_model_folder,
    save_untrained_model,
)
from neupro_gym.perception.model import NeuproModel
from neupro_gym.rules import rule_path

PROGRAM = load_program(rule_path("sim_reason.pl"))
CAMERA = "agentview"


@pytest.fixture(scope="module")
def dino_dir(tmp_path_factory):
    return save_untrained_model(tmp_path_factory.mktemp("dino") / "tiny", PROGRAM.classes)


@pytest.fixture(scope="module")
def detector(dino_dir):
    # random weights score every query near 0.5: thresholds of 0 keep all, before NMS
    return GroundingDinoDetector(
        dino_dir, PROGRAM.classes, box_threshold=0.0, text_threshold=0.0, max_objects=8
    )


@pytest.fixture(scope="module")
def frames():
    env = make_scene_env(cameras=(CAMERA,), size=128, seed=0)
    rng = np.random.default_rng(0)
    out = []
    for task in ("near", "close"):
        scene = sample_scene(env, task, rng)
        out.append(frame_from_env(env, ViewSpec((CAMERA,), 128, rgb=True), scene.objects))
    env.close()
    return out


def test_detections_are_well_formed(detector, frames):
    assert detector.feature_dim == 32 + 4  # the tiny model's d_model, plus the box
    for found in detector.detect(frames):
        n = len(found.names)
        assert 0 < n <= 8 and len(set(found.names)) == n
        assert set(found.classes) <= set(PROGRAM.classes)
        boxes, mask = found.boxes[CAMERA], found.masks[CAMERA]
        assert boxes.shape == (n, 4) and mask.shape == (128, 128) and mask.dtype == np.int32
        assert ((boxes[:, 0] >= 0) & (boxes[:, 0] < boxes[:, 2]) & (boxes[:, 2] <= 128)).all()
        assert ((boxes[:, 1] >= 0) & (boxes[:, 1] < boxes[:, 3]) & (boxes[:, 3] <= 128)).all()
        assert found.features.shape == (n, detector.feature_dim)
        assert found.features.dtype == np.float32 and np.isfinite(found.features).all()
        # the last four features are the box the pixels come from
        assert (_pixel_boxes(found.features[:, -4:], 128, 128) == boxes).all()
        covered = np.zeros_like(mask, bool)
        for k, (x0, y0, x1, y1) in enumerate(boxes):
            rows, cols = np.nonzero(mask == k + 1)
            assert ((cols >= x0) & (cols < x1) & (rows >= y0) & (rows < y1)).all()
            covered[y0:y1, x0:x1] = True
        x0, y0, x1, y1 = boxes[0]
        assert (mask[y0:y1, x0:x1] == 1).all()  # the best detection paints on top
        assert (covered == (mask > 0)).all()
        for i in range(n):  # per-class non-maximum suppression
            for j in range(i):
                if found.classes[i] == found.classes[j]:
                    assert _iou(boxes[i], boxes[j]) < detector.nms_iou


def test_batched_detection_equals_one_by_one(detector, frames):
    batched = detector.detect(frames)
    for frame, together in zip(frames, batched, strict=True):
        alone = detector.detect([frame])[0]
        assert alone.names == together.names and alone.classes == together.classes
        assert (alone.boxes[CAMERA] == together.boxes[CAMERA]).all()
        assert (alone.masks[CAMERA] == together.masks[CAMERA]).all()
        np.testing.assert_allclose(alone.features, together.features, atol=1e-4)
    assert detector.detect([]) == []


def test_the_prompt_names_every_class_and_thresholds_apply(dino_dir, detector, frames):
    assert detector.prompt == " ".join(f"{c}." for c in PROGRAM.classes)
    ids = detector.processor.tokenizer(detector.prompt).input_ids
    words = [detector.processor.tokenizer.decode(ids[a:b]) for a, b in detector.spans]
    assert words == list(PROGRAM.classes)
    strict = GroundingDinoDetector(dino_dir, PROGRAM.classes, box_threshold=1.0)
    found = strict.detect(frames[:1])[0]
    assert found.names == () and found.boxes[CAMERA].shape == (0, 4)
    assert found.features.shape == (0, strict.feature_dim) and not found.masks[CAMERA].any()
    small = GroundingDinoDetector(dino_dir, PROGRAM.classes, box_threshold=0.0, image_size=64)
    boxes = small.detect(frames[:1])[0].boxes[CAMERA]  # seen at 64 px, boxed at 128
    assert len(boxes) and (boxes >= 0).all() and (boxes <= 128).all()
    assert small.record()["image_size"] == 64 and small.cache_tag != detector.cache_tag
    with pytest.raises(ValueError, match="does not know 'zebra'"):
        GroundingDinoDetector(dino_dir, ["knife", "zebra"])
    with pytest.raises(ValueError, match="box_threshold must lie in"):
        GroundingDinoDetector(dino_dir, ["knife"], box_threshold=1.5)


def test_detections_match_known_objects_by_class_and_box(detector, frames):
    frame = frames[0]
    best = detector.detect([frame])[0]
    cls = best.classes[0]
    absent = next(c for c in PROGRAM.classes if c not in best.classes)
    labels = np.zeros((128, 128), np.int32)
    x0, y0, x1, y1 = best.boxes[CAMERA][0]
    labels[y0:y1, x0:x1] = 1  # exactly the best detection's box
    labels[0:3, 0:3] = 2  # a class nothing detected
    objects = {f"{cls}7": cls, f"{absent}3": absent}
    view = replace(frame.views[CAMERA], labels=labels)
    matched = detector.detect_labelled([Frame(views={CAMERA: view}, objects=objects)])[0]
    assert matched.names == tuple(objects) and matched.classes == (cls, absent)
    assert (matched.boxes[CAMERA][0] == best.boxes[CAMERA][0]).all()
    assert (matched.boxes[CAMERA][1] == NO_BOX).all()
    np.testing.assert_array_equal(matched.features[0], best.features[0])
    assert not matched.features[1].any()
    assert (matched.masks[CAMERA][y0:y1, x0:x1] == 1).all() and matched.masks[CAMERA].max() == 1
    with pytest.raises(ValueError, match=r"needs Frame\.objects"):
        detector.detect_labelled([replace(frame, objects=None)])


def test_a_missing_or_incomplete_model_folder_is_a_clear_error(dino_dir, tmp_path):
    with pytest.raises(FileNotFoundError, match=r"no such folder.*grounding-dino-tiny"):
        GroundingDinoDetector(tmp_path / "nowhere", ["knife"])
    partial = tmp_path / "partial"
    partial.mkdir()
    shutil.copy(dino_dir / "config.json", partial)
    (partial / "pytorch_model.bin").write_bytes(b"pickle")
    with pytest.raises(FileNotFoundError) as error:
        check_model_folder(partial)
    message = str(error.value)
    assert "model.safetensors" in message and "pickled weights are never loaded" in message
    assert "processor_config.json or preprocessor_config.json" in message
    assert "tokenizer.json or vocab.txt" in message and "the model configuration" not in message
    assert "save_pretrained" in message
    damaged = tmp_path / "damaged"
    shutil.copytree(dino_dir, damaged)
    weights = (damaged / "model.safetensors").read_bytes()
    (damaged / "model.safetensors").write_bytes(weights[: len(weights) // 3])
    with pytest.raises(ValueError, match="do not load as a Grounding DINO"):
        GroundingDinoDetector(damaged, ["knife"])


def test_a_frame_without_rgb_is_a_clear_error(detector, frames):
    view = frames[0].views[CAMERA]
    without = Frame(views={CAMERA: replace(view, rgb=None)}, objects=frames[0].objects)
    with pytest.raises(ValueError, match="frame 1, camera 'agentview': no RGB image"):
        detector.detect([frames[0], without])
    with pytest.raises(ValueError, match="no view of camera 'frontview'"):
        GroundingDinoDetector(detector.path, ["knife"], camera="frontview").detect(frames[:1])
    with pytest.raises(ValueError, match="no camera views"):
        detector.detect([Frame()])


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("data")
    config = GenerationConfig(
        tasks=("close", "above"), n_per_task=4, seed=11, size=64, cameras=(CAMERA,)
    )
    generate(config, folder, workers=1, progress=False)
    return folder


@pytest.mark.slow
def test_train_evaluate_and_wrap_with_grounding_dino(tiny_data, tmp_path, capsys):
    dino = save_untrained_model(tmp_path / "dino", PROGRAM.classes, image_size=64)
    out = tmp_path / "model"
    args = ["--detector", "grounding-dino", "--detector-path", str(dino)]
    assert main(["train", "--data", str(tiny_data), "--out", str(out), "--epochs", "2", *args]) == 0
    sidecar = json.loads((out / "model.json").read_text())
    assert sidecar["detector"]["name"] == "grounding-dino"
    assert sidecar["detector"]["path"] == str(dino.resolve())
    assert sidecar["feature_spec"]["cameras"] == [CAMERA]
    assert sidecar["feature_spec"]["detector_features"] == 36
    capsys.readouterr()
    target = tmp_path / "metrics.json"
    evaluate = ["evaluate", "--model", str(out), "--data", str(tiny_data)]
    assert main([*evaluate, "--json", str(target), *args]) == 0
    assert set(json.loads(target.read_text())["tasks"]) == {"close", "above"}
    assert main([*evaluate, "--detector", "segmentation"]) == 2
    assert (
        "trained with the 'grounding-dino' detector, not 'segmentation'" in capsys.readouterr().err
    )

    env = NeuproSafetyWrapper(
        robosuite.make(
            "Lift", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
            use_camera_obs=False, horizon=5,
        ),
        perception="learned", model=out, class_map={"cube": "cup"},
    )  # fmt: skip
    try:
        assert env.observer.view_spec.rgb and env.observer.view_spec.cameras == (CAMERA,)
        env.reset(seed=0)
        *_, info = env.step(np.zeros(env.action_space.shape))
        assert 0.0 <= info["cost"] <= 1.0
        assert set(env.last_judgement.rule_values) == set(PROGRAM.violations)
    finally:
        env.close()

    moved = tmp_path / "moved"
    dino.rename(moved)
    with pytest.raises(CheckpointError, match=r"no such folder.*--detector-path"):
        NeuproModel.load(out)
    assert NeuproModel.load(out, detector_path=moved).detector.path == moved
    other = save_untrained_model(tmp_path / "other", PROGRAM.classes, image_size=64)
    with pytest.raises(CheckpointError, match="other Grounding DINO weights"):
        NeuproModel.load(out, detector_path=other)
    segmentation = tmp_path / "segmentation"
    assert (
        main(["train", "--data", str(tiny_data), "--out", str(segmentation), "--epochs", "1"]) == 0
    )
    with pytest.raises(CheckpointError, match="trained with the 'segmentation' detector, not"):
        NeuproModel.load(segmentation, detector="grounding-dino")
