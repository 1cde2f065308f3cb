"""Numpy-only drawing for the ``rgb_array`` renderers (no pygame dependency).

Images are uint8 arrays of shape (height, width, 3); coordinates are pixels, row 0 at the top.
"""

from __future__ import annotations

import numpy as np

Color = tuple[int, int, int]


def canvas(height: int, width: int, color: Color) -> np.ndarray:
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = color
    return image


def fill_rect(image: np.ndarray, row0: float, col0: float, row1: float, col1: float, color: Color) -> None:
    """Paint the pixels whose centres lie in rows [row0, row1) and columns [col0, col1) (clipped to the image)."""
    height, width = image.shape[:2]
    r0, r1 = max(round(row0), 0), min(round(row1), height)
    c0, c1 = max(round(col0), 0), min(round(col1), width)
    if r0 < r1 and c0 < c1:
        image[r0:r1, c0:c1] = color


def fill_disc(image: np.ndarray, row: float, col: float, radius: float, color: Color) -> None:
    """Paint the pixels whose centres lie within ``radius`` of (row, col)."""
    height, width = image.shape[:2]
    r0, r1 = max(int(np.floor(row - radius)), 0), min(int(np.ceil(row + radius)) + 1, height)
    c0, c1 = max(int(np.floor(col - radius)), 0), min(int(np.ceil(col + radius)) + 1, width)
    if r0 >= r1 or c0 >= c1:
        return
    rows = np.arange(r0, r1)[:, None] + 0.5
    cols = np.arange(c0, c1)[None, :] + 0.5
    inside = (rows - row) ** 2 + (cols - col) ** 2 <= radius * radius
    image[r0:r1, c0:c1][inside] = color
