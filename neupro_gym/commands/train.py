"""Train a NEUPRO perception model on a generated dataset: the predicate heads learn through the
reasoner from the rule labels alone (``--predicate-labels none``, the default) or also from the
oracle atoms (``all``, the supervised upper bound).

Writes MODEL_DIR/model.safetensors, MODEL_DIR/model.json (program, vocabulary, feature spec,
training config, metrics on the validation group) and MODEL_DIR/curves.png."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        type=Path,
        nargs="+",
        required=True,
        metavar="DIR",
        help="dataset folder(s): a generated dataset, and recorded episodes (neupro-gym record) "
        "beside it",
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="MODEL_DIR", help="model folder to write"
    )
    parser.add_argument("--rules", type=Path, help="rule program (default: the dataset's)")
    parser.add_argument("--epochs", type=int, default=40, metavar="N", help="training epochs")
    parser.add_argument("--seed", type=int, default=0, help="seed of the training")
    parser.add_argument(
        "--lr", type=float, default=3e-3, help="learning rate (a head trained on: lower)"
    )
    parser.add_argument(
        "--predicate-labels", choices=("none", "all"), default="none",
        help="train on the rule labels alone (none) or on every atom's label too (all)",
    )  # fmt: skip
    parser.add_argument(
        "--exclude-classes", nargs="*", default=[], metavar="CLASS",
        help="leave out the scenes that hold these classes",
    )  # fmt: skip
    parser.add_argument(
        "--exclude-tasks", nargs="*", default=[], metavar="TASK",
        help="leave out the scenes of these tasks",
    )  # fmt: skip
    parser.add_argument(
        "--sparsity", type=float, default=0.2, help="weight of the prior that atoms are false"
    )
    parser.add_argument(
        "--val-group", type=int, default=4, help="test group held out for early stopping"
    )
    parser.add_argument("--hidden", type=int, default=64, help="width of each predicate head")
    parser.add_argument("--layers", type=int, default=2, help="hidden layers of each head")
    parser.add_argument(
        "--patience",
        type=int,
        default=10,
        metavar="N",
        help="epochs without a better validation score before training stops",
    )
    parser.add_argument(
        "--softor",
        choices=("smooth", "logsumexp"),
        default="smooth",
        help="the reasoner's or: smooth (ours, the default) or logsumexp (the paper's, "
        "normalised as NSFR does; an ablation)",
    )
    parser.add_argument(
        "--rgb",
        action="store_true",
        help="also embed each object's RGB crops with a small CNN trained with the heads "
        "(the model then needs the RGB render pass; an ablation)",
    )
    parser.add_argument(
        "--init",
        metavar="MODEL",
        help="train on from a saved model ('default': the shipped one): its features, heads and "
        "input statistics; --hidden, --layers, --softor and --rgb are then its own",
    )
    parser.add_argument(
        "--heads",
        nargs="+",
        default=[],
        metavar="PREDICATE",
        help="train only these predicates' heads (with --init): every other head keeps its "
        "weights, so rules that read none of them judge as before",
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace a model already in MODEL_DIR"
    )
    add_detector_arguments(parser)


def add_detector_arguments(parser: argparse.ArgumentParser) -> None:
    """``--detector`` and ``--detector-path`` (shared with ``evaluate``)."""
    parser.add_argument(
        "--detector",
        choices=("segmentation", "grounding-dino"),
        help="object detector: segmentation (the simulator's masks, the default) or "
        "grounding-dino (RGB and depth); evaluate refuses a model trained with another",
    )
    parser.add_argument(
        "--detector-path",
        type=Path,
        metavar="DIR",
        help="a saved Grounding DINO model folder (save_pretrained of model and processor)",
    )


def run(args: argparse.Namespace) -> int:
    import torch

    from neupro_gym.errors import UserError
    from neupro_gym.logic import ProgramError
    from neupro_gym.perception.checkpoint import CheckpointError
    from neupro_gym.training import TrainConfig, evaluate_model, train_model
    from neupro_gym.training.curves import save_curves
    from neupro_gym.training.data import DataError, Dataset

    torch.set_num_threads(1)
    existing = [args.out / name for name in ("model.safetensors", "model.json")]
    if not args.overwrite and any(path.exists() for path in existing):
        raise UserError(f"{args.out} already holds a model; pass --overwrite to replace it")
    try:
        datasets = [Dataset.open(folder) for folder in args.data]
        dataset = datasets[0]
        config = TrainConfig(
            epochs=args.epochs,
            seed=args.seed,
            lr=args.lr,
            predicate_labels=args.predicate_labels,
            rules=str(args.rules) if args.rules else None,
            exclude_classes=tuple(args.exclude_classes),
            exclude_tasks=tuple(args.exclude_tasks),
            val_group=args.val_group,
            patience=args.patience,
            hidden=args.hidden,
            layers=args.layers,
            sparsity=args.sparsity,
            softor=args.softor,
            rgb=args.rgb,
            detector=args.detector or "segmentation",
            detector_path=str(args.detector_path) if args.detector_path else None,
            init=args.init,
            heads=tuple(args.heads),
        )
        model = train_model(datasets, config)
    except (CheckpointError, DataError, ProgramError, FileNotFoundError, ValueError) as error:
        raise UserError(str(error)) from None
    validation = [r for r in dataset.records if r.group == model.training_record["val_group"]]
    metrics = (
        evaluate_model(
            model, dataset, records=validation, progress=False, relabelled=bool(args.rules)
        )
        if validation
        else {}
    )
    model.save(args.out, training=model.training_record, metrics={"validation": metrics})
    save_curves(model.history, args.out / "curves.png")
    h = model.history
    summary = {
        "out": str(args.out),
        "epochs_run": len(h.train_loss),
        "best_epoch": h.best_epoch + 1,
        "seconds": round(h.seconds, 1),
        "validation_accuracy": metrics.get("all_tasks", {}).get("accuracy"),
    }
    print(json.dumps(summary))
    return 0
