"""Pictures of the tree model's partition, drawn headless with matplotlib's Agg backend, and their TensorBoard callback.

:func:`render_partition` draws the tree model's partition of a 2-D state space (``TreeModel.partition_2d()``);
``PartitionRenderer`` draws many such pictures reusing one figure, as :class:`TreePartitionImageCallback` does.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.logger import Image, TensorBoardOutputFormat

from sb3_ertsq.callbacks.metrics import TENSORBOARD_ONLY, PeriodicCallback
from sb3_ertsq.core.validation import check_int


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


class TreePartitionImageCallback(PeriodicCallback):
    """Records an image of the tree model's partition of a 2-D state space (TensorBoard only).

    Every ``freq`` calls, if the tree has changed since the last image, the partition is drawn and recorded as SB3's
    ``Image(array, "HWC")`` under ``key`` (written at the logger's next dump); at the end of training the final
    partition (or the image still waiting for a dump) is written straight to the TensorBoard outputs. The model must
    have ``tree_model.partition_2d()``, ``tree_model.n_leaves`` and ``grid`` (the state bounds ``low``/``high``). An
    image takes a few milliseconds; images are skipped while drawing has taken more than ``max_time_fraction`` of the
    training time.

    :param freq: consider an image every ``freq`` calls (>= 1)
    :param key: the logger key (TensorBoard image tag)
    :param size: the image's (width, height) in pixels
    :param dims: the two state dimensions drawn
    :param max_time_fraction: the largest share of the wall-clock time spent drawing (None: no limit)
    :param verbose: 0 silent, 1 info messages
    """

    def __init__(
        self,
        freq: int = 10_000,
        key: str = "tree/partition",
        size: tuple[int, int] = (400, 400),
        dims: tuple[int, int] = (0, 1),
        max_time_fraction: float | None = 0.02,
        verbose: int = 0,
    ) -> None:
        super().__init__(freq=freq, verbose=verbose)
        if max_time_fraction is not None and not 0.0 < max_time_fraction <= 1.0:
            raise ValueError(f"max_time_fraction must lie in (0, 1] or be None, got {max_time_fraction!r}")
        self.key = key
        self.size = size
        self.dims = dims
        self.max_time_fraction = max_time_fraction
        self.n_images = 0
        self._renderer: PartitionRenderer | None = None
        self._drawn: tuple[int, int] | None = None
        self._drawing_time = 0.0
        self._start = 0.0

    def _init_callback(self) -> None:
        if not hasattr(self.model, "tree_model"):
            raise TypeError(f"TreePartitionImageCallback needs a model with a tree_model, got {type(self.model).__name__}")

    def _on_training_start(self) -> None:
        if self._renderer is None:
            # matplotlib's import and the axes' first drawing (~0.5 s) stay out of the drawing-time budget
            self._renderer = self._make_renderer()
        self._drawn = None
        self._drawing_time = 0.0
        self._start = time.perf_counter()

    def _make_renderer(self) -> PartitionRenderer:
        grid: Any = self.model.grid  # type: ignore[attr-defined]
        dims = list(self.dims)
        return PartitionRenderer(
            np.asarray(grid.low, dtype=np.float64)[dims],
            np.asarray(grid.high, dtype=np.float64)[dims],
            size=self.size,
            labels=(f"state[{self.dims[0]}]", f"state[{self.dims[1]}]"),
        )

    def render(self) -> np.ndarray:
        """The partition image of the model's tree now, shape (height, width, 3) uint8."""
        model: Any = self.model
        tree = model.tree_model
        if self._renderer is None:
            self._renderer = self._make_renderer()
        try:
            boxes = tree.partition_2d(dims=self.dims)
        except TypeError:
            boxes = tree.partition_2d()
        title = f"{type(model).__name__}: {int(tree.n_leaves)} leaves, depth {int(tree.depth)}, t={model.num_timesteps}"
        return self._renderer(boxes, title)

    def _changed(self) -> bool:
        tree = self.model.tree_model  # type: ignore[attr-defined]
        return self._drawn != (int(tree.n_leaves), int(tree.depth))

    def _draw(self) -> np.ndarray:
        began = time.perf_counter()
        image = self.render()
        tree = self.model.tree_model  # type: ignore[attr-defined]
        self._drawn = (int(tree.n_leaves), int(tree.depth))
        self._drawing_time += time.perf_counter() - began
        self.n_images += 1
        return image

    def _on_step(self) -> bool:
        if not self._changed():
            return True
        if self.max_time_fraction is not None and self._drawn is not None:
            if self._drawing_time > self.max_time_fraction * (time.perf_counter() - self._start):
                return True
        self.logger.record(self.key, Image(self._draw(), "HWC"), exclude=TENSORBOARD_ONLY)
        return True

    def _on_training_end(self) -> None:
        # The last dump is behind us: the final partition goes straight to the TensorBoard outputs.
        outputs = [fmt for fmt in getattr(self.logger, "output_formats", ()) if isinstance(fmt, TensorBoardOutputFormat)]
        pending = getattr(self.logger, "name_to_value", {}).pop(self.key, None)
        getattr(self.logger, "name_to_excluded", {}).pop(self.key, None)
        image = Image(self._draw(), "HWC") if outputs and self._changed() else pending
        if outputs and isinstance(image, Image):
            for fmt in outputs:
                fmt.write({self.key: image}, {self.key: TENSORBOARD_ONLY}, step=self.model.num_timesteps)
