"""Frames people read: labelled boxes whose labels never overlap, and a verdict banner.

All images are BGR uint8 (OpenCV's order). Text size follows the image width, so a 256 px
frame and a 1024 px one read alike.

>>> import numpy as np
>>> frame = np.zeros((256, 256, 3), np.uint8)
>>> placed = draw_boxes(frame, {"cup0": (10, 10, 50, 40), "laptop0": (12, 14, 90, 80)},
...                     highlight={"cup0"})
>>> sorted(placed)
['cup0', 'laptop0']
>>> add_banner(frame, "VIOLATED: near (0.97)", ["cup0 is near laptop0"]).shape[0] > 256
True
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence

import cv2
import numpy as np

from neupro_gym.visualize.words import verdict

Box = tuple[int, int, int, int]  # (x0, y0, x1, y1), ends exclusive
RED, GREEN, YELLOW = (40, 40, 210), (60, 150, 60), (0, 220, 255)
GREY = (110, 110, 110)  # the banner of a frame where no rule could judge anything
WHITE, LIGHT, DARK = (255, 255, 255), (225, 225, 225), (30, 30, 30)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def font_scale(width: int) -> float:
    """The text scale for an image ``width`` pixels wide (0.4 at 256 px, never below 0.35).

    >>> font_scale(256), font_scale(512)
    (0.4, 0.8)
    """
    return max(0.35, round(width / 640, 3))


def label_size(text: str, scale: float) -> tuple[int, int]:
    """``(width, height)`` in pixels of ``text`` drawn as a box label (text plus padding)."""
    (w, h), baseline = cv2.getTextSize(text, FONT, scale, 1)
    return w + 4, h + baseline + 3


def place_labels(
    boxes: Sequence[Box],
    sizes: Sequence[tuple[int, int]],
    shape: tuple[int, int],
    offsets: Sequence[tuple[int, int] | None] | None = None,
) -> list[Box | None]:
    """Non-overlapping label rectangles inside an image of ``shape`` (height, width), one per
    box, each as close as room allows to just above (else just below) its box, in order, and
    not over another small object's box where it can help it. ``offsets`` (per box, or None)
    asks for a label's top-left corner at that offset from its box's instead: where the label
    was on the previous frame of a video, so it stays put.

    The free spots near the box are searched first, then every position of the image
    (summed-area tables of the labels placed so far), so a label is ``None`` only when no
    free spot of its size is left.

    >>> place_labels([(10, 20, 40, 60), (12, 22, 40, 60)], [(30, 10), (30, 10)], (100, 100))
    [(10, 10, 40, 20), (12, 60, 42, 70)]
    """
    height, width = shape
    taken = np.zeros((height, width), np.uint8)
    # hiding another object costs: a box weighs more the smaller it is against a label
    label_area = float(np.mean([w * h for w, h in sizes])) if sizes else 1.0
    weights = [min(1.0, 4 * label_area / _area(box)) for box in boxes]
    clutter = np.zeros((height, width), np.float64)
    for (a0, b0, a1, b1), weight in zip(boxes, weights, strict=True):
        clutter[max(b0, 0) : max(b1, 0), max(a0, 0) : max(a1, 0)] += weight
    placed: list[Box | None] = []
    offsets = offsets or [None] * len(boxes)
    for (x0, y0, x1, y1), (w, h), weight, offset in zip(
        boxes, sizes, weights, offsets, strict=True
    ):
        spot = None
        if w <= width and h <= height:
            near = (x0 - w, y0 - 3 * h, x1, y1 + 2 * h)  # top-left corners around the box
            for left, top, right, bottom in (near, (0, 0, width, height)):
                left, right = max(0, left), min(width - w, right)
                top, bottom = max(0, top), min(height - h, bottom)
                if left > right or top > bottom:
                    continue
                window = (slice(top, bottom + h), slice(left, right + w))
                ys, xs = np.nonzero(_window_sums(taken[window], w, h) == 0)
                if ys.size:
                    hidden = _window_sums(clutter[window], w, h)[ys, xs]
                    xs, ys = xs + left, ys + top
                    own = np.clip(np.minimum(xs + w, x1) - np.maximum(xs, x0), 0, None)
                    own *= np.clip(np.minimum(ys + h, y1) - np.maximum(ys, y0), 0, None)
                    hidden = (hidden - weight * own) / (w * h)
                    if offset is None:
                        above = np.abs(xs - x0) + np.abs(ys - (y0 - h))
                        below = np.abs(xs - x0) + np.abs(ys - y1) + 1  # above wins a tie
                        distance = np.minimum(above, below)
                    else:
                        distance = np.abs(xs - x0 - offset[0]) + np.abs(ys - y0 - offset[1])
                    k = int(np.argmin(distance + 4 * h * hidden))
                    spot = (int(xs[k]), int(ys[k]))
                    break
        if spot is None:
            placed.append(None)
            continue
        x, y = spot
        taken[y : y + h, x : x + w] = 1
        placed.append((x, y, x + w, y + h))
    return placed


def draw_boxes(
    frame: np.ndarray,
    boxes: Mapping[str, Sequence[int]],
    highlight: Collection[str] = (),
    labels: Mapping[str, str] | None = None,
    kept: dict[str, tuple[int, int]] | None = None,
) -> dict[str, Box | None]:
    """Draw each named box, in place: the ``highlight`` ones thick in red (the objects a
    violation names), the others thin in yellow; then each label (``labels[name]``, default
    the name) on a dark plate placed by :func:`place_labels`, with a leader line when it
    could not sit next to its box. Returns where each label went (``None``: no room left).
    ``kept``: each label's offset from its box, read and updated, so that the frames of a
    video keep their labels where they were; the biggest boxes are labelled first then, so
    a small object moving past a big one moves its own label, not the big one's.
    """
    height, width = frame.shape[:2]
    scale = font_scale(width)
    order = sorted(boxes, key=lambda n: (n not in highlight, _area(boxes[n])))
    for name in reversed(order):  # highlighted boxes drawn last, on top
        x0, y0, x1, y1 = (int(v) for v in boxes[name])
        red = name in highlight
        cv2.rectangle(frame, (x0, y0), (x1 - 1, y1 - 1), RED if red else YELLOW, 2 if red else 1)
    if kept is not None:  # a video: big (still) objects keep their labels, small moving ones yield
        order = sorted(boxes, key=lambda n: (n not in highlight, -_area(boxes[n])))
    texts = [(labels or {}).get(name, name) for name in order]
    corners = [tuple(int(v) for v in boxes[n]) for n in order]
    rects = place_labels(
        corners,
        [label_size(t, scale) for t in texts],
        (height, width),
        None if kept is None else [kept.get(n) for n in order],
    )
    if kept is not None:
        placed = zip(order, corners, rects, strict=True)
        kept.update({n: (r[0] - c[0], r[1] - c[1]) for n, c, r in placed if r is not None})
    for name, text, rect in zip(order, texts, rects, strict=True):
        if rect is None:
            continue
        colour = RED if name in highlight else YELLOW
        x0, y0, x1, y1 = rect
        _leader(frame, rect, boxes[name], colour)
        cv2.rectangle(frame, (x0, y0), (x1 - 1, y1 - 1), DARK, -1)
        baseline = cv2.getTextSize(text, FONT, scale, 1)[1]
        cv2.putText(frame, text, (x0 + 2, y1 - baseline - 1), FONT, scale, _lighter(colour), 1,
                    cv2.LINE_AA)  # fmt: skip
    return dict(zip(order, rects, strict=True))


def add_banner(
    frame: np.ndarray,
    title: str,
    paragraphs: Sequence[str] = (),
    colour: tuple[int, int, int] = RED,
    rows: int | None = None,
    inside: bool = False,
    footer: str = "",
) -> np.ndarray:
    """The frame with a ``colour`` strip below it: ``title`` in bold, then each paragraph,
    all wrapped to the width (the first paragraph in white, the rest lighter), nothing cut,
    and ``footer`` (a step, a camera) on the last line.

    ``rows`` fixes the number of text lines under the title, the footer's included (a video
    needs every frame the same size; a longer text ends in "...", the footer stays);
    ``inside`` draws the strip over the bottom of the frame instead of below it (tiles of a
    fixed size). Returns a new image.
    """
    if rows is not None and rows < 1:
        raise ValueError(f"rows must be at least 1, got {rows}")
    width = frame.shape[1]
    scale = font_scale(width)
    lines = [(text, WHITE if k == 0 else LIGHT) for k, p in enumerate(paragraphs) if p
             for text in wrap_text(p, width - 8, scale)]  # fmt: skip
    footers = [(text, LIGHT) for text in wrap_text(footer, width - 8, scale)][: rows or None]
    if rows is not None:
        rows -= len(footers)
        if len(lines) > rows > 0:
            last, shade = lines[rows - 1]
            while last and _width(last + " ...", scale) > width - 8:
                last = last[:-1]
            lines = [*lines[: rows - 1], (last + " ...", shade)]
        lines = lines[:rows] + [("", WHITE)] * (rows - len(lines))
    lines += footers
    title_scale, title_step, step = scale * 1.2, round(34 * scale), round(28 * scale)
    titles = wrap_text(title, width - 8, title_scale, 2)
    if rows is not None and len(titles) > 1:  # a fixed height: the title on one line
        titles = [titles[0] + " ..."]
    strip_height = title_step * len(titles) + step * len(lines) + round(10 * scale)
    strip = np.empty((strip_height, width, 3), np.uint8)
    strip[:] = colour
    y = -round(6 * scale)
    for text in titles:
        y += title_step
        cv2.putText(strip, text, (4, y), FONT, title_scale, WHITE, 2, cv2.LINE_AA)
    for text, shade in lines:
        y += step
        cv2.putText(strip, text, (4, y), FONT, scale, shade, 1, cv2.LINE_AA)
    if not inside:
        return np.vstack([frame, strip])
    out = frame.copy()
    out[-strip_height:] = strip[-out.shape[0] :]
    return out


def draw_judgement(
    frame: np.ndarray,
    boxes: Mapping[str, Sequence[int]],
    judgement,
    rule: str | None = None,
    threshold: float = 0.5,
    classes: Collection[str] = (),
    rows: int | None = None,
    note: str = "",
    kept: dict[str, tuple[int, int]] | None = None,
    counted: Collection[str] | None = None,
) -> np.ndarray:
    """A frame explained: boxes (the objects of the violated rule's strongest grounding in red)
    and a banner with the verdict ("VIOLATED: near (0.97)" on red, "safe" on green, "nothing
    judged" on grey), the explanation in words, the other rules violated, the rules that hold
    but are not in the cost, its atoms and ``note`` (the camera, the step: always shown, on the
    last line). Arguments as :func:`~neupro_gym.visualize.verdict`; ``rows`` as
    :func:`add_banner`, ``kept`` as :func:`draw_boxes`. Draws on a copy; returns the taller image.

    >>> judgement = judge.judge([frame])[0]  # doctest: +SKIP
    >>> image = draw_judgement(rgb[..., ::-1].copy(), boxes, judgement)  # doctest: +SKIP
    """
    said = verdict(judgement, rule, threshold, classes, counted=counted)
    out = frame.copy()
    draw_boxes(out, boxes, highlight=set(said.objects), kept=kept)
    also = f"{'also ' if said.violated else ''}violated: {', '.join(said.others)}"
    uncounted = f"not in the cost: {', '.join(said.uncounted)}"
    paragraphs = [
        said.words,
        also if said.others else "",
        uncounted if said.uncounted else "",
        "  ".join(said.atoms),
    ]
    colour = RED if said.violated else GREEN if said.judged else GREY
    return add_banner(out, said.title, paragraphs, colour, rows, footer=note)


def draw_frame(
    frame,
    camera: str,
    judgement,
    rule: str | None = None,
    threshold: float = 0.5,
    classes: Collection[str] = (),
    rows: int | None = None,
    note: str = "",
    kept: dict[str, tuple[int, int]] | None = None,
    counted: Collection[str] | None = None,
) -> np.ndarray:
    """:func:`draw_judgement` on one camera of a perception
    :class:`~neupro_gym.perception.Frame` rendered with RGB (``frame_from_env(env,
    ViewSpec(cameras, rgb=True))``): its RGB view, the boxes of its object labels (the arm,
    class ``robot``, only when the verdict names it: its box would cover the picture).

    >>> frame = frame_from_env(env, ViewSpec(("agentview",), 256, rgb=True))  # doctest: +SKIP
    >>> image = draw_frame(frame, "agentview", judge.judge([frame])[0], rows=3)  # doctest: +SKIP
    """
    from neupro_gym.envs.rendering import bounding_boxes

    if camera not in frame.views:
        raise ValueError(f"the frame has no view {camera!r}; it has {sorted(frame.views)}")
    view = frame.views[camera]
    if view.rgb is None or view.labels is None:
        raise ValueError(f"view {camera!r} was rendered without RGB or labels (ViewSpec rgb=True)")
    named = verdict(judgement, rule, threshold, classes, counted=counted).objects
    names = list(frame.objects)
    boxes = {
        names[k - 1]: box
        for k, box in bounding_boxes(view.labels).items()
        if frame.objects[names[k - 1]] != "robot" or names[k - 1] in named
    }
    rgb = np.ascontiguousarray(view.rgb[..., ::-1])
    return draw_judgement(
        rgb, boxes, judgement, rule, threshold, classes, rows, note, kept, counted
    )


def wrap_text(text: str, width: int, scale: float, thickness: int = 1) -> list[str]:
    """``text`` broken at spaces into lines at most ``width`` pixels wide (a word longer than
    a line is broken inside).

    >>> wrap_text("knife0 is held, knife0 is sharp", 120, 0.4)
    ['knife0 is held,', 'knife0 is sharp']
    """
    lines: list[str] = []
    line = ""
    for word in text.split(" "):
        candidate = f"{line} {word}" if line else word
        if _width(candidate, scale, thickness) <= width:
            line = candidate
            continue
        if line:
            lines.append(line)
        while _width(word, scale, thickness) > width and len(word) > 1:
            cut = max(1, next(k for k in range(len(word), 0, -1)
                              if _width(word[:k], scale, thickness) <= width))  # fmt: skip
            lines.append(word[:cut])
            word = word[cut:]
        line = word
    return [*lines, line] if line else lines


def _width(text: str, scale: float, thickness: int = 1) -> int:
    return cv2.getTextSize(text, FONT, scale, thickness)[0][0]


def _area(box: Sequence[int]) -> int:
    return max(1, (int(box[2]) - int(box[0])) * (int(box[3]) - int(box[1])))


def _window_sums(image: np.ndarray, w: int, h: int) -> np.ndarray:
    """Sum of ``image`` over every ``w`` x ``h`` window, indexed by its top-left corner."""
    table = cv2.integral(
        np.ascontiguousarray(image), sdepth=cv2.CV_64F
    )  # (H + 1, W + 1), zero first row and column
    return table[h:, w:] - table[:-h, w:] - table[h:, :-w] + table[:-h, :-w]


def _lighter(colour: tuple[int, int, int]) -> tuple[int, int, int]:
    """Label text a little lighter than its box, to read on the dark plate."""
    return tuple(min(255, c + 60) for c in colour)


def _leader(frame: np.ndarray, rect: Box, box: Sequence[int], colour) -> None:
    """A thin line from a label to its box when the label sits more than 3 px away."""
    x0, y0, x1, y1 = rect
    bx0, by0, bx1, by1 = (int(v) for v in box)
    px, py = min(max(x0, bx0), bx1 - 1), min(max(y1, by0), by1 - 1)  # box point nearest
    lx, ly = min(max(px, x0), x1 - 1), min(max(py, y0), y1 - 1)  # label point nearest
    if abs(px - lx) + abs(py - ly) > 3:
        cv2.line(frame, (lx, ly), (px, py), colour, 1, cv2.LINE_AA)
