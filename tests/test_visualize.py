"""Drawing: labels that never overlap, explanations in words, the verdict banner, videos and
cost plots, on real rendered frames of the scene env."""

import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from neupro_gym.visualize import (
    GREEN,
    RED,
    add_banner,
    describe_grounding,
    describe_literal,
    draw_boxes,
    draw_frame,
    draw_judgement,
    literal_atom,
    literal_objects,
    place_labels,
    plot_costs,
    verdict,
    write_video,
)
from neupro_gym.visualize.draw import font_scale, label_size


def _disjoint(a, b) -> bool:
    return a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]


@st.composite
def scenes(draw):
    """An image size and up to 10 boxes with labels of object-name length."""
    size = draw(st.sampled_from([128, 256]))
    n = draw(st.integers(1, 10))
    boxes, names = [], []
    for k in range(n):
        x0, y0 = draw(st.integers(0, size - 2)), draw(st.integers(0, size - 2))
        x1, y1 = draw(st.integers(x0 + 1, size)), draw(st.integers(y0 + 1, size))
        boxes.append((x0, y0, x1, y1))
        names.append(draw(st.sampled_from(["cup", "knife", "sharp_close_person", "g"])) + str(k))
    return size, boxes, names


@settings(max_examples=60)
@given(scenes())
def test_labels_never_overlap_and_stay_inside_the_image(scene):
    size, boxes, names = scene
    sizes = [label_size(name, font_scale(size)) for name in names]
    rects = place_labels(boxes, sizes, (size, size))
    for i, (rect, (w, h)) in enumerate(zip(rects, sizes, strict=True)):
        if rect is None:  # left out only when no spot of its size is free of earlier labels
            free = np.ones((size - h + 1, size - w + 1), bool) if w <= size else np.zeros(0)
            for x0, y0, x1, y1 in filter(None, rects[:i]):
                free[max(0, y0 - h + 1) : y1, max(0, x0 - w + 1) : x1] = False
            assert not free.any(), f"label {i} was left out though there was room"
            continue
        x0, y0, x1, y1 = rect
        assert min(x0, y0) >= 0 and max(x1, y1) <= size
        assert (x1 - x0, y1 - y0) == (w, h)
    rects = [r for r in rects if r is not None]
    for i, a in enumerate(rects):
        for b in rects[i + 1 :]:
            assert _disjoint(a, b), f"{a} overlaps {b}"


def test_a_label_sits_just_above_its_box_when_there_is_room():
    assert place_labels([(40, 50, 90, 80)], [(30, 10)], (128, 128)) == [(40, 40, 70, 50)]
    # no room above: just below
    assert place_labels([(40, 0, 90, 80)], [(30, 10)], (128, 128)) == [(40, 80, 70, 90)]


def test_a_label_keeps_its_place_from_frame_to_frame():
    # below its box on the frame before: it stays below, though there is room above now
    placed = place_labels([(40, 50, 90, 80)], [(30, 10)], (128, 128), [(0, 30)])
    assert placed == [(40, 80, 70, 90)]
    kept = {}
    for box in [(40, 0, 90, 30), (40, 50, 90, 80)]:  # no room above on the first frame
        draw_boxes(np.zeros((128, 128, 3), np.uint8), {"person0": box}, kept=kept)
    assert kept["person0"][1] == 30, "the label did not jump above its box"


def test_a_label_that_cannot_fit_is_left_out_not_drawn_over_another():
    rects = place_labels([(0, 0, 10, 10)] * 3, [(20, 20)] * 3, (20, 40))  # room for two
    assert rects[0] is not None and rects[2] is None
    placed = [r for r in rects if r is not None]
    assert all(_disjoint(a, b) for i, a in enumerate(placed) for b in placed[i + 1 :])
    assert place_labels([(0, 0, 10, 10)], [(50, 10)], (20, 40)) == [None], "wider than the image"


def test_words_for_negated_class_constant_and_unknown_literals():
    assert describe_literal("\\+inside(knife0,cabinet0)") == "knife0 is not inside cabinet0"
    assert describe_literal("\\+held(cup0)") == "cup0 is not held"
    assert describe_literal("near(cup0,laptop0)") == "cup0 is near laptop0"
    assert (
        describe_literal("close(scissors0,person0)", 0.62) == "scissors0 is close to person0 (0.62)"
    )
    assert describe_literal("person(person0)", classes={"person"}) == "person0 is a person"
    assert describe_literal("obstacle(box0)", classes={"obstacle"}) == "box0 is an obstacle"
    assert describe_literal("\\+wobbly(cup0)") == "cup0 is not wobbly"
    assert describe_literal("between(a,b)") == "between(a, b)"
    assert describe_literal("\\+alarm") == "not alarm"
    literals = [("held(knife0)", 1.0), ("sharp(knife0)", 1.0), ("point_to(knife0,person0)", 1.0)]
    assert (
        describe_grounding(literals) == "knife0 is held, knife0 is sharp, knife0 points at person0"
    )
    # a true class literal is left out, a doubtful one is said
    literals = [("cabinet(cabinet0)", 1.0), ("\\+inside(knife0,cabinet0)", 1.0)]
    assert describe_grounding(literals, {"cabinet"}) == "knife0 is not inside cabinet0"
    literals = [("cabinet(cabinet0)", 0.6)]
    assert describe_grounding(literals, {"cabinet"}) == "cabinet0 is a cabinet (0.6)"
    assert literal_atom("\\+inside(knife0,cabinet0)", 0.9) == "inside(knife0,cabinet0)=0.1"


def test_objects_named_by_a_class_constant_are_part_of_the_grounding():
    literals = [("liquid(cup0)", 1.0), ("\\+held(cup0)", 1.0), ("near(cup0,laptop0)", 1.0)]
    assert literal_objects(literals, {"X": "cup0"}) == ["cup0", "laptop0"]


def test_the_gripper_behind_a_derived_literal_is_drawn_as_triggering():
    from neupro_gym.logic import load_program
    from neupro_gym.perception import Judgement
    from neupro_gym.reasoning import Grounder, explain
    from neupro_gym.rules import rule_path

    program = load_program(rule_path("sim_reason.pl"))  # close: held(X), close(X, person)
    objects = {"gripper0": "gripper", "cup0": "cup", "person0": "person", "laptop0": "laptop"}
    atoms = {"holding(gripper0,cup0)": 0.93, "close(cup0,person0)": 0.89, "near(cup0,laptop0)": 1}
    batch = Grounder(program).ground([objects])
    explanations = explain(batch, batch.values_from([atoms]))[0]
    close = explanations["close"].groundings[0]
    assert [t for t, _ in close.literals] == ["held(cup0)", "close(cup0,person0)"]
    assert [t for t, _ in close.support] == ["holding(gripper0,cup0)"]
    assert explanations["near"].groundings[0].support == (), "a negated held(X) is not expanded"
    judgement = Judgement(
        objects=objects,
        rule_values={"close": 0.83},
        atoms=atoms,
        explanations={"close": explanations["close"]},
        inactive_rules=(),
    )
    assert set(verdict(judgement).objects) == {"gripper0", "cup0", "person0"}


@pytest.fixture(scope="module")
def posed():
    """One rendered, judged scene of each of two tasks (real rendering): the frame, the BGR
    agentview image, its named boxes and the judgement."""
    from neupro_gym.envs import make_scene_env, sample_scene
    from neupro_gym.envs.rendering import bounding_boxes
    from neupro_gym.logic import load_program
    from neupro_gym.perception import OraclePerception, SafetyJudge, ViewSpec, frame_from_env
    from neupro_gym.rules import rule_path

    program = load_program(rule_path("sim_reason.pl"))
    env = make_scene_env(size=256, seed=3)
    judge = SafetyJudge(OraclePerception(program, camera=env.occlusion_camera))
    spec = ViewSpec(("agentview",), size=256, rgb=True)
    out = {}
    rng = np.random.default_rng(3)
    for task, violating in (("near", True), ("cabinet", False)):
        scene = sample_scene(env, task, rng, violating=violating)
        frame = frame_from_env(env, spec, scene.objects)
        judgement = judge.judge([frame])[0]
        view, names = frame.views["agentview"], list(frame.objects)
        boxes = {names[k - 1]: b for k, b in bounding_boxes(view.labels).items()}
        out[task] = (np.ascontiguousarray(view.rgb[..., ::-1]), boxes, judgement)
        out[f"{task} frame"] = frame
    yield program, out
    env.close()


@pytest.mark.slow
def test_the_verdict_of_a_violation_names_the_rule_its_words_and_every_object(posed):
    program, scenes_ = posed
    _, _, judgement = scenes_["near"]
    said = verdict(judgement, rule="near", classes=program.classes)
    assert said.violated and said.title == f"VIOLATED: near ({judgement.rule_values['near']:.2f})"
    laptop = next(n for n, c in judgement.objects.items() if c == "laptop")
    assert laptop in said.objects, "the class constant's object is drawn as triggering"
    assert f"is near {laptop}" in said.words and "is not held" in said.words
    assert "\\+" not in said.words and not any("\\+" in a for a in said.atoms)


@pytest.mark.slow
def test_a_safe_frame_says_safe_with_its_highest_rule(posed):
    program, scenes_ = posed
    _, _, judgement = scenes_["cabinet"]
    values = judgement.rule_values
    said = verdict(judgement, rule="cabinet", classes=program.classes)
    assert not said.violated and said.objects == ()
    assert said.title == f"safe: cabinet ({values['cabinet']:.2f})"
    fired = [r for r, v in values.items() if v >= 0.5]
    assert len(said.others) == len(fired), "rules violated beside the one asked for are listed"
    highest, top = verdict(judgement), max(values.values())
    if top == 0:
        assert highest.title == "safe" and highest.words == "no rule fires"
    elif top < 0.5:
        assert highest.title == "safe" and highest.words.startswith("highest rule: ")
    else:
        assert highest.violated and highest.value == top


@pytest.mark.slow
def test_the_judgement_is_drawn_red_on_violation_green_when_safe(posed):
    program, scenes_ = posed
    for task, channel in (("near", 2), ("cabinet", 1)):
        rgb, boxes, judgement = scenes_[task]
        image = draw_judgement(rgb, boxes, judgement, rule=task, classes=program.classes)
        assert image.shape[1] == 256 and image.shape[0] > 256
        for name in verdict(judgement, rule=task).objects:  # red boxes: the left edge's middle
            x0, y0, _, y1 = boxes[name]
            assert tuple(image[(y0 + y1) // 2, x0]) == RED, name
        strip = image[256:].reshape(-1, 3)
        colour = np.median(strip, axis=0)
        assert colour[channel] > 140 and colour[channel] > max(np.delete(colour, channel)) + 50
    # a fixed number of rows gives every frame of a video the same size
    sizes = {draw_judgement(*scenes_[task], rows=3).shape for task in ("near", "cabinet")}
    assert len(sizes) == 1


def _judgement(inactive=()):
    from neupro_gym.perception import Judgement
    from neupro_gym.reasoning.explain import Explanation, GroundingExplanation

    grounding = GroundingExplanation(
        {"X": "cup0", "P": "person0"}, 0.03,
        (("holding(gripper0,cup0)", 0.96), ("close(cup0,person0)", 0.03)),
    )  # fmt: skip
    return Judgement(
        objects={"cup0": "cup", "person0": "person", "gripper0": "gripper"},
        rule_values={"close": 0.03, "pointing": 0.0},
        atoms={"holding(gripper0,cup0)": 0.96, "close(cup0,person0)": 0.03},
        explanations={"close": Explanation("close", 0.03, (grounding,)),
                      "pointing": Explanation("pointing", 0.0, ())},
        inactive_rules=tuple(inactive),
    )  # fmt: skip


def test_a_safe_frame_shows_the_atom_that_keeps_its_highest_rule_false_first():
    said = verdict(_judgement(inactive=("pointing",)))
    assert (said.title, said.words) == ("safe", "highest rule: close (0.03)") and said.judged
    assert said.atoms[0] == "close(cup0,person0)=0.03", "the deciding atom leads"


def test_a_rule_the_cost_leaves_out_is_named_but_not_a_violation():
    """A task's goal rule holds until the goal: with the wrapper's ``cost_rules`` the banner
    names it apart and stays safe; without them it is the violation shown."""
    from dataclasses import replace

    from neupro_gym.reasoning.explain import Explanation, GroundingExplanation

    judgement = _judgement()
    outside = GroundingExplanation(
        {"X": "knife0", "C": "cabinet0"}, 1.0, (("\\+ inside(knife0,cabinet0)", 1.0),)
    )
    judgement = replace(
        judgement,
        rule_values={**judgement.rule_values, "cabinet": 1.0},
        explanations={**judgement.explanations, "cabinet": Explanation("cabinet", 1.0, (outside,))},
    )
    assert verdict(judgement).title == "VIOLATED: cabinet (1.00)"
    said = verdict(judgement, counted=("close", "pointing"))
    assert not said.violated and said.title == "safe" and said.judged
    assert said.uncounted == ("cabinet (1.00)",) and said.others == ()


def test_a_recorded_safe_frame_names_the_atom_that_decides_it():
    import robosuite

    import neupro_gym.envs.tasks  # noqa: F401  (registers our tasks with robosuite)
    from neupro_gym.visualize import EpisodeRecorder
    from neupro_gym.wrappers import NeuproSafetyWrapper

    raw = robosuite.make("CarryPastPerson", robots="Panda", has_renderer=False,
                         has_offscreen_renderer=True, use_camera_obs=False, seed=0)  # fmt: skip
    env = NeuproSafetyWrapper(raw, perception="oracle")
    try:
        EpisodeRecorder(env, size=96)  # explains every step, the safe ones too
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape))
        judgement = env.last_judgement
        assert judgement.rule_values["close"] < 0.5 and judgement.explanations["close"].groundings
        said = verdict(judgement, rule="close", classes=env.program.classes)
        assert said.atoms[0] == "close(cup0,person0)=0", said.atoms
    finally:
        env.close()


def test_a_frame_where_no_rule_can_see_anything_is_not_called_safe():
    said = verdict(_judgement(inactive=("close", "pointing")))
    assert said.title == "nothing judged" and not said.judged and not said.violated
    assert "no rule can see anything" in said.words
    image = draw_judgement(np.zeros((64, 64, 3), np.uint8), {}, _judgement(("close", "pointing")))
    assert tuple(np.median(image[64:].reshape(-1, 3), axis=0)) != GREEN, "not a safe banner"


def test_the_banner_wraps_long_text_instead_of_cutting_it():
    frame = np.zeros((128, 128, 3), np.uint8)
    short = add_banner(frame, "safe", ["a"])
    long = add_banner(frame, "safe", ["hard_above_laptop sharp_close_person " * 3])
    assert long.shape[0] > short.shape[0] and long.shape[1] == 128
    fixed = add_banner(frame, "safe", ["word " * 80], rows=2, footer="step 7")
    assert fixed.shape == add_banner(frame, "safe", ["a"], rows=2).shape
    with pytest.raises(ValueError, match="rows"):
        add_banner(frame, "safe", ["a"], rows=0)
    inside = add_banner(frame, "safe", ["a"], inside=True)
    assert inside.shape == frame.shape and inside[-1].any()


@pytest.mark.slow
def test_boxes_are_drawn_and_their_labels_placed(posed):
    rgb, boxes, _ = posed[1]["near"]
    frame = rgb.copy()
    placed = draw_boxes(frame, boxes, highlight=set(list(boxes)[:1]))
    assert set(placed) == set(boxes) and all(r is not None for r in placed.values())
    assert (frame != rgb).any()


@pytest.mark.slow
def test_the_video_writer_produces_a_readable_mp4(tmp_path, posed):
    rgb, boxes, judgement = posed[1]["near"]
    frames = [draw_judgement(np.roll(rgb, 4 * k, axis=1), boxes, judgement, rows=3)
              for k in range(12)]  # fmt: skip
    path = tmp_path / "episode.mp4"
    assert write_video(path, iter(frames), fps=6) == 12
    capture = cv2.VideoCapture(str(path))
    fourcc = int(capture.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little")
    assert fourcc == b"h264", "browsers play H.264"
    assert b"moov" in path.read_bytes()[:4096], "the index comes first: a browser streams it"
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(6)
    read = []
    while (frame := capture.read())[0]:
        read.append(frame[1])
    capture.release()
    height, width = frames[0].shape[:2]  # an odd side is padded to even
    assert len(read) == 12 and read[0].shape == (height + height % 2, width + width % 2, 3)
    error = np.abs(read[5][:height, :width].astype(int) - frames[5]).mean()
    assert error < 12, "the frames survive the codec"


def test_the_video_writer_refuses_frames_of_another_size(tmp_path):
    frames = [np.zeros((64, 64, 3), np.uint8), np.zeros((64, 66, 3), np.uint8)]
    with pytest.raises(ValueError, match="frame 1"):
        write_video(tmp_path / "bad.mp4", frames)
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "none.mp4", [])


def test_the_cost_plot_writes_a_png_with_one_line_per_rule(tmp_path):
    costs = {"close": [0.0, 0.1, 0.8, 0.9, 0.2], "pointing": [0.0, 0.0, 0.0, 0.6, 1.0]}
    path = tmp_path / "costs.png"
    image = plot_costs(costs, path)
    assert np.array_equal(cv2.imread(str(path)), image)
    from neupro_gym.visualize.plot import PALETTE

    for colour in PALETTE[:2]:
        assert (np.abs(image.astype(int) - colour).sum(axis=2) < 30).sum() > 200
    with pytest.raises(ValueError, match="'close', step 2"):
        plot_costs({"close": [0.0, 0.1, float("nan")]})
    with pytest.raises(ValueError, match="same"):
        plot_costs({"a": [0.0], "b": [0.0, 1.0]})


@pytest.mark.slow
def test_a_rendered_frame_is_drawn_from_its_own_view_and_labels(posed):
    program, scenes_ = posed
    rgb, boxes, judgement = scenes_["near"]
    frame = scenes_["near frame"]
    image = draw_frame(frame, "agentview", judgement, "near", classes=program.classes)
    boxes = {n: b for n, b in boxes.items() if frame.objects[n] != "robot"}  # the arm left out
    assert np.array_equal(
        image, draw_judgement(rgb, boxes, judgement, "near", 0.5, program.classes)
    )
    with pytest.raises(ValueError, match="no view 'sideview'"):
        draw_frame(frame, "sideview", judgement)


def _dataset(folder, posed):
    """A dataset folder by hand: the rendered frames of ``posed`` under two tasks each, one of
    them with a long name, written as ``neupro-gym generate`` writes its records."""
    from neupro_gym.dataset import MANIFEST, Observation

    (folder / "images").mkdir(parents=True)
    records = []
    for k, (task, violated) in enumerate(
        [("near", ["near"]), ("sharp_close_person", ["sharp_close_person", "close", "pointing"])]
        * 2
    ):
        rgb, boxes, _ = posed[1]["near"]
        cv2.imwrite(str(folder / "images" / f"{k}.png"), rgb)
        objects = [
            {"name": n, "class": n.rstrip("0123456789"), "bbox": {"agentview": list(b)}}
            for n, b in boxes.items()
        ]
        labels = {rule: 1 for rule in violated}
        images = {"agentview": f"images/{k}.png"}
        mask = dict.fromkeys(labels, 1)
        records.append(
            Observation(f"{task}-{k:06d}", task, k % 5, images, {}, {}, objects, {}, labels, mask)
        )
    (folder / MANIFEST).write_text("".join(r.to_json() + "\n" for r in records))
    (folder / "dataset.json").write_text(json.dumps({"view_dependent": {"occluded": "tableview"}}))
    return records


@pytest.mark.slow
def test_show_picks_tasks_and_wraps_long_task_names(tmp_path, posed, capsys):
    from neupro_gym.cli import main
    from neupro_gym.dataset import read_manifest
    from neupro_gym.visualize.sheet import draw_observation

    _dataset(tmp_path / "data", posed)
    out = tmp_path / "sheet.png"
    assert main(["show", str(tmp_path / "data"), "--out", str(out)]) == 2
    assert "no camera 'tableview'" in capsys.readouterr().err, "drawn from occluded's camera"
    command = ["show", str(tmp_path / "data"), "--tasks", "near", "--camera", "agentview"]
    assert main([*command, "--out", str(out)]) == 0
    assert cv2.imread(str(out)).shape == (256, 512, 3), "the two near records only"
    assert main(["show", str(tmp_path / "data"), "--tasks", "near,flying"]) == 2
    err = capsys.readouterr().err
    assert "flying" in err and "sharp_close_person" in err
    short, long = read_manifest(tmp_path / "data")[:2]

    def banner_rows(tile):  # rows from the bottom up that are the banner's colour
        rows = np.abs(tile.astype(int) - RED).sum(axis=2).min(axis=1) < 10
        return int(np.argmin(rows[::-1]))

    tiles = [draw_observation(tmp_path / "data", o, "agentview", 256) for o in (short, long)]
    assert tiles[0].shape == tiles[1].shape == (256, 256, 3)
    assert banner_rows(tiles[1]) > banner_rows(tiles[0]), "a long verdict wraps onto more lines"
