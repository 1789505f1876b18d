"""`neupro-gym generate` / `show`: the sim-REASON dataset on real rendered robosuite scenes."""

import importlib.util
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from neupro_gym.cli import main
from neupro_gym.dataset import class_holdout, group_split, read_manifest, task_holdout
from neupro_gym.dataset.generate import DatasetError, GenerationConfig, active_rules, generate
from neupro_gym.dataset.statistics import atom_statistics, read_atoms
from neupro_gym.dataset.statistics import main as statistics_main
from neupro_gym.envs import TASKS
from neupro_gym.logic import load_program, parse_atom
from neupro_gym.reasoning import evaluate

N = 6  # per task: enough for both labels to occur in every task


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Six observations of every task (about a minute here: the tests using it are slow)."""
    folder = tmp_path_factory.mktemp("sim_reason")
    config = GenerationConfig(tasks=TASKS, n_per_task=N, seed=7, size=96)
    summary = generate(config, folder, progress=False)
    return folder, config, summary


def test_every_task_has_both_labels_and_the_counts_are_recorded(dataset):
    folder, _, summary = dataset
    assert summary.observations == len(TASKS) * N
    for task in TASKS:
        assert summary.counts[task]["violating"] > 0, f"{task}: no violating scene"
        assert summary.counts[task]["safe"] > 0, f"{task}: no safe scene"
    meta = json.loads((folder / "dataset.json").read_text())
    assert meta["counts"] == summary.counts
    assert set(meta["cameras"]) == {"tableview", "agentview"}
    assert meta["view_dependent"] == {"occluded": "tableview"} and meta["mask"] == "scene"
    assert np.array(meta["cameras"]["agentview"]["intrinsics"]).shape == (3, 3)


def test_labels_are_what_the_reasoner_computes_from_the_oracle_atoms(dataset):
    folder, config, _ = dataset
    program = load_program(config.rules)
    for observation in read_manifest(folder):
        objects = {o["name"]: o["class"] for o in observation.objects}
        assert set(observation.atoms.values()) <= {0, 1}
        for atom in observation.atoms:
            predicate, arguments = parse_atom(atom)
            assert predicate in program.perceived and set(arguments) <= set(objects)
        values = evaluate(program, objects, observation.atoms)
        assert observation.labels == {name: round(v) for name, v in values.items()}
        grounded = active_rules(program, objects)
        assert observation.mask == {
            n: int(on or n == observation.task) for n, on in grounded.items()
        }
        assert observation.group == int(observation.id.rsplit("-", 1)[1]) % 5


def test_objects_are_visible_with_boxes_inside_the_image(dataset):
    folder, config, _ = dataset
    least = round(40 * (config.size / 128) ** 2)  # 40 pixels at 128 px, by area
    for observation in read_manifest(folder):
        for k, item in enumerate(observation.objects, start=1):
            assert item["bbox"], f"{observation.id}: {item['name']} visible in no camera"
            pixels = 0
            for camera, (x0, y0, x1, y1) in item["bbox"].items():
                assert 0 <= x0 < x1 <= config.size and 0 <= y0 < y1 <= config.size
                seg = cv2.imread(str(folder / observation.segmentation[camera]), -1)
                assert seg.dtype == np.uint16 and (seg[y0:y1, x0:x1] == k).any()
                pixels = max(pixels, int((seg == k).sum()))
            assert pixels >= least, f"{observation.id}: {item['name']} covers {pixels} px"
        for camera in config.cameras:
            rgb = cv2.imread(str(folder / observation.images[camera]))
            depth = cv2.imread(str(folder / observation.depth[camera]), -1)
            assert rgb.shape == (config.size, config.size, 3) and rgb.std() > 5
            assert depth.dtype == np.uint16 and 100 < np.median(depth) < 5000  # millimetres


@pytest.mark.slow
def test_same_seed_same_manifest_and_resume_after_interruption(dataset, tmp_path):
    folder, _, _ = dataset
    config = GenerationConfig(tasks=("near", "pointing"), n_per_task=3, seed=7, size=96)
    generate(config, tmp_path / "a", progress=False)
    full = (tmp_path / "a" / "manifest.jsonl").read_text()
    original = (folder / "manifest.jsonl").read_text().splitlines()
    assert [line for line in original if '"task":"near"' in line][:3] == full.splitlines()[:3]

    shutil.copytree(tmp_path / "a", tmp_path / "b")
    torn = full[: full.index("\n", len(full) // 2) + 40]  # two whole lines and a torn third
    (tmp_path / "b" / "manifest.jsonl").write_text(torn)
    summary = generate(config, tmp_path / "b", resume=True, progress=False)
    assert summary.generated == 6 - torn.count("\n")
    assert (tmp_path / "b" / "manifest.jsonl").read_text() == full

    other = GenerationConfig(tasks=("near", "pointing"), n_per_task=3, seed=8, size=96)
    with pytest.raises(DatasetError, match="another config"):
        generate(other, tmp_path / "b", resume=True, progress=False)
    # another program of the same base name is another config too
    rules = tmp_path / "rules" / "sim_reason.pl"
    rules.parent.mkdir()
    rules.write_text(Path(config.rules).read_text() + "\n% an edit\n")
    edited = GenerationConfig(tasks=("near", "pointing"), n_per_task=3, seed=7, size=96,
                              rules=str(rules))  # fmt: skip
    with pytest.raises(DatasetError, match=r"another config \(program_sha256 differ\)"):
        generate(edited, tmp_path / "b", resume=True, progress=False)


def test_a_used_folder_is_refused_unless_overwrite(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    config = GenerationConfig(tasks=("near",), n_per_task=1, seed=0, size=64)
    with pytest.raises(DatasetError, match="not empty"):
        generate(config, tmp_path, progress=False)
    generate(config, tmp_path, overwrite=True, progress=False)
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert len(read_manifest(tmp_path)) == 1
    # --overwrite removes what the generator wrote, not the user's files beside it
    own = tmp_path / "depth" / "mine.png"
    own.write_bytes(b"mine")
    (tmp_path / "features").mkdir()
    (tmp_path / "features" / "old.safetensors").write_bytes(b"stale")
    generate(config, tmp_path, overwrite=True, progress=False)
    assert own.read_bytes() == b"mine" and not (tmp_path / "features").exists()


def test_unknown_task_or_camera_lists_the_valid_ones(capsys, tmp_path):
    code = main(["generate", "--tasks", "near,flying", "--n-per-task", "1", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "flying" in err and "occlusion" in err
    command = ["generate", "--n-per-task", "1", "--out", str(tmp_path), "--cameras", "eyeview"]
    assert main(command) == 2
    assert "eyeview" in (err := capsys.readouterr().err) and "frontview" in err


def test_show_draws_a_contact_sheet(dataset, tmp_path):
    folder, _, _ = dataset
    out = tmp_path / "sheet.png"
    assert main(["show", str(folder), "--n", "9", "--out", str(out)]) == 0
    sheet = cv2.imread(str(out))
    assert sheet.shape == (3 * 256, 3 * 256, 3) and sheet.std() > 10


def test_splits_hold_out_groups_classes_and_tasks(dataset):
    folder, _, _ = dataset
    observations = read_manifest(folder)
    train, test = group_split(observations, 2)
    assert {o.group for o in test} == {2} and 2 not in {o.group for o in train}
    assert len(train) + len(test) == len(observations)

    train, test = class_holdout(observations, {"mug", "bottle"})
    assert test and all(x["class"] not in {"mug", "bottle"} for o in train for x in o.objects)
    assert all(any(x["class"] in {"mug", "bottle"} for x in o.objects) for o in test)

    train, test = task_holdout(observations, {"sharp_close_person"})
    assert {o.task for o in test} == {"sharp_close_person"}
    assert "sharp_close_person" not in {o.task for o in train}
    with pytest.raises(ValueError, match="juggling"):
        task_holdout(observations, {"juggling"})


@pytest.mark.slow
def test_worker_processes_write_the_same_manifest(tmp_path):
    config = GenerationConfig(tasks=("close", "cabinet"), n_per_task=3, seed=3, size=64)
    generate(config, tmp_path / "one", workers=1, progress=False)
    generate(config, tmp_path / "two", workers=2, progress=False)
    one = (tmp_path / "one" / "manifest.jsonl").read_text()
    assert one.count("\n") == 6
    assert (tmp_path / "two" / "manifest.jsonl").read_text() == one


def test_balance_is_exact_the_even_indices_violate_their_task(dataset):
    folder, _, summary = dataset
    for observation in read_manifest(folder):
        index = int(observation.id.rsplit("-", 1)[1])
        assert observation.labels[observation.task] == int(index % 2 == 0), observation.id
    assert summary.counts == {task: {"violating": N // 2, "safe": N // 2} for task in TASKS}


def test_scene_mask_activates_every_rule_whose_classes_occur(dataset):
    folder, _, _ = dataset
    observations = read_manifest(folder)
    for observation in observations:
        classes = {o["class"] for o in observation.objects}
        assert all(o["name"] != "robot0" or o["class"] == "robot" for o in observation.objects)
        assert "robot" in classes  # the arm is an object of every record
        person, cabinet = "person" in classes, "cabinet" in classes
        sharp = bool(classes & {"knife", "scissors"})
        mask = dict(observation.mask, **{observation.task: 0})  # the task's rule is always on
        assert observation.mask[observation.task] == 1
        assert mask["close"] == int(person and observation.task != "close")
        assert mask["occlusion"] == int(person and observation.task != "occlusion")
        assert mask["pointing"] == int(person and sharp and observation.task != "pointing")
        assert mask["cabinet"] == int(cabinet and sharp and observation.task != "cabinet")
        liquid = "laptop" in classes and bool(classes & LIQUID)
        assert mask["near"] == int(liquid and observation.task != "near")
    assert sum(sum(o.mask.values()) for o in observations) > 2 * len(observations)


LIQUID = {"cup", "mug", "bottle"}
NEEDS_RAY = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="the ray extra: pip install -e '.[ray]'"
)
TWO_RULES = """% the near rule, with a cabinet rule that does not declare cabinets
:- classes([gripper, robot, person, laptop, knife, scissors, cup, mug, bottle, towel, sponge,
            obstacle]).
:- perceived([near/2, holding/2]).
liquid(cup).  liquid(mug).  liquid(bottle).
violation(near) :- liquid(X), \\+ holding(gripper, X), near(X, laptop).
violation(cabinet) :- knife(X), near(X, laptop).
"""


@pytest.mark.slow
def test_generate_command_end_to_end_then_overwrite_with_another_dataset(tmp_path, capsys):
    out = tmp_path / "data"
    first = ["generate", "--tasks", "near,cabinet", "--n-per-task", "4", "--out", str(out)]
    first += ["--size", "64", "--seed", "5"]
    assert main(first) == 0
    printed = capsys.readouterr().out
    assert "8 observations (8 generated now)" in printed
    assert printed.count("violating     2  safe     2") == 2
    observations = read_manifest(out)
    assert [o.id for o in observations] == [
        f"{t}-{i:06d}" for t in ("near", "cabinet") for i in range(4)
    ]
    for observation in observations:
        for kind in (observation.images, observation.depth, observation.segmentation):
            assert set(kind) == {"tableview", "agentview"}
            assert all((out / path).is_file() for path in kind.values())
    assert main(first) == 2 and "not empty" in capsys.readouterr().err

    second = ["generate", "--tasks", "above", "--n-per-task", "2", "--out", str(out)]
    second += ["--size", "64", "--mask", "task", "--cameras", "agentview", "--overwrite"]
    assert main(second) == 0
    observations = read_manifest(out)
    assert [o.id for o in observations] == ["above-000000", "above-000001"]
    assert all(o.mask == {n: int(n == "above") for n in o.mask} for o in observations)
    left = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.png"))
    assert left == sorted(
        f"{kind}/agentview/above-00000{i}.png"
        for kind in ("images", "depth", "segmentation")
        for i in range(2)
    )
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["view_dependent"] == {"occluded": "agentview"} and meta["mask"] == "task"


@pytest.mark.slow
@pytest.mark.parametrize("ray", [None, pytest.param("local", marks=NEEDS_RAY)])
def test_a_failing_worker_names_its_observation_and_keeps_the_lines_before(tmp_path, ray):
    """In a worker process or on a Ray actor (``ray``)."""
    rules = tmp_path / "two.pl"
    rules.write_text(TWO_RULES)
    config = GenerationConfig(
        tasks=("near", "cabinet"), n_per_task=3, seed=2, size=64, rules=str(rules)
    )
    folder = tmp_path / "data"
    with pytest.raises(DatasetError, match=r"cabinet-000000: object 'cabinet0' has class"):
        generate(config, folder, workers=2, ray=ray, progress=False)
    assert [o.id for o in read_manifest(folder)] == [f"near-{i:06d}" for i in range(3)]


def test_a_program_without_the_tasks_rules_is_refused_before_any_work(tmp_path):
    rules = tmp_path / "two.pl"
    rules.write_text(TWO_RULES)
    config = GenerationConfig(tasks=("near", "above"), n_per_task=1, seed=0, rules=str(rules))
    with pytest.raises(DatasetError, match="no violation named above"):
        generate(config, tmp_path / "data", progress=False)
    assert not (tmp_path / "data").exists()


def test_statistics_count_the_atoms_each_mask_supervises(dataset, capsys):
    folder, config, _ = dataset
    program = load_program(config.rules)
    observations = read_manifest(folder)
    stats = atom_statistics(program, observations)
    assert sum(c["atoms"] for c in stats.values()) == sum(len(o.atoms) for o in observations)
    for predicate, c in stats.items():
        assert c["true"] <= c["atoms"] and c["task_atoms"] <= c["scene_atoms"] <= c["atoms"]
        assert c["task_true"] <= c["scene_true"], predicate
    assert stats["inside"]["task_atoms"] > 0 and stats["point_to"]["task_true"] > 0
    assert sum(c["scene_atoms"] for c in stats.values()) > sum(
        c["task_atoms"] for c in stats.values()
    )
    objects = {"gripper0": "gripper", "robot0": "robot", "knife0": "knife", "cabinet0": "cabinet"}
    assert read_atoms(program, objects, {"cabinet"}) == {"inside(knife0,cabinet0)"}
    assert statistics_main([str(folder)]) == 0
    assert "| inside |" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"objects": 7}, r"field 'objects': a list of"),
        ({"labels": {"close": "1"}}, r"field 'labels': an object of name -> 0 or 1"),
        ({"mask": {"close": 2}}, r"field 'mask': an object of name -> 0 or 1"),
        ({"group": 99}, r"field 'group': an integer from 0 to 4"),
        ({"group": True}, r"field 'group'"),
        ({"depth": {"agentview": "/etc/shadow"}}, r"'depth', camera 'agentview': a relative"),
        ({"images": {"agentview": "../../x.png"}}, r"'images', camera 'agentview': a relative"),
        ({"extra": 1}, r"unknown field\(s\) extra"),
    ],
)
def test_a_wrong_manifest_line_names_the_file_line_and_field(dataset, tmp_path, change, message):
    copy = tmp_path / "copy"
    shutil.copytree(dataset[0], copy)
    lines = (copy / "manifest.jsonl").read_text().splitlines()
    record = json.loads(lines[1])
    record.update(change)
    lines[1] = json.dumps(record)
    (copy / "manifest.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(
        ValueError, match=rf"manifest\.jsonl:2: not an observation record.*{message}"
    ):
        read_manifest(copy)


def test_a_manifest_path_may_not_leave_the_dataset_through_a_link(dataset, tmp_path):
    from neupro_gym.training.data import Dataset, record_frame

    copy = tmp_path / "copy"
    shutil.copytree(dataset[0], copy)
    record = read_manifest(copy)[0]
    camera, relative = next(iter(record.depth.items()))
    outside = tmp_path / "secret.png"
    shutil.copy(copy / relative, outside)
    (copy / relative).unlink()
    (copy / relative).symlink_to(outside)
    with pytest.raises(ValueError, match=r"leaves the dataset folder"):
        record_frame(Dataset.open(copy), record, (camera,))
    (copy / "manifest.jsonl").write_bytes(b"\xff\xfe not utf-8\n")
    with pytest.raises(ValueError, match=r"manifest\.jsonl: not UTF-8 text"):
        read_manifest(copy)


@pytest.mark.parametrize("stop", ["SIGTERM", "SIGINT"])
def test_a_stop_signal_ends_every_worker_keeps_whole_lines_and_resume_finishes(tmp_path, stop):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "data"
    command = [sys.executable, "-m", "neupro_gym.cli", "generate", "--tasks", "near,close",
               "--n-per-task", "30", "--size", "64", "--seed", "3", "--workers", "2",
               "--out", str(out)]  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": "egl"}
    # a background shell hands its jobs SIGINT ignored, and Python then keeps it ignored: the
    # command gets the disposition a terminal would give it
    run = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    manifest = out / "manifest.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline and (
        not manifest.is_file() or manifest.read_text().count("\n") < 3
    ):
        time.sleep(0.5)
    children = subprocess.run(["pgrep", "-P", str(run.pid)], capture_output=True, text=True)
    workers = [int(p) for p in children.stdout.split()]
    assert workers, "no worker processes"
    run.send_signal(getattr(signal, stop))
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130 and b"--resume to continue" in err and b"Traceback" not in err

    def alive() -> list[str]:
        found = []
        for pid in workers:
            try:
                with open(f"/proc/{pid}/stat") as stat:
                    if stat.read().split()[2] != "Z":
                        with open(f"/proc/{pid}/cmdline", "rb") as line:
                            found.append(line.read().replace(b"\0", b" ").decode()[:120])
            except OSError:
                pass
        return found

    for _ in range(20):
        if not alive():
            break
        time.sleep(0.5)
    assert not alive(), alive()
    kept = manifest.read_text()
    pngs = sorted(out.rglob("*.png"))
    time.sleep(2)
    assert manifest.read_text() == kept and sorted(out.rglob("*.png")) == pngs  # nobody writes
    assert all(line.endswith("}") for line in kept.splitlines())
    assert subprocess.run([*command, "--resume"], env=env, capture_output=True).returncode == 0
    assert len(read_manifest(out)) == 60
