"""The black-box baseline: a small ResNet that reads a record's frames and scores every rule.

The opponent NEUPRO is measured against, given the same chances: the same inputs (every
camera's RGB, metric depth and segmentation, the segmentation as one mask per program class, as
NEUPRO's detector sees classes), the same rule labels and active-rule mask with the same masked
binary cross-entropy, the same epoch budget, and its learning rate and epoch picked on a
validation group. It has no rules and no predicates: one logit per rule straight from pixels.

Architecture: one residual trunk shared by the cameras (a stride-2 stem, three basic blocks of
widths ``widths``, the last two with stride 2, global average pooling) over the channels RGB,
depth, one coverage mask per class and two coordinate channels (CoordConv, so pooled features
keep where things are); the cameras' pooled features are concatenated and a two-layer head gives
the rule logits. Light augmentations, as a vision classifier is normally trained: a random shift
of each view by up to ``shift`` of its side (border padding; no flips, which would swap left and
right) and brightness and contrast jitter of the RGB channels. On CPUs with bfloat16 support it
trains under ``torch.autocast`` in bfloat16 and channels-last memory layout (about 4x faster).

>>> from neupro_gym.dataset import group_split, read_manifest
>>> observations = read_manifest("data/sim_reason")  # doctest: +SKIP
>>> images = RecordImages.load("data/sim_reason", observations)  # doctest: +SKIP
>>> rest, test = group_split(observations, 0)  # doctest: +SKIP
>>> train, val = group_split(rest, 1)  # doctest: +SKIP
>>> model = fit_blackbox(images.subset(train), images.subset(val))  # doctest: +SKIP
>>> probabilities = model.predict(images.subset(test))  # [N, C] in model.rules  # doctest: +SKIP
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from tqdm import tqdm

from neupro_gym.dataset.manifest import Observation, dataset_file
from neupro_gym.logic import parse_program
from neupro_gym.training.data import Dataset, _read_png

DEPTH_SCALE = 1000.0  # depth PNGs hold millimetres
# depth beyond this (metres) is background: the collision passes draw no floor or walls, so it
# reads the far plane, which averaged into a downsampled edge pixel would swamp the object's
MAX_DEPTH = 4.0


@dataclass(frozen=True)
class BlackBoxConfig:
    """Training settings; ``learning_rates`` are the candidates tried, the best on validation
    wins. ``epochs`` and ``patience`` (stop after that many epochs without a better validation
    score) should be NEUPRO's, so both learners get the same budget and the same stopping rule.
    The learning rate follows a cosine schedule over ``epochs``, as NEUPRO's does."""

    epochs: int = 80
    patience: int = 20
    learning_rates: tuple[float, ...] = (3e-3, 1e-3, 3e-4)
    batch_size: int = 32
    widths: tuple[int, int, int] = (16, 32, 64)
    hidden: int = 128
    dropout: float = 0.2
    weight_decay: float = 1e-4
    shift: float = 0.06
    brightness: float = 0.2
    contrast: float = 0.2
    seed: int = 0
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not self.learning_rates:
            raise ValueError("BlackBoxConfig needs epochs >= 1, batch_size >= 1, a learning rate")
        if any(lr <= 0 for lr in self.learning_rates):
            raise ValueError(f"learning rates must be positive, got {self.learning_rates}")


@dataclass(frozen=True)
class RecordImages:
    """The frames of some records of a dataset as one tensor, with their labels and masks.

    ``pixels``: ``[N, V, 4 + K, S, S]`` float16 (RGB in [0, 1], depth in metres, one coverage
    mask per class of ``classes``), cameras in ``cameras`` order; ``labels`` and ``mask``:
    ``[N, C]`` over ``rules``. Load a dataset once and take :meth:`subset` s for the splits.
    """

    ids: tuple[str, ...]
    pixels: Tensor
    labels: Tensor
    mask: Tensor
    rules: tuple[str, ...]
    classes: tuple[str, ...]
    cameras: tuple[str, ...]

    @classmethod
    def load(
        cls,
        folder: str | Path | Dataset,
        observations: Sequence[Observation],
        size: int = 64,
        progress: bool = True,
    ) -> RecordImages:
        """Read the PNGs of ``observations`` from the dataset ``folder``, area-downsampled to
        ``size`` pixels (masks become the fraction of each pixel a class covers)."""
        dataset = folder if isinstance(folder, Dataset) else Dataset.open(folder)
        meta, folder = dataset.meta, dataset.folder
        program = parse_program(meta["program"], f"{folder}/dataset.json")
        cameras = tuple(meta["config"]["cameras"])
        shown = {o["class"] for observation in observations for o in observation.objects}
        classes = tuple(c for c in program.classes if c in shown)  # a mask per class shown
        if not observations:
            raise ValueError(f"{folder}: no observations to load")
        pixels = torch.empty(
            len(observations), len(cameras), 4 + len(classes), size, size, dtype=torch.float16
        )
        for i, observation in enumerate(
            tqdm(observations, desc="images", unit="rec", disable=not progress, leave=False)
        ):
            for v, camera in enumerate(cameras):
                pixels[i, v] = _view_channels(folder, observation, camera, classes, size)
        rules = program.violations
        labels = torch.tensor([[o.labels[r] for r in rules] for o in observations])
        mask = torch.tensor([[o.mask[r] for r in rules] for o in observations])
        return cls(
            ids=tuple(o.id for o in observations),
            pixels=pixels,
            labels=labels.float(),
            mask=mask.float(),
            rules=rules,
            classes=classes,
            cameras=cameras,
        )

    def subset(self, observations: Sequence[Observation]) -> RecordImages:
        """The records of ``observations`` (by id), in their order."""
        index = {ident: i for i, ident in enumerate(self.ids)}
        missing = [o.id for o in observations if o.id not in index]
        if missing:
            raise KeyError(f"records not loaded: {', '.join(missing[:5])}")
        rows = torch.tensor([index[o.id] for o in observations], dtype=torch.long)
        return RecordImages(
            ids=tuple(o.id for o in observations),
            pixels=self.pixels[rows],
            labels=self.labels[rows],
            mask=self.mask[rows],
            rules=self.rules,
            classes=self.classes,
            cameras=self.cameras,
        )

    def __len__(self) -> int:
        return len(self.ids)


def _view_channels(
    folder: Path, observation: Observation, camera: str, classes: Sequence[str], size: int
) -> Tensor:
    """One camera of one record as ``[4 + K, size, size]``: RGB, depth, class coverage."""
    try:
        paths = [getattr(observation, kind)[camera] for kind in ("images", "depth", "segmentation")]
    except KeyError:
        raise KeyError(f"{observation.id}: no {camera} frames in the manifest") from None
    rgb = _read_png(dataset_file(folder, paths[0]))[..., 2::-1] / 255.0
    depth = np.minimum(_read_png(dataset_file(folder, paths[1])) / DEPTH_SCALE, MAX_DEPTH)
    labels = _read_png(dataset_file(folder, paths[2])).astype(np.int64)
    # label k is the k-th object of the record; 0 is everything else
    object_class = [0] + [1 + classes.index(o["class"]) for o in observation.objects]
    class_map = torch.tensor(object_class)[torch.from_numpy(labels)]
    masks = F.one_hot(class_map, 1 + len(classes))[..., 1:].permute(2, 0, 1).float()
    full = torch.cat(
        [
            torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float(),
            torch.from_numpy(depth).float()[None],
            masks,
        ]
    )
    return F.adaptive_avg_pool2d(full, size).half()


class _Block(nn.Module):
    """A ResNet basic block: two 3x3 convolutions with batch norm and a residual shortcut."""

    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(cin, cout, 3, stride, 1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
            nn.Conv2d(cout, cout, 3, 1, 1, bias=False),
            nn.BatchNorm2d(cout),
        )
        self.shortcut = (
            nn.Identity()
            if stride == 1 and cin == cout
            else nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
        )

    def forward(self, x: Tensor) -> Tensor:
        return torch.relu(self.body(x) + self.shortcut(x))


class BlackBoxNet(nn.Module):
    """Views ``[B, V, Cin, S, S]`` in, rule logits ``[B, C]`` out (see the module docstring).

    ``mean``/``std`` standardise the RGB and depth channels (set from the training set).

    >>> net = BlackBoxNet(in_channels=6, cameras=2, rules=3, widths=(8, 8, 8), hidden=8)
    >>> net(torch.rand(4, 2, 6, 32, 32)).shape
    torch.Size([4, 3])
    """

    def __init__(
        self,
        in_channels: int,
        cameras: int,
        rules: int,
        widths: tuple[int, int, int] = (32, 64, 128),
        hidden: int = 128,
        dropout: float = 0.2,
    ) -> None:
        super().__init__()
        w0, w1, w2 = widths
        self.register_buffer("mean", torch.zeros(in_channels))
        self.register_buffer("std", torch.ones(in_channels))
        self.trunk = nn.Sequential(
            nn.Conv2d(in_channels + 2, w0, 3, 2, 1, bias=False),
            nn.BatchNorm2d(w0),
            nn.ReLU(inplace=True),
            _Block(w0, w0, 1),
            _Block(w0, w1, 2),
            _Block(w1, w2, 2),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
        )
        self.head = nn.Sequential(
            nn.Dropout(dropout),
            nn.Linear(cameras * w2, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, rules),
        )

    def forward(self, views: Tensor) -> Tensor:
        b, v, c, h, w = views.shape
        x = (views.reshape(b * v, c, h, w) - self.mean[:, None, None]) / self.std[:, None, None]
        ys = torch.linspace(-1, 1, h, device=x.device).view(1, 1, h, 1).expand(b * v, 1, h, w)
        xs = torch.linspace(-1, 1, w, device=x.device).view(1, 1, 1, w).expand(b * v, 1, h, w)
        x = torch.cat([x, ys, xs], dim=1).contiguous(memory_format=torch.channels_last)
        return self.head(self.trunk(x).reshape(b, -1).float())


@dataclass
class BlackBox:
    """A trained black-box classifier: ``predict`` gives rule probabilities ``[N, C]``.

    ``learning_rate`` and ``epoch`` are the ones picked on validation; ``history`` has, per
    candidate learning rate, the per-epoch training loss and validation accuracy.
    """

    net: BlackBoxNet
    rules: tuple[str, ...]
    config: BlackBoxConfig
    learning_rate: float
    epoch: int
    val_accuracy: float
    history: dict[float, dict[str, list[float]]] = field(default_factory=dict)

    def predict(self, images: RecordImages) -> Tensor:
        """Violation probabilities of every rule for each record, ``[N, C]`` float32."""
        if images.rules != self.rules:
            raise ValueError(f"records are over rules {images.rules}, the model over {self.rules}")
        return torch.sigmoid(_logits(self.net, images.pixels, self.config))


def _use_bf16(device: str) -> bool:
    if device.startswith("cuda"):
        return torch.cuda.is_bf16_supported()
    return bool(
        torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()
    )


def _logits(net: BlackBoxNet, pixels: Tensor, config: BlackBoxConfig) -> Tensor:
    net.eval()
    device = torch.device(config.device)
    out = []
    with (
        torch.no_grad(),
        torch.autocast(device.type, torch.bfloat16, enabled=_use_bf16(config.device)),
    ):
        for start in range(0, len(pixels), 2 * config.batch_size):
            batch = pixels[start : start + 2 * config.batch_size].to(device).float()
            out.append(net(batch).float().cpu())
    return torch.cat(out) if out else torch.empty(0, len(net.head[-1].bias))


def _augment(views: Tensor, config: BlackBoxConfig, generator: torch.Generator) -> Tensor:
    """Random shift of every view, brightness and contrast jitter of its RGB channels."""
    b, v, c, h, w = views.shape
    x = views.reshape(b * v, c, h, w)
    n = b * v

    def uniform(scale: float, *shape: int) -> Tensor:
        return (torch.rand(*shape, generator=generator) * 2 - 1).mul(scale).to(x.device)

    theta = torch.zeros(n, 2, 3, device=x.device)
    theta[:, 0, 0] = theta[:, 1, 1] = 1
    theta[:, :, 2] = uniform(2 * config.shift, n, 2)  # grid units: the side is 2
    grid = F.affine_grid(theta, [n, c, h, w], align_corners=False)
    x = F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)
    rgb = x[:, :3]
    mean = rgb.mean(dim=(1, 2, 3), keepdim=True)
    contrast = 1 + uniform(config.contrast, n, 1, 1, 1)
    brightness = 1 + uniform(config.brightness, n, 1, 1, 1)
    rgb = ((rgb - mean) * contrast + mean) * brightness
    return torch.cat([rgb.clamp(0, 1), x[:, 3:]], dim=1).reshape(b, v, c, h, w)


def _masked_bce(logits: Tensor, labels: Tensor, mask: Tensor) -> Tensor:
    loss = F.binary_cross_entropy_with_logits(logits, labels, weight=mask, reduction="sum")
    return loss / mask.sum().clamp(min=1)


def _masked_accuracy(logits: Tensor, labels: Tensor, mask: Tensor) -> float:
    correct = ((logits > 0).float() == labels).float() * mask
    return float(correct.sum() / mask.sum().clamp(min=1))


def _standardisation(pixels: Tensor) -> tuple[Tensor, Tensor]:
    """Per-channel mean and std of RGB and depth over ``pixels``; masks are left as they are."""
    channels = pixels.shape[2]
    mean, std = torch.zeros(channels), torch.ones(channels)
    sample = pixels[:, :, :4].float()
    mean[:4] = sample.mean(dim=(0, 1, 3, 4))
    std[:4] = sample.std(dim=(0, 1, 3, 4)).clamp(min=1e-3)
    return mean, std


def _train_one(
    train: RecordImages, val: RecordImages, config: BlackBoxConfig, lr: float, progress: tqdm
) -> tuple[BlackBoxNet, int, float, float, dict[str, list[float]]]:
    """Train at one learning rate; the state of the best validation epoch, its accuracy and
    loss (ties in accuracy go to the lower loss), and the curves."""
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    device = torch.device(config.device)
    net = BlackBoxNet(
        train.pixels.shape[2],
        len(train.cameras),
        len(train.rules),
        config.widths,
        config.hidden,
        config.dropout,
    )
    net.mean, net.std = _standardisation(train.pixels)
    net = net.to(device).to(memory_format=torch.channels_last)
    optimiser = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=config.epochs)
    bf16 = _use_bf16(config.device)
    best = (-1.0, math.inf, 0, None)  # accuracy, loss, epoch, state
    curves: dict[str, list[float]] = {"train_loss": [], "val_accuracy": [], "val_loss": []}
    for epoch in range(1, config.epochs + 1):
        net.train()
        order = torch.randperm(len(train), generator=generator)
        total, seen = 0.0, 0
        for start in range(0, len(order), config.batch_size):
            rows = order[start : start + config.batch_size]
            if len(rows) < 2:  # batch norm needs two samples
                continue
            views = _augment(train.pixels[rows].to(device).float(), config, generator)
            with torch.autocast(device.type, torch.bfloat16, enabled=bf16):
                logits = net(views)
            loss = _masked_bce(
                logits.float(), train.labels[rows].to(device), train.mask[rows].to(device)
            )
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            total, seen = total + loss.item() * len(rows), seen + len(rows)
        val_logits = _logits(net, val.pixels, config)
        accuracy = _masked_accuracy(val_logits, val.labels, val.mask)
        val_loss = float(_masked_bce(val_logits, val.labels, val.mask))
        curves["train_loss"].append(total / max(seen, 1))
        curves["val_accuracy"].append(accuracy)
        curves["val_loss"].append(val_loss)
        schedule.step()
        progress.update(1)
        progress.set_postfix(lr=f"{lr:g}", val_acc=f"{accuracy:.3f}")
        if (accuracy, -val_loss) > (best[0], -best[1]):
            best = (accuracy, val_loss, epoch, copy.deepcopy(net.state_dict()))
        elif epoch - best[2] >= config.patience:
            progress.update(config.epochs - epoch)
            break
    net.load_state_dict(best[3])
    return net, best[2], best[0], best[1], curves


def fit_blackbox(
    train: RecordImages,
    val: RecordImages,
    config: BlackBoxConfig | None = None,
    progress: bool = True,
) -> BlackBox:
    """Train one network per candidate learning rate on ``train`` and keep the one whose best
    epoch scores highest on ``val`` (masked rule accuracy; ties go to the lower validation
    loss). Per-task models: pass one task's records; an all-task model: pass them all."""
    config = config or BlackBoxConfig()
    if len(train) < 2 or len(val) < 1:
        raise ValueError(
            f"need at least 2 training and 1 validation records, got {len(train)} and {len(val)}"
        )
    if train.rules != val.rules:
        raise ValueError("training and validation records are over different rules")
    history: dict[float, dict[str, list[float]]] = {}
    best: tuple | None = None
    total = config.epochs * len(config.learning_rates)
    with tqdm(
        total=total, desc="black box", unit="epoch", disable=not progress, leave=False
    ) as bar:
        for lr in config.learning_rates:
            net, epoch, accuracy, loss, curves = _train_one(train, val, config, lr, bar)
            history[lr] = curves
            if best is None or (accuracy, -loss) > (best[3], -best[4]):
                best = (net, lr, epoch, accuracy, loss)
    net, lr, epoch, accuracy, _ = best
    return BlackBox(net, train.rules, config, lr, epoch, accuracy, history)
