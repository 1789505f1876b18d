"""RGB crops of the detected objects and the small CNN that embeds them (the RGB ablation).

Per object and camera, :func:`object_crops` cuts a square around the object's box (its longer
side plus a margin, padded with black past the image border) out of the RGB view and resizes it
to ``size`` x ``size`` with ``cv2.INTER_AREA``; a camera that does not see the object gives an
all-black crop. :class:`CropEncoder` embeds each camera's crop with one shared CNN (three
stride-2 convolutions, global average pooling, a linear layer) and concatenates the cameras'
embeddings, zero for an unseen camera. It is trained end to end with the predicate heads
(:class:`~neupro_gym.perception.heads.PredicateHeads` holds it).

>>> import numpy as np
>>> from neupro_gym.perception.detector import Detection
>>> rgb = np.zeros((8, 8, 3), np.uint8); rgb[2:4, 2:6] = 255
>>> found = Detection(("cup0", "mug0"), ("cup", "cup"),
...                   {"cam": np.array([[2, 2, 6, 4], [-1, -1, -1, -1]])}, {}, np.zeros((2, 0)))
>>> crops = object_crops(found, {"cam": rgb}, ("cam",), size=7)  # a 7 x 7 square: no resizing
>>> crops.shape, int(crops[1].max())  # the second object is not seen
((2, 1, 3, 7, 7), 0)
>>> (crops[0, 0, 0] > 0).astype(int).tolist()[2:6]  # the box, centred, with black around it
[[0, 0, 0, 0, 0, 0, 0], [0, 0, 1, 1, 1, 1, 0], [0, 0, 1, 1, 1, 1, 0], [0, 0, 0, 0, 0, 0, 0]]
>>> CropEncoder(cameras=1, width=16)(torch.from_numpy(crops)).shape
torch.Size([2, 16])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np
import torch
from torch import Tensor, nn

from neupro_gym.perception.detector import Detection

CROP_SIZE = 32  # pixels of a crop's side
EMBED_WIDTH = 16  # embedding width per camera
MARGIN = 0.1  # of the box's longer side, on every side of the square


def object_crops(
    found: Detection,
    rgb: Mapping[str, np.ndarray],
    cameras: Sequence[str],
    size: int = CROP_SIZE,
) -> np.ndarray:
    """(n, cameras, 3, size, size) uint8 crops of ``found``'s objects from the (H, W, 3) RGB
    image of each camera in ``rgb``."""
    n = len(found.names)
    out = np.zeros((n, len(cameras), 3, size, size), np.uint8)
    for c, camera in enumerate(cameras):
        image = rgb.get(camera)
        if image is None:
            raise ValueError(f"camera {camera!r}: no RGB image to crop the objects from")
        height, width = image.shape[:2]
        for k, (x0, y0, x1, y1) in enumerate(np.asarray(found.boxes[camera]).tolist()):
            if x1 <= x0 or y1 <= y0:
                continue  # not seen by this camera
            side = max(x1 - x0, y1 - y0)
            side = round(side * (1 + 2 * MARGIN)) + 2
            left = (x0 + x1 - side) // 2
            top = (y0 + y1 - side) // 2
            square = np.zeros((side, side, 3), np.uint8)
            a, b = max(left, 0), min(left + side, width)
            r, s = max(top, 0), min(top + side, height)
            square[r - top : s - top, a - left : b - left] = image[r:s, a:b]
            crop = cv2.resize(square, (size, size), interpolation=cv2.INTER_AREA)
            out[k, c] = crop.transpose(2, 0, 1)
    return out


class CropEncoder(nn.Module):
    """Embeds (n, cameras, 3, S, S) uint8 crops as (n, cameras * width) floats; an all-black
    crop (an unseen camera) embeds as zeros."""

    def __init__(self, cameras: int, width: int = EMBED_WIDTH, channels: int = 32) -> None:
        super().__init__()
        self.cameras, self.width = cameras, width
        self.net = nn.Sequential(
            nn.Conv2d(3, channels // 2, 3, stride=2, padding=1),
            nn.SiLU(),
            nn.Conv2d(channels // 2, channels, 3, stride=2, padding=1),
            nn.SiLU(),
            nn.Conv2d(channels, channels, 3, stride=2, padding=1),
            nn.SiLU(),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
            nn.Linear(channels, width),
        )

    @property
    def dim(self) -> int:
        return self.cameras * self.width

    def forward(self, crops: Tensor) -> Tensor:
        n, cameras = crops.shape[:2]
        if cameras != self.cameras:
            raise ValueError(f"expected crops of {self.cameras} camera(s), got {cameras}")
        if not n:
            return crops.new_zeros((0, self.dim), dtype=torch.float32)
        flat = crops.reshape(n * cameras, *crops.shape[2:])
        seen = flat.flatten(1).amax(1) > 0
        x = flat.float() / 127.5 - 1.0
        embedding = self.net(x) * seen.unsqueeze(1)
        return embedding.reshape(n, self.dim)
