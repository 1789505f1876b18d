"""Perception: class map, segmentation detector, world geometry, the model as a Perception."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from neupro_gym.envs import make_scene_env, sample_scene
from neupro_gym.envs.oracles import SceneGeometry
from neupro_gym.logic import load_program, parse_program
from neupro_gym.perception import (
    CameraView,
    Frame,
    OraclePerception,
    Perception,
    SafetyJudge,
    ViewSpec,
    frame_from_env,
)
from neupro_gym.perception.classes import ClassMap
from neupro_gym.perception.detector import Detector, SegmentationDetector
from neupro_gym.perception.features import FeatureError, FeatureSpec, geometry, pair_features
from neupro_gym.perception.model import NeuproModel
from neupro_gym.rules import rule_path

PROGRAM = load_program(rule_path("sim_reason.pl"))
CAMERAS = ("tableview", "agentview")
SIZE = 96


@pytest.fixture(scope="module")
def scene_env():
    env = make_scene_env(cameras=CAMERAS, size=SIZE, seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def lift_env(rendered_lift):
    return rendered_lift


def _projected_box(view: CameraView, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Pixel rectangle of a world box's eight corners seen by ``view``."""
    corners = np.array([np.where(np.array(b), high, low) for b in np.ndindex(2, 2, 2)])
    e, k = view.extrinsics, view.intrinsics
    cam = (corners - e[:3, 3]) @ e[:3, :3]
    u = k[0, 0] * cam[:, 0] / cam[:, 2] + k[0, 2]
    v = k[1, 1] * cam[:, 1] / cam[:, 2] + k[1, 2]
    return np.array([u.min(), v.min(), u.max(), v.max()])


def _check_against_oracle(env, frame, objects):
    """Every detected object is the oracle's (name, class) and its box lies in the projection
    of the oracle's world box; every back-projected point lies in that world box."""
    found = SegmentationDetector().detect([frame])[0]
    assert found.names == tuple(objects)
    oracle = OraclePerception(PROGRAM).objects_of(env)
    in_program = {n: c for n, c in found.known().items() if c in PROGRAM.classes}
    assert in_program == {n: oracle[n] for n in objects if n in oracle}
    low, high = SceneGeometry(env, list(objects)).boxes
    spec = FeatureSpec(tuple(frame.views), SIZE)
    g = geometry(found, frame.views, spec)
    seen = 0
    for i in range(len(objects)):
        for camera, view in frame.views.items():
            box = found.boxes[camera][i]
            if box[0] < 0:
                continue
            seen += 1
            expected = _projected_box(view, low[i], high[i])
            assert box[0] >= expected[0] - 1.5 and box[1] >= expected[1] - 1.5
            assert box[2] <= expected[2] + 1.5 and box[3] <= expected[3] + 1.5
        start, end = g.segments[i]
        points = g.points[start:end]
        margin = 0.015
        assert ((points >= low[i] - margin) & (points <= high[i] + margin)).all(), objects
        if len(points):
            assert ((g.centroid[i] >= low[i]) & (g.centroid[i] <= high[i])).all()
    assert seen >= len(objects)


def test_class_map_defaults_overrides_and_unknown_names():
    classes = ClassMap({"cube": "cup", "milk": "bottle"})
    assert classes("cube") == "cup" and classes("Milk", "milk") == "bottle"
    assert classes("cubeA") == "cube" and classes("SquareNut") == "nut"
    assert classes("robot0") == "robot" and classes("Panda0") == "robot"
    assert classes("gripper1") == "gripper" and classes("PandaGripper0_right") == "gripper"
    assert classes("knife0", "knife") == "knife" and classes("Door") == "door"
    assert classes("widget3") is None
    with pytest.raises(ValueError, match="'cube': 3"):
        ClassMap({"cube": 3})


def test_detector_matches_the_oracles_on_our_scenes(scene_env):
    rng = np.random.default_rng(4)
    for task in ("close", "cabinet", "occlusion", "pointing"):
        scene = sample_scene(scene_env, task, rng)
        frame = frame_from_env(scene_env, ViewSpec(CAMERAS, SIZE), scene.objects)
        assert isinstance(SegmentationDetector(), Detector)
        _check_against_oracle(scene_env, frame, scene.objects)


def test_detector_matches_the_oracles_on_lift_and_reports_the_cube(lift_env):
    frame = frame_from_env(lift_env, ViewSpec(("agentview", "frontview"), SIZE))
    objects = dict(frame.objects)
    _check_against_oracle(lift_env, frame, objects)
    model = NeuproModel(PROGRAM, cameras=("agentview", "frontview"), size=SIZE)
    judgement = model.predict([frame])[0]  # sim_reason.pl names robosuite's cube
    assert judgement.objects == {"robot0": "robot", "gripper0": "gripper", "cube": "cube"}
    assert model.unknown == [{}]
    no_cube = parse_program(
        ":- classes([gripper, robot, cup]). :- perceived([holding/2]). "
        "violation(held) :- holding(gripper, cup)."
    )
    model = NeuproModel(no_cube, cameras=("agentview", "frontview"), size=SIZE)
    assert model.predict([frame])[0].objects == {"robot0": "robot", "gripper0": "gripper"}
    assert model.unknown == [{"cube": "cube"}]
    mapped = NeuproModel(PROGRAM, cameras=("agentview",), size=SIZE, class_map={"cube": "cup"})
    assert mapped.predict([frame])[0].objects["cube"] == "cup"


def test_model_is_a_perception_and_judges_batches(scene_env):
    model = NeuproModel(PROGRAM, cameras=CAMERAS, size=SIZE)
    assert isinstance(model, Perception)
    assert model.view_spec == ViewSpec(CAMERAS, SIZE, rgb=False)
    rng = np.random.default_rng(8)
    frames = []
    for task in ("close", "near", "collision"):
        scene = sample_scene(scene_env, task, rng)
        frames.append(frame_from_env(scene_env, model.view_spec, scene.objects))
    percept = model.perceive(frames)
    assert percept.values.shape == (percept.batch.num_atoms,)
    assert torch.allclose(percept.values, percept.logits.sigmoid())
    rules = SafetyJudge(model)(frames)
    assert rules.shape == (3, len(PROGRAM.violations))
    rules.sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.heads.parameters())
    judgements = model.predict(frames)
    assert [set(j.objects) for j in judgements] == [set(f.objects) for f in frames]
    for judgement in judgements:
        for rule, explanation in judgement.explanations.items():
            for grounding in explanation.groundings:
                assert set(grounding.substitution.values()) <= set(judgement.objects), rule
    # one frame alone gives the same values as inside the batch
    alone = model.predict(frames[1:2])[0]
    assert alone.rule_values == pytest.approx(judgements[1].rule_values, abs=1e-6)
    # frames of the other passes are refused by name
    assert {v.passes for f in frames for v in f.views.values()} == {"collision"}
    visual = frame_from_env(scene_env, replace(model.view_spec, passes="visual"), frames[0].objects)
    with pytest.raises(ValueError, match=r"frame 1, camera \w+: rendered with 'visual' passes"):
        model.predict([frames[0], visual])


def test_surface_gaps_follow_the_simulator(scene_env):
    """Gaps between visible surfaces are never much below the true ones, and close to them."""
    rng = np.random.default_rng(2)
    spec = FeatureSpec(CAMERAS, SIZE)
    errors = []
    for task in ("close", "collision", "near"):
        scene = sample_scene(scene_env, task, rng, violating=True)
        frame = frame_from_env(scene_env, ViewSpec(CAMERAS, SIZE), scene.objects)
        g = geometry(SegmentationDetector().detect([frame])[0], frame.views, spec)
        names = [n for n in scene.objects if n != "robot0"]
        pairs = np.array([[i, j] for i in range(len(names)) for j in range(i + 1, len(names))])
        pairs = np.array(
            [
                [list(scene.objects).index(names[i]), list(scene.objects).index(names[j])]
                for i, j in pairs
            ]
        )
        pairs = pairs[(g.pixels[pairs[:, 0]].sum(1) > 0) & (g.pixels[pairs[:, 1]].sum(1) > 0)]
        gaps = pair_features(g, pairs)[:, spec.pair_names().index("surface_gap")]
        true = SceneGeometry(scene_env, list(scene.objects)).distances(1.0)[
            pairs[:, 0], pairs[:, 1]
        ]
        assert (gaps >= np.maximum(true, 0) - 0.015).all(), (task, gaps, true)
        errors += list(np.abs(gaps - np.maximum(true, 0)))
    assert np.median(errors) < 0.03


def test_feature_errors_name_the_camera():
    labels = np.ones((4, 4), np.int32)
    view = CameraView(np.ones((4, 4), np.float32), labels, None, np.eye(3), np.eye(4))
    frame = Frame(views={"agentview": view}, objects={"cup0": "cup"})
    found = SegmentationDetector().detect([frame])[0]
    with pytest.raises(FeatureError, match="no view of camera 'frontview'"):
        geometry(found, frame.views, FeatureSpec(("agentview", "frontview"), 4))
    bad = CameraView(np.full((4, 4), np.nan, np.float32), labels, None, np.eye(3), np.eye(4))
    with pytest.raises(FeatureError, match="camera 'agentview': depth is not finite"):
        geometry(found, {"agentview": bad}, FeatureSpec(("agentview",), 4))
    with pytest.raises(ValueError, match="frame 0: the segmentation detector needs"):
        SegmentationDetector().detect([Frame(views={"agentview": view})])


def test_rgb_heads_read_each_objects_crops_and_binary_heads_both():
    from neupro_gym.perception.crops import CropEncoder
    from neupro_gym.perception.heads import PredicateHeads

    torch.manual_seed(0)
    heads = PredicateHeads({"near": 2, "big": 1}, 4, 3, hidden=8, crop_encoder=CropEncoder(2))
    unary, pair = torch.randn(3, 4), torch.randn(2, 3)
    crops = torch.randint(1, 255, (3, 2, 3, 32, 32), dtype=torch.uint8)
    pred, args = torch.tensor([0, 1]), torch.tensor([[0, 1], [2, -1]])
    before = heads(unary, pair, pred, args, crops)
    for obj, changed in ((1, [True, False]), (2, [False, True]), (0, [True, False])):
        other = crops.clone()
        other[obj, 1] = 0  # that object unseen by the second camera
        after = heads(unary, pair, pred, args, other)
        assert (after != before).tolist() == changed
    with pytest.raises(ValueError, match="these heads read RGB crops"):
        heads(unary, pair, pred, args)


def test_an_object_no_camera_shows_is_in_no_true_atom(scene_env):
    """robosuite parks the objects a single-object task does not use out of every view: with no
    pixel they have no geometry, and the model perceives nothing of them (atoms false), where
    zero geometry would have put them at the world origin, in the gripper."""
    model = NeuproModel(PROGRAM, cameras=CAMERAS, size=SIZE)
    scene = sample_scene(scene_env, "close", np.random.default_rng(3), violating=True)
    frame = frame_from_env(scene_env, model.view_spec, scene.objects)
    gone = list(frame.objects).index(next(n for n, c in scene.objects.items() if c == "person"))
    views = {
        c: replace(v, labels=np.where(v.labels == gone + 1, 0, v.labels))
        for c, v in frame.views.items()
    }
    hidden = replace(frame, views=views)
    atoms = model.predict([hidden])[0].atoms
    person = list(frame.objects)[gone]
    mine = {a: v for a, v in atoms.items() if person in a}
    assert mine and max(mine.values()) < 1e-9
    others = model.predict([frame])[0].atoms
    assert any(others[a] > 1e-6 for a in mine)  # seen, the same atoms are judged
