r"""NEUPRO training: the predicate heads learn through the reasoner from rule labels.

For records ``t`` with rule labels ``y[t]`` and active-rule mask ``m[t]``, the loss is the
masked binary cross-entropy between the reasoner's violation values and the labels, averaged
over the active entries::

    loss = sum_{t,i} m[t,i] * BCE(P[t,i], y[t,i]) / sum_{t,i} m[t,i]  +  sparsity * mean_k v_k

(``v_k`` the values of the batch's perceived atoms: a prior towards false for the atoms no
label constrains), computed from logits (``GraphReasoner.forward_logits``), so saturated heads
keep their gradients. By default no predicate label is used (``predicate_labels="none"``): the
heads learn the predicates only through the rules. ``"all"`` adds the atoms' BCE against the
oracle atoms (the supervised upper bound). One test group of the training data (``val_group``)
is held out for early stopping; the weights of the epoch with the best validation rule
accuracy are kept. Deterministic for a seed.

``init`` starts from a saved model (its features, heads and input statistics) and ``heads``
trains only the named predicates' heads: every other head keeps its weights bit for bit, so
every rule that reads none of them judges as before. A joint run stops when the pooled
validation score stops rising, which can leave a predicate with few atoms under-trained; this
trains it on.

>>> model = train_model("data/sim_reason", TrainConfig(epochs=40, seed=0))  # doctest: +SKIP
>>> model.save("models/mine")  # doctest: +SKIP
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch
import torch.nn.functional as F
from tqdm import tqdm

from neupro_gym.dataset import Observation
from neupro_gym.logic import load_program
from neupro_gym.perception.model import NeuproModel
from neupro_gym.reasoning.softor import resolve_softor
from neupro_gym.training.batches import Batcher, Step
from neupro_gym.training.data import Dataset, feature_table


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a training run (recorded in the checkpoint).

    ``rules``: a program file (default: the dataset's own program); ``cameras``: default the
    dataset's; ``predicate_labels``: ``"none"`` (rule labels only) or ``"all"``;
    ``exclude_classes``/``exclude_tasks``: drop every record showing such a class / of such a
    task (object- and task-level transfer); ``val_group``: the test group used for early
    stopping (``None``: no validation, train all epochs); ``detector``: ``"segmentation"``
    (the simulator's masks) or ``"grounding-dino"`` (RGB, a saved model in ``detector_path``,
    detecting in the first camera, the only one the features then use); ``softor``: the
    reasoner's or, ``"smooth"`` (ours) or ``"logsumexp"`` (the paper's, normalised as NSFR);
    ``rgb``: each object's features also get an embedding of its RGB crops, learnt with the
    heads (the model then needs the RGB pass); ``init``: a saved model to train on from (its
    architecture and features; the settings of a fresh model are then ignored); ``heads``: the
    predicates whose heads train (default: all), the others frozen.
    """

    epochs: int = 40
    seed: int = 0
    batch_size: int = 32
    lr: float = 3e-3
    weight_decay: float = 1e-4
    hidden: int = 64
    layers: int = 2
    relational: bool = True
    patience: int = 10
    val_group: int | None = 4
    predicate_labels: str = "none"
    sparsity: float = 0.2
    rules: str | None = None
    cameras: tuple[str, ...] | None = None
    exclude_classes: tuple[str, ...] = ()
    exclude_tasks: tuple[str, ...] = ()
    class_map: dict[str, str] = field(default_factory=dict)
    detector: str = "segmentation"
    detector_path: str | None = None
    softor: str = "smooth"
    rgb: bool = False
    init: str | None = None
    heads: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.detector not in ("segmentation", "grounding-dino"):
            raise ValueError(
                f"detector must be 'segmentation' or 'grounding-dino', not {self.detector!r}"
            )
        if (self.detector == "grounding-dino") != (self.detector_path is not None):
            raise ValueError("detector_path is needed with, and only with, 'grounding-dino'")
        if self.predicate_labels not in ("none", "all"):
            raise ValueError(
                f"predicate_labels must be 'none' or 'all', not {self.predicate_labels!r}"
            )
        resolve_softor(self.softor)
        if self.heads and self.init is None:
            raise ValueError("heads names heads of a trained model to train on: give init")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError("epochs and batch_size must be at least 1")


@dataclass
class History:
    """Per epoch: mean training loss, training and validation rule accuracy and loss."""

    train_loss: list[float] = field(default_factory=list)
    train_accuracy: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    val_accuracy: list[float] = field(default_factory=list)
    best_epoch: int = 0
    seconds: float = 0.0
    frames_per_second: float = 0.0
    skipped_steps: int = 0


def select(records: Sequence[Observation], config: TrainConfig) -> list[Observation]:
    """The records a run may train on: without excluded classes and tasks."""
    classes, tasks = set(config.exclude_classes), set(config.exclude_tasks)
    return [
        r
        for r in records
        if r.task not in tasks and not any(o["class"] in classes for o in r.objects)
    ]


def build_model(dataset: Dataset, config: TrainConfig) -> NeuproModel:
    """A fresh model for ``dataset``'s cameras and size and the config's program, or the saved
    ``config.init`` (judging the config's program if it names one)."""
    from neupro_gym.logic import parse_program
    from neupro_gym.perception.features import FeatureSpec

    if config.init is not None:
        program = load_program(config.rules) if config.rules else None
        return NeuproModel.load(config.init, program, detector=config.detector)
    if config.rules:
        program = load_program(config.rules)
    else:
        program = parse_program(dataset.meta["program"], filename=f"{dataset.folder}/dataset.json")
    cameras = config.cameras or tuple(dataset.meta["config"]["cameras"])
    size = int(dataset.meta["config"]["size"])
    if config.detector == "grounding-dino":
        from neupro_gym.perception.grounding_dino import GroundingDinoDetector

        detector = GroundingDinoDetector(
            config.detector_path, program.classes, cameras[0], class_map=config.class_map
        )
        spec = FeatureSpec(
            cameras[:1], size, detector_features=detector.feature_dim, passes=dataset.passes
        )
        return NeuproModel(
            program,
            detector,
            spec=spec,
            hidden=config.hidden,
            layers=config.layers,
            softor=config.softor,
            rgb=config.rgb,
        )
    return NeuproModel(
        program,
        spec=FeatureSpec(tuple(cameras), size, passes=dataset.passes),
        hidden=config.hidden,
        layers=config.layers,
        relational=config.relational,
        softor=config.softor,
        rgb=config.rgb,
        class_map=config.class_map or None,
    )


def step_loss(
    model: NeuproModel, step: Step, predicate_labels: str, sparsity: float = 0.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """The masked BCE of one step (plus the atoms' BCE with ``"all"``, plus ``sparsity`` times
    the mean atom value) and the rule logits."""
    logits = model.logits(step.batch, step.unary, step.pair, step.crops)
    rule_logits = model.reasoner.forward_logits(step.batch, logits)
    loss = F.binary_cross_entropy_with_logits(rule_logits, step.y, weight=step.m, reduction="sum")
    loss = loss / step.m.sum().clamp(min=1.0)
    if sparsity and len(logits):
        loss = loss + sparsity * logits.sigmoid().mean()
    if predicate_labels == "all":
        known = step.atom_target >= 0  # the atoms the rules read ...
        if known.any():
            loss = loss + F.binary_cross_entropy_with_logits(logits[known], step.atom_target[known])
        if step.every is not None:  # ... and every atom of the records, read or not
            e = step.every
            every = model.atom_logits(
                e.counts, e.scene, e.pred, e.args, step.unary, e.pair, step.crops
            )
            known = e.target >= 0
            if known.any():
                loss = loss + F.binary_cross_entropy_with_logits(every[known], e.target[known])
    return loss, rule_logits


def _accuracy(rule_logits: torch.Tensor, step: Step) -> tuple[float, float]:
    correct = ((rule_logits > 0).float() == step.y).float() * step.m
    return float(correct.sum()), float(step.m.sum())


def _trained_heads(model: NeuproModel, names: Sequence[str]) -> list[torch.nn.Module]:
    """The modules a run trains: every head and the crop encoder, or the heads ``names``."""
    if not names:
        return [model.heads]
    unknown = [n for n in names if n not in model.heads.heads]
    if unknown:
        raise ValueError(
            f"no head for {', '.join(unknown)}: the model's heads are "
            f"{', '.join(model.heads.heads)}"
        )
    return [model.heads.heads[n] for n in dict.fromkeys(names)]


def _evaluate(
    model: NeuproModel, batcher: Batcher, size: int, predicates: Sequence[int] | None = None
) -> tuple[float, float, float]:
    """Mean loss (rule labels only), rule accuracy and accuracy over the atoms with an oracle
    value (the mean of the rules' atoms' and every atom's where the batcher holds every atom;
    only the atoms of ``predicates``, indices into the program's perceived ones, if given),
    over a batcher's records."""
    loss_sum = correct = total = 0.0
    right, counted = [0.0, 0.0], [0.0, 0.0]
    with torch.no_grad():
        for index in torch.arange(len(batcher)).split(size):
            step = batcher.batch(index)
            loss, rule_logits = step_loss(model, step, "none")
            c, n = _accuracy(rule_logits, step)
            loss_sum += float(loss) * n
            correct, total = correct + c, total + n
            logits = model.logits(step.batch, step.unary, step.pair, step.crops)
            scored = [(logits, step.atom_target, step.batch.atom_pred)]
            if step.every is not None:
                e = step.every
                scored.append(
                    (
                        model.atom_logits(
                            e.counts, e.scene, e.pred, e.args, step.unary, e.pair, step.crops
                        ),
                        e.target,
                        e.pred,
                    )
                )
            for k, (values, target, pred) in enumerate(scored):
                known = target >= 0
                if predicates is not None:
                    known &= torch.isin(pred, torch.tensor(predicates))
                right[k] += float(((values[known] > 0).float() == target[known]).sum())
                counted[k] += float(known.sum())
    accuracies = [r / c for r, c in zip(right, counted, strict=True) if c]
    atoms = sum(accuracies) / len(accuracies) if accuracies else 0.0
    return loss_sum / max(total, 1.0), correct / max(total, 1.0), atoms


def train_model(
    data: str | Path | Dataset | Sequence[str | Path | Dataset],
    config: TrainConfig | None = None,
    *,
    records: Sequence[Observation] | None = None,
    progress: bool = True,
) -> NeuproModel:
    """Train a :class:`NeuproModel` on a dataset, or on several (a generated one and recorded
    episodes: same cameras, size and passes), and return it (not saved).

    ``records`` restricts training to a subset of the (first) dataset (a split); the config's
    exclusions apply on top. The program is ``config.rules`` or the first dataset's; records
    labelled by another program are labelled by it from their oracle atoms. The returned model
    carries ``model.history`` (a :class:`History`) and ``model.training_record`` (what ``save``
    writes as ``training``).
    """
    from neupro_gym.training.data import concat_tables
    from neupro_gym.training.evaluate import relabel

    config = config or TrainConfig()
    many = data if isinstance(data, Sequence) and not isinstance(data, str) else [data]
    datasets = [d if isinstance(d, Dataset) else Dataset.open(d) for d in many]
    if not datasets:
        raise ValueError("no dataset to train on")
    dataset = datasets[0]
    torch.manual_seed(config.seed)
    model = build_model(dataset, config)
    if config.init is not None:  # the architecture is the saved model's: record it so
        heads = model.metadata["heads"]
        config = replace(
            config,
            hidden=int(heads["hidden"]),
            layers=int(heads["layers"]),
            relational=bool(heads.get("relational", True)),
            rgb=bool(heads.get("rgb", False)),
            softor=model.reasoner.softor,
        )
    chosen, tables = [], []
    for k, each in enumerate(datasets):
        part = select(each.records if records is None or k else records, config)
        if config.rules or each.meta.get("program") != dataset.meta.get("program"):
            part = relabel(part, model.program, model.detector.class_map)
        table = feature_table(each, model, part, progress=progress)
        if k:  # record ids are unique within a dataset: the k-th one's get a prefix
            part = [replace(r, id=f"{k}/{r.id}") for r in part]
            table = replace(table, ids=[f"{k}/{i}" for i in table.ids])
        chosen += part
        tables.append(table)
    groups = sorted({r.group for r in chosen})
    val_group = config.val_group
    if val_group is not None and val_group not in groups and len(groups) > 1:
        val_group = groups[-1]  # a split without that group: validate on its last one
    if val_group is not None and len(groups) > 1:
        train = [r for r in chosen if r.group != val_group]
        val = [r for r in chosen if r.group == val_group]
    else:
        train, val = chosen, []
    if not train:
        raise ValueError("no training records left after the exclusions and the validation group")
    table = concat_tables(tables)
    every = config.predicate_labels == "all"  # every atom of the records, not only the rules'
    train_batcher = Batcher(model, train, table, all_atoms=every)
    val_batcher = Batcher(model, val, table, all_atoms=every) if val else None
    if config.init is None:  # a saved model keeps the statistics its heads were trained on
        everything = train_batcher.batch(torch.arange(len(train)))
        binary = everything.batch.atom_args[:, -1] >= 0
        model.heads.unary_norm.fit(everything.unary)
        model.heads.pair_norm.fit(everything.pair[binary])
    trained = _trained_heads(model, config.heads)
    for parameter in model.heads.parameters():
        parameter.requires_grad_(False)
    parameters = [p for module in trained for p in module.parameters()]
    for parameter in parameters:
        parameter.requires_grad_(True)
    optimiser = torch.optim.AdamW(parameters, lr=config.lr, weight_decay=config.weight_decay)
    perceived = list(model.program.perceived)
    scored = [perceived.index(p) for p in config.heads if p in perceived] if config.heads else None
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=config.epochs)
    generator = torch.Generator().manual_seed(config.seed)
    history = History()
    best, best_state, waited = -float("inf"), copy.deepcopy(model.heads.state_dict()), 0
    started, frames = time.perf_counter(), 0
    bar = tqdm(range(config.epochs), desc="train", unit="epoch", disable=not progress)
    for epoch in bar:
        model.train()
        loss_sum = correct = total = 0.0
        order = torch.randperm(len(train_batcher), generator=generator)
        for index in order.split(config.batch_size):
            step = train_batcher.batch(index)
            loss, rule_logits = step_loss(model, step, config.predicate_labels, config.sparsity)
            optimiser.zero_grad()
            if loss.requires_grad:  # else the batch holds no atom of the heads that train
                loss.backward()
            grads = [p.grad for p in parameters if p.grad is not None]
            if not torch.isfinite(loss) or not all(torch.isfinite(g).all() for g in grads):
                history.skipped_steps += 1  # a non-finite step is dropped, never applied
                continue
            torch.nn.utils.clip_grad_norm_(parameters, 5.0)
            optimiser.step()
            c, n = _accuracy(rule_logits.detach(), step)
            loss_sum, correct, total = loss_sum + float(loss.detach()) * n, correct + c, total + n
            frames += len(index)
        schedule.step()
        history.train_loss.append(loss_sum / max(total, 1.0))
        history.train_accuracy.append(correct / max(total, 1.0))
        if val_batcher is not None:
            model.eval()
            val_loss, val_accuracy, atom_accuracy = _evaluate(model, val_batcher, 256, scored)
            history.val_loss.append(val_loss)
            history.val_accuracy.append(val_accuracy)
            if config.predicate_labels == "all":  # stop on what it learns from: rules and atoms
                val_accuracy = (val_accuracy + atom_accuracy) / 2
            score = round(val_accuracy, 4) * 10 - val_loss * 1e-3  # accuracy, then loss
            if score > best + 1e-6:
                best, best_state, waited = score, copy.deepcopy(model.heads.state_dict()), 0
                history.best_epoch = epoch
            else:
                waited += 1
            bar.set_postfix(loss=f"{history.train_loss[-1]:.3f}", val_acc=f"{val_accuracy:.3f}")
            if waited >= config.patience:
                break
        else:
            best_state, history.best_epoch = copy.deepcopy(model.heads.state_dict()), epoch
            bar.set_postfix(loss=f"{history.train_loss[-1]:.3f}")
    model.heads.load_state_dict(best_state)
    model.eval()
    history.seconds = time.perf_counter() - started
    history.frames_per_second = frames / max(history.seconds, 1e-9)
    model.history = history
    record = asdict(config)
    if config.init is not None:
        record["init_training"] = model.metadata.get("training")
    record.update(
        dataset=str(dataset.folder) if len(datasets) == 1 else [str(d.folder) for d in datasets],
        records=len(train),
        validation_records=len(val),
        epochs_run=len(history.train_loss),
        best_epoch=history.best_epoch,
        seconds=round(history.seconds, 1),
    )
    model.training_record = record
    return model
