"""Pictures of what the algorithms learn, drawn headless with matplotlib's Agg backend.

:func:`render_partition` draws the tree model's partition of a 2-D state space (``TreeModel.partition_2d()``);
:class:`PartitionRenderer` draws many such pictures reusing one figure (the TensorBoard image callback does).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_ertsq.common.validation import check_int


def _as_boxes(boxes: Any, dims: tuple[int, int] = (0, 1)) -> np.ndarray:
    """Leaf boxes as an (n, 4) float array [x_low, y_low, x_high, y_high], from that array or from (low, high) pairs."""
    if isinstance(boxes, np.ndarray) and boxes.ndim == 2 and boxes.shape[1] == 4:
        return boxes.astype(np.float64)
    rows = []
    for index, box in enumerate(boxes):
        if len(box) == 4 and np.ndim(box[0]) == 0:
            rows.append([float(v) for v in box])
            continue
        if len(box) != 2:
            raise ValueError(f"box {index} must be (x0, y0, x1, y1) or a (low, high) pair, got {box!r}")
        low, high = np.asarray(box[0], dtype=np.float64).ravel(), np.asarray(box[1], dtype=np.float64).ravel()
        if low.shape != high.shape or low.size <= max(dims):
            raise ValueError(f"box {index}: low and high must be vectors of length > {max(dims)}, got {box!r}")
        rows.append([low[dims[0]], low[dims[1]], high[dims[0]], high[dims[1]]])
    return np.asarray(rows, dtype=np.float64).reshape(-1, 4)


class PartitionRenderer:
    """Draws 2-D partitions with matplotlib's Agg backend (headless), reusing one figure and its drawn axes.

    :param low: the lower corner of the state space (x, y); box edges outside it (infinite ones too) are clipped
    :param high: the upper corner of the state space (x, y)
    :param size: the image's (width, height) in pixels
    :param labels: the axis labels
    """

    def __init__(
        self,
        low: Sequence[float] | np.ndarray,
        high: Sequence[float] | np.ndarray,
        size: tuple[int, int] = (400, 400),
        labels: tuple[str, str] = ("state[0]", "state[1]"),
    ) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import PolyCollection
        from matplotlib.figure import Figure

        self.low = np.asarray(low, dtype=np.float64).ravel()
        self.high = np.asarray(high, dtype=np.float64).ravel()
        finite = np.all(np.isfinite(self.low)) and np.all(np.isfinite(self.high))
        if self.low.shape != (2,) or self.high.shape != (2,) or not finite or not np.all(self.high > self.low):
            raise ValueError(f"low and high must be finite 2-D corners with high > low, got {low!r}, {high!r}")
        width, height = check_int("size[0]", size[0], 1), check_int("size[1]", size[1], 1)
        dpi = 100
        self.figure = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.figure)
        axes = self.figure.add_subplot()
        self.boxes = PolyCollection([], edgecolors="#1f3b73", linewidths=0.5)
        axes.add_collection(self.boxes)
        axes.set_xlim(self.low[0], self.high[0])
        axes.set_ylim(self.low[1], self.high[1])
        axes.set_xlabel(labels[0])
        axes.set_ylabel(labels[1])
        self.axes = axes
        self.title = axes.set_title("", fontsize=9)
        self.figure.subplots_adjust(left=0.2, right=0.96, bottom=0.13, top=0.91)
        # Axes, ticks and labels are drawn once (~17 ms); each image then blits the boxes and the title over them (2-8 ms).
        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)

    def __call__(self, boxes: Any, title: str | None = None) -> np.ndarray:
        """The image of ``boxes`` (see :func:`render_partition`), shape (height, width, 3), dtype uint8."""
        rects = np.clip(_as_boxes(boxes), np.tile(self.low, 2), np.tile(self.high, 2))
        # (n, 4, 2): the four corners of each box
        corners = np.stack([rects[:, [0, 1]], rects[:, [2, 1]], rects[:, [2, 3]], rects[:, [0, 3]]], axis=1)
        area = (rects[:, 2] - rects[:, 0]) * (rects[:, 3] - rects[:, 1]) / float(np.prod(self.high - self.low))
        # Small boxes (where the tree split most) are darker.
        shade = np.clip(-np.log10(np.maximum(area, 1e-12)) / 6.0, 0.0, 1.0)
        self.boxes.set_verts(list(corners))
        faces = np.column_stack([1.0 - 0.6 * shade, 1.0 - 0.45 * shade, np.ones_like(shade), np.ones_like(shade)])
        self.boxes.set_facecolor(faces)  # type: ignore[arg-type]
        self.title.set_text(f"{len(rects)} leaves" if title is None else title)
        self.canvas.restore_region(self._background)
        self.axes.draw_artist(self.boxes)
        self.axes.draw_artist(self.title)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def render_partition(
    boxes: Any,
    low: Sequence[float] | np.ndarray,
    high: Sequence[float] | np.ndarray,
    size: tuple[int, int] = (400, 400),
    title: str | None = None,
    labels: tuple[str, str] = ("state[0]", "state[1]"),
) -> np.ndarray:
    """Draw a 2-D partition (the tree model's leaves) with matplotlib's Agg backend, headless.

    :param boxes: the leaf boxes: an (n, 4) array of [x_low, y_low, x_high, y_high] (``TreeModel.partition_2d()``)
        or a sequence of ``(low, high)`` vector pairs (the first two dimensions are drawn)
    :param low: the lower corner of the state space (x, y); box edges outside it (infinite ones too) are clipped
    :param high: the upper corner of the state space (x, y)
    :param size: the image's (width, height) in pixels
    :param title: the title above the plot (None: the number of leaves)
    :param labels: the axis labels
    :return: the image, shape (height, width, 3), dtype uint8 (HWC, as SB3's ``Image(..., "HWC")`` expects)
    """
    return PartitionRenderer(low, high, size=size, labels=labels)(boxes, title)
