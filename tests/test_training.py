"""Training through the reasoner on a tiny generated dataset, evaluation, and the two commands."""

import json

import cv2
import pytest
import torch

from neupro_gym.cli import main
from neupro_gym.dataset.generate import GenerationConfig, generate
from neupro_gym.perception.model import NeuproModel
from neupro_gym.training import TrainConfig, evaluate_model, train_model
from neupro_gym.training.batches import Batcher
from neupro_gym.training.data import Dataset, feature_table, record_frame
from neupro_gym.training.evaluate import predict_records
from neupro_gym.training.train import build_model

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    config = GenerationConfig(
        tasks=("close", "above"), n_per_task=14, seed=7, size=64, cameras=("agentview",)
    )
    generate(config, folder, workers=1, progress=False)
    return folder


def _balanced_accuracy(model, dataset, predicate):
    """Mean of the true-positive and true-negative rates of ``predicate`` over relevant atoms."""
    table = feature_table(dataset, model, progress=False)
    batcher = Batcher(model, dataset.records, table)
    _, values = predict_records(model, batcher)
    target = torch.cat(batcher.targets)
    step = batcher.batch(torch.arange(len(batcher)))
    sel = (step.batch.atom_pred == list(model.program.perceived).index(predicate)) & (target >= 0)
    truth, guess = target[sel] > 0.5, values[sel] >= 0.5
    assert truth.any() and (~truth).any()
    return 0.5 * (float(guess[truth].float().mean()) + float((~guess[~truth]).float().mean()))


def test_training_on_rule_labels_learns_rules_and_unlabelled_predicates(data):
    dataset = Dataset.open(data)
    before = build_model(dataset, TrainConfig())
    accuracy_before = evaluate_model(before, dataset, progress=False)["all_tasks"]["accuracy"]
    model = train_model(dataset, TrainConfig(epochs=30, val_group=None), progress=False)
    metrics = evaluate_model(model, dataset, progress=False)
    assert metrics["all_tasks"]["accuracy"] > max(accuracy_before, 0.8)
    assert model.history.train_loss[-1] < model.history.train_loss[0]
    # no atom label was used: holding/2 is learnt through held/1 in the rules alone
    assert _balanced_accuracy(model, dataset, "holding") > 0.65


def test_training_is_deterministic_for_a_seed_and_honours_exclusions(data):
    config = TrainConfig(epochs=2, seed=5)
    a = train_model(data, config, progress=False)
    b = train_model(data, config, progress=False)
    for key, value in a.heads.state_dict().items():
        assert torch.equal(value, b.heads.state_dict()[key]), key
    assert a.history.val_accuracy and a.training_record["validation_records"] > 0
    fewer = train_model(data, TrainConfig(epochs=1, exclude_tasks=("above",)), progress=False)
    assert fewer.training_record["records"] + fewer.training_record["validation_records"] == 14
    with pytest.raises(ValueError, match="predicate_labels must be 'none' or 'all'"):
        TrainConfig(predicate_labels="some")


def test_cached_features_are_the_live_ones(data):
    dataset = Dataset.open(data)
    model = train_model(dataset, TrainConfig(epochs=1), progress=False)
    records = dataset.records[:5]
    batcher = Batcher(model, records, feature_table(dataset, model, records, progress=False))
    step = batcher.batch(torch.arange(len(records)))
    cached = model.logits(step.batch, step.unary, step.pair)
    frames = [record_frame(dataset, r, model.spec.cameras) for r in records]
    live = model.perceive(frames).logits
    assert torch.allclose(cached, live, atol=1e-5)


def test_train_and_evaluate_commands(data, tmp_path, capsys):
    out = tmp_path / "model"
    assert main(["train", "--data", str(data), "--out", str(out), "--epochs", "3"]) == 0
    assert {"model.safetensors", "model.json", "curves.png"} <= {p.name for p in out.iterdir()}
    sidecar = json.loads((out / "model.json").read_text())
    assert sidecar["training"]["epochs"] == 3 and "validation" in sidecar["metrics"]
    capsys.readouterr()
    target = tmp_path / "metrics.json"
    assert main(["evaluate", "--model", str(out), "--data", str(data), "--json", str(target)]) == 0
    metrics = json.loads(target.read_text())
    assert set(metrics) == {
        "tasks",
        "all_tasks",
        "all_active_rules",
        "predicates",
        "pivotal_predicates",
        "every_predicates",
        "calibration",
    }
    assert set(metrics["tasks"]) == {"close", "above"}
    for scores in [*metrics["tasks"].values(), metrics["all_tasks"]]:
        assert {"accuracy", "precision", "recall", "f1"} <= set(scores)
    assert set(metrics["predicates"]) == set(NeuproModel.load(out).program.perceived)
    assert all({"accuracy", "n"} <= set(v) for v in metrics["predicates"].values())
    relevant, pivotal = metrics["predicates"], metrics["pivotal_predicates"]
    assert all(pivotal[p]["n"] <= relevant[p]["n"] for p in relevant)
    assert 0 < pivotal["close"]["n"] < relevant["close"]["n"]
    every = metrics["every_predicates"]
    assert all(relevant[p]["n"] <= every[p]["n"] for p in relevant)  # every pair, read or not
    assert every["close"]["n"] > 2 * relevant["close"]["n"]
    assert 0.0 <= metrics["calibration"]["ece"] <= 1.0
    assert main(["evaluate", "--model", str(out), "--data", str(data)]) == 0
    shown = capsys.readouterr().out
    assert "| all tasks |" in shown and "| predicate | relevant accuracy |" in shown
    assert main(["evaluate", "--model", str(tmp_path / "none"), "--data", str(data)]) == 2
    assert "no such file" in capsys.readouterr().err
    weights = (out / "model.safetensors").read_bytes()
    assert main(["train", "--data", str(data), "--out", str(out), "--epochs", "1"]) == 2
    assert "already holds a model; pass --overwrite" in capsys.readouterr().err
    assert (out / "model.safetensors").read_bytes() == weights


def _every_atom_accuracy(model, dataset, predicate):
    """Accuracy of ``predicate`` over every atom of the records, read by a rule or not."""
    table = feature_table(dataset, model, progress=False)
    step = Batcher(model, dataset.records, table, all_atoms=True).batch(
        torch.arange(len(dataset.records))
    )
    e = step.every
    logits = model.atom_logits(e.counts, e.scene, e.pred, e.args, step.unary, e.pair)
    sel = e.pred == list(model.program.perceived).index(predicate)
    return float(((logits[sel] > 0).float() == e.target[sel]).float().mean()), int(sel.sum())


def test_oracle_atoms_train_the_atoms_no_rule_reads(data):
    dataset = Dataset.open(data)
    # close/2 is read only between a held object and the person; near/2 between a free liquid
    # and the laptop: most of their atoms (the arm near the cup, the laptop close to the person)
    # no rule reads, and only training on every atom makes them right
    config = TrainConfig(epochs=25, val_group=None, predicate_labels="all", sparsity=0.0)
    model = train_model(dataset, config, progress=False)
    rules_only = train_model(dataset, TrainConfig(epochs=25, val_group=None), progress=False)
    for predicate in ("close", "near"):
        accuracy, n = _every_atom_accuracy(model, dataset, predicate)
        relevant = Batcher(model, dataset.records, feature_table(dataset, model, progress=False))
        assert n > 2 * sum(int((t >= 0).sum()) for t in relevant.targets) / 8  # many more atoms
        assert accuracy > 0.8, predicate  # 28 records at 64 px, one camera
        assert accuracy > _every_atom_accuracy(rules_only, dataset, predicate)[0] + 0.1, predicate


def test_one_head_trains_on_from_a_saved_model_and_the_others_stay_as_they_were(
    data, tmp_path, capsys
):
    dataset = Dataset.open(data)
    base = tmp_path / "base"
    base_args = ["--out", str(base), "--epochs", "3", "--hidden", "32"]
    assert main(["train", "--data", str(data), *base_args]) == 0
    before = NeuproModel.load(base)
    out = tmp_path / "tuned"
    args = ["train", "--data", str(data), "--out", str(out), "--init", str(base), "--heads"]
    assert (
        main([*args, "near", "--epochs", "25", "--predicate-labels", "all", "--lr", "0.004"]) == 0
    )
    after = NeuproModel.load(out)
    old, new = before.heads.state_dict(), after.heads.state_dict()
    changed = {key for key in old if not torch.equal(old[key], new[key])}
    assert changed and all(key.startswith("heads.near.") for key in changed), changed
    accuracy, _ = _every_atom_accuracy(after, dataset, "near")
    assert accuracy > _every_atom_accuracy(before, dataset, "near")[0] + 0.1
    training = json.loads((out / "model.json").read_text())["training"]
    assert training["init"] == str(base) and training["heads"] == ["near"]
    assert training["lr"] == 0.004
    assert training["init_training"]["epochs"] == 3  # where the other heads come from
    assert training["hidden"] == 32  # the saved model's architecture, whatever --hidden says
    capsys.readouterr()
    assert main([*args, "far", "--overwrite"]) == 2
    assert "no head for far: the model's heads are" in capsys.readouterr().err
    assert (
        main(["train", "--data", str(data), "--out", str(tmp_path / "x"), "--heads", "near"]) == 2
    )
    assert "give init" in capsys.readouterr().err


def test_the_papers_or_trains_and_reloads_with_it(data, tmp_path, capsys):
    out = tmp_path / "lse"
    args = ["train", "--data", str(data), "--out", str(out), "--epochs", "2", "--softor"]
    assert main([*args, "logsumexp"]) == 0
    loaded = NeuproModel.load(out)
    assert loaded.reasoner.softor == "logsumexp"
    assert json.loads((out / "model.json").read_text())["training"]["softor"] == "logsumexp"
    dataset = Dataset.open(data)
    batcher = Batcher(loaded, dataset.records, feature_table(dataset, loaded, progress=False))
    rules, _ = predict_records(loaded, batcher)
    loaded.reasoner.softor = "smooth"
    smooth, _ = predict_records(loaded, batcher)
    assert not torch.allclose(rules, smooth)  # the same heads judge otherwise under each or
    with pytest.raises(ValueError, match="softor must be one of smooth, logsumexp"):
        TrainConfig(softor="max")


def test_an_rgb_model_learns_its_crops_and_round_trips(data, tmp_path):
    dataset = Dataset.open(data)
    config = TrainConfig(epochs=3, rgb=True, val_group=None)
    model = train_model(dataset, config, progress=False)
    assert model.view_spec.rgb and not build_model(dataset, TrainConfig()).view_spec.rgb
    assert model.history.train_loss[-1] < model.history.train_loss[0]
    torch.manual_seed(config.seed)
    fresh = build_model(dataset, config)  # the same initial weights
    first = next(model.heads.crop_encoder.parameters())
    assert not torch.equal(first, next(fresh.heads.crop_encoder.parameters()))  # the CNN learnt

    model.save(tmp_path / "rgb")
    loaded = NeuproModel.load(tmp_path / "rgb")
    assert loaded.rgb and loaded.view_spec.rgb
    records = dataset.records[:4]
    table = feature_table(dataset, loaded, records, progress=False)
    assert table.crops is not None and table.crops.shape[1:] == (1, 3, 32, 32)
    step = Batcher(loaded, records, table).batch(torch.arange(len(records)))
    cached = loaded.logits(step.batch, step.unary, step.pair, step.crops)
    assert torch.equal(cached, model.logits(step.batch, step.unary, step.pair, step.crops))
    frames = [record_frame(dataset, r, loaded.spec.cameras, rgb=True) for r in records]
    assert torch.allclose(cached, loaded.perceive(frames).logits, atol=1e-5)  # live = cached
    no_rgb = [record_frame(dataset, r, loaded.spec.cameras) for r in records]
    with pytest.raises(ValueError, match="reads RGB crops"):
        loaded.perceive(no_rgb)


def test_a_model_refuses_a_dataset_of_the_other_passes(data):
    from neupro_gym.perception.features import FeatureSpec
    from neupro_gym.training.data import DataError

    dataset = Dataset.open(data)
    assert dataset.passes == "collision"
    model = build_model(dataset, TrainConfig())
    assert model.spec.passes == "collision" and model.view_spec.passes == "collision"
    model.spec = FeatureSpec(model.spec.cameras, model.spec.size, passes="visual")
    with pytest.raises(DataError, match=r"from 'collision' passes; the model reads 'visual'"):
        dataset.check_cameras(model.spec)


def test_the_feature_cache_follows_the_files_and_evaluate_refuses_another_programs_labels(
    data, tmp_path
):
    import shutil

    from neupro_gym.training.data import DataError

    copy = tmp_path / "copy"
    shutil.copytree(data, copy)
    dataset = Dataset.open(copy)
    model = build_model(dataset, TrainConfig())
    before = feature_table(dataset, model, progress=False)
    record = dataset.records[0]
    path = next(iter(record.depth.values()))
    depth = cv2.imread(str(copy / path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(copy / path), (depth * 0.9).astype(depth.dtype))  # the PNG rewritten
    after = feature_table(Dataset.open(copy), model, progress=False)
    assert not torch.equal(before.unary, after.unary)  # computed anew, not the stale cache
    # labels of another program: refused, naming the rule; relabelled with --rules
    lines = (copy / "manifest.jsonl").read_text().splitlines()
    flipped = []
    for line in lines:
        entry = json.loads(line)
        entry["labels"]["close"] = 1 - entry["labels"]["close"]
        flipped.append(json.dumps(entry))
    (copy / "manifest.jsonl").write_text("\n".join(flipped) + "\n")
    with pytest.raises(DataError, match=r"another program than the model's: close \(\d+ records"):
        evaluate_model(model, copy, progress=False)
    assert evaluate_model(model, copy, progress=False, relabelled=True)["all_tasks"]["n"] > 0


def test_evaluate_relabels_with_a_program_over_some_predicates_and_classes(data, tmp_path):
    # the records hold occluded/inside atoms and classes this program does not name: they are
    # left out, as the model grounds it, instead of refusing the dataset
    rules = tmp_path / "few.pl"
    rules.write_text(
        ":- classes([gripper, person, cup, mug]).\n:- perceived([close/2, holding/2]).\n"
        "violation(carried_close) :- holding(gripper, X), close(X, person).\n"
    )
    model, target = tmp_path / "model", tmp_path / "few.json"
    build_model(Dataset.open(data), TrainConfig()).save(model)
    args = ["evaluate", "--model", str(model), "--data", str(data), "--rules", str(rules)]
    args += ["--json", str(target)]
    assert main(args) == 0
    metrics = json.loads(target.read_text())
    assert set(metrics["predicates"]) == {"close", "holding"}
    assert metrics["all_active_rules"]["n"] > 0


def test_calibrate_writes_thresholds_the_judge_reads(data, tmp_path, capsys):
    from neupro_gym.wrappers.judge import CostJudge

    model = train_model(data, TrainConfig(epochs=3, val_group=None), progress=False)
    model.save(tmp_path / "model")
    report = tmp_path / "calibration.json"
    folders = ["--model", str(tmp_path / "model"), "--data", str(data), "--test", str(data)]
    assert main(["calibrate", *folders, "--miss-rate", "0.2", "--json", str(report)]) == 0
    out = capsys.readouterr().out
    assert "| close |" in out and "wrote the thresholds" in out
    stored = json.loads((tmp_path / "model" / "model.json").read_text())["thresholds"]
    found = json.loads(report.read_text())
    assert stored["miss_rate"] == 0.2 and set(stored["rules"]) <= {"close", "above"}
    for rule, threshold in stored["rules"].items():
        assert found["calibration"][rule]["threshold"] == threshold
        # on the calibration data itself the miss rate is at most the stated one
        assert found["test"]["calibrated"][rule]["miss_rate"] <= 0.2
    judge = CostJudge(NeuproModel.load(tmp_path / "model"), threshold="calibrated")
    assert {r: judge.thresholds[r] for r in stored["rules"]} == stored["rules"]
