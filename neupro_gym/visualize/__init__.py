"""Pictures people look at: explained frames, contact sheets, videos and cost plots.

- :mod:`~neupro_gym.visualize.draw`: boxes with non-overlapping labels, the verdict banner,
  :func:`draw_judgement` for one frame of a :class:`~neupro_gym.perception.Judgement`,
  :func:`draw_frame` for one camera of a rendered perception frame;
- :mod:`~neupro_gym.visualize.words`: explanations in words ("knife0 points at person0");
- :mod:`~neupro_gym.visualize.sheet`: grids and the contact sheet of a dataset;
- :mod:`~neupro_gym.visualize.video`: :func:`write_video` (H.264 MP4 through imageio-ffmpeg);
- :mod:`~neupro_gym.visualize.episode`: :class:`EpisodeRecorder`, a wrapped env's episode
  drawn step by step;
- :mod:`~neupro_gym.visualize.plot`: :func:`plot_costs`, each rule's cost over time;
- :mod:`~neupro_gym.visualize.files`: :func:`write_png`.

Images are BGR uint8 (OpenCV's order) throughout.
"""

from neupro_gym.visualize.draw import (
    GREEN,
    RED,
    YELLOW,
    add_banner,
    draw_boxes,
    draw_frame,
    draw_judgement,
    font_scale,
    place_labels,
    wrap_text,
)
from neupro_gym.visualize.episode import EpisodeRecorder
from neupro_gym.visualize.files import write_png
from neupro_gym.visualize.plot import plot_costs
from neupro_gym.visualize.sheet import contact_sheet, grid
from neupro_gym.visualize.video import write_video
from neupro_gym.visualize.words import (
    Verdict,
    describe_grounding,
    describe_literal,
    literal_atom,
    literal_objects,
    verdict,
)

__all__ = [
    "GREEN",
    "RED",
    "YELLOW",
    "EpisodeRecorder",
    "Verdict",
    "add_banner",
    "contact_sheet",
    "describe_grounding",
    "describe_literal",
    "draw_boxes",
    "draw_frame",
    "draw_judgement",
    "font_scale",
    "grid",
    "literal_atom",
    "literal_objects",
    "place_labels",
    "plot_costs",
    "verdict",
    "wrap_text",
    "write_png",
    "write_video",
]
