"""Tile coding (Sutton & Barto 2018, section 9.5.4): k offset uniform tilings, Q(s, a) the sum of the active tiles'.

Each of the ``tilings`` k tilings cuts the grid's box [low, high] into ``tiles[d]`` intervals per dimension, shifted
by a fraction of a tile so that the tilings overlap: tiling j is displaced by ((j · (2d + 1)) mod k) / k of a tile in
dimension d (the asymmetric displacements 1, 3, 5, ... the book recommends after Miller & Glanz, which avoid the
diagonal artefacts of equal offsets). A shifted tiling needs ``tiles[d] + 1`` tiles per dimension to cover the box;
a point outside it goes to the edge tile, as the grid's cells do.

A point activates one tile per tiling: k rows of the Q-table, each with weight 1, so that

    Q(s, a) = Σ_j w[tile_j(s), a]

and an eq. 3 update Q(s, a) <- Q(s, a) + β δ is the semi-gradient step of the book's eq. 9.7 with step size β / k on
each active tile's weight (:func:`~sb3_ertsq.representation.base.q_adjust`): the update moves Q(s, a) by exactly β δ
when the k tiles are distinct, and generalizes to every point sharing some of them. ``initial_q_value`` is spread over
the k tiles (each weight v / k), so that an untouched Q(s, a) is v: optimistic initial values work as on the grid.

Rows are numbered tiling by tiling, each tiling row-major (first dimension most significant); with ``size`` the tile
coordinates are hashed into ``size`` rows instead (the book's "hashing", for many dimensions), collisions shared.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numba as nb
import numpy as np
from numba.core.extending import overload
from numba.experimental import structref

from sb3_ertsq.core.structs import StructType, define_struct, make_struct
from sb3_ertsq.representation.base import (
    Representation,
    active_rows,
    q_adjust,
    q_max,
    q_refine,
    q_value,
    q_values,
    reads_points,
    row_of,
)
from sb3_ertsq.representation.uniform_grid import MAX_CELLS, normalize_bins

# ``meta`` slots of the compiled tile coding
META_TILING_SIZE = 0  # tiles in one tiling (exact numbering)
META_ROWS = 1  # rows of the table: k · tiling size, or the hashed size
META_HASHED = 2  # 1 when the tile coordinates are hashed into META_ROWS rows

# FNV-1a's 64-bit prime (wrapping int64 arithmetic) and a final avalanche, so nearby tiles spread over the rows
_HASH_PRIME = 1099511628211


@nb.njit(cache=True, error_model="numpy", inline="always")
def _mix(h: int) -> int:
    h ^= h >> 31
    h *= 0x5DEECE66D
    h ^= h >> 29
    return h


@nb.njit(cache=True, error_model="numpy")
def tile_rows(
    point: np.ndarray,
    low: np.ndarray,
    scale: np.ndarray,
    tiles: np.ndarray,
    offsets: np.ndarray,
    strides: np.ndarray,
    meta: np.ndarray,
    rows: np.ndarray,
) -> None:
    """The k active rows of ``point``, one per tiling, into ``rows`` (k,)."""
    tiling_size, n_rows, hashed = meta[META_TILING_SIZE], meta[META_ROWS], meta[META_HASHED]
    for j in range(offsets.shape[0]):
        index = 0
        h = j + 1
        for d in range(point.shape[0]):
            u = (point[d] - low[d]) * scale[d] + offsets[j, d]
            c = math.floor(u) if u == u else 0
            if c < 0:
                c = 0
            elif c > tiles[d]:
                c = tiles[d]
            index += c * strides[d]
            h = (h ^ c) * _HASH_PRIME
        if hashed:
            rows[j] = _mix(h) % n_rows
        else:
            rows[j] = j * tiling_size + index


@nb.njit(cache=True, error_model="numpy")
def tile_rows_batch(
    points: np.ndarray,
    low: np.ndarray,
    scale: np.ndarray,
    tiles: np.ndarray,
    offsets: np.ndarray,
    strides: np.ndarray,
    meta: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`tile_rows` of each point of ``points`` (n, d) into ``out`` (n, k)."""
    for n in range(points.shape[0]):
        tile_rows(points[n], low, scale, tiles, offsets, strides, meta, out[n])


@nb.njit(cache=True, error_model="numpy")
def _sum_rows(q: np.ndarray, rows: np.ndarray, out: np.ndarray) -> None:
    """``out[n, b] = Σ_j q[rows[n, j], b]``, summed in the order compiled code sums it."""
    for n in range(rows.shape[0]):
        for b in range(q.shape[1]):
            out[n, b] = summed(q, rows[n], b)


@structref.register
class TileCodingArraysType(StructType):
    pass


class TileCodingArrays(structref.StructRefProxy):
    """Tile coding as compiled code takes it: ``low``, ``scale`` (tiles per unit) (d,) float64, ``tiles`` and
    ``strides`` (d,) int64, ``offsets`` (k, d) float64 in tiles, ``meta`` (3,) int64 (tiling size, rows, hashed)
    and the scratch ``rows`` (k,) int64 of the point last coded."""


define_struct(TileCodingArrays, TileCodingArraysType, ("low", "scale", "tiles", "offsets", "strides", "meta", "rows"))


@nb.njit(cache=True, error_model="numpy", inline="always")
def summed(q: np.ndarray, rows: np.ndarray, action: int) -> float:
    """Σ_j q[rows[j], action]: Q(s, a) of the state whose active rows are ``rows``, summed in tiling order."""
    value = 0.0
    for j in range(rows.shape[0]):
        value += q[rows[j], action]
    return value


@nb.njit(cache=True, error_model="numpy", inline="always")
def _code(representation: Any, point: np.ndarray) -> np.ndarray:
    r = representation
    tile_rows(point, r.low, r.scale, r.tiles, r.offsets, r.strides, r.meta, r.rows)
    return r.rows


@overload(active_rows)
def _tiles_active_rows(representation: Any, point: Any, rows: Any, weights: Any) -> Any:
    if not isinstance(representation, TileCodingArraysType):
        return None

    def impl(representation: Any, point: Any, rows: Any, weights: Any) -> int:
        coded = _code(representation, point)
        for j in range(coded.shape[0]):
            rows[j] = coded[j]
            weights[j] = 1.0
        return coded.shape[0]

    return impl


@overload(row_of)
def _tiles_row_of(representation: Any, point: Any) -> Any:
    if isinstance(representation, TileCodingArraysType):
        raise TypeError("tile coding activates several rows per point: use active_rows")
    return None


@overload(q_value)
def _tiles_q_value(representation: Any, q: Any, cell: Any, point: Any, action: Any) -> Any:
    if not isinstance(representation, TileCodingArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any, action: Any) -> float:
        return summed(q, _code(representation, point), action)

    return impl


@overload(q_values)
def _tiles_q_values(representation: Any, q: Any, cell: Any, point: Any, out: Any) -> Any:
    if not isinstance(representation, TileCodingArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any, out: Any) -> None:
        coded = _code(representation, point)
        for b in range(q.shape[1]):
            out[b] = summed(q, coded, b)

    return impl


@overload(q_max)
def _tiles_q_max(representation: Any, q: Any, cell: Any, point: Any) -> Any:
    if not isinstance(representation, TileCodingArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any) -> float:
        coded = _code(representation, point)
        best = -math.inf
        for b in range(q.shape[1]):
            value = summed(q, coded, b)
            if value > best:
                best = value
        return best

    return impl


@overload(q_adjust)
def _tiles_q_adjust(representation: Any, q: Any, cell: Any, point: Any, action: Any, current: Any, step: Any) -> Any:
    if not isinstance(representation, TileCodingArraysType):
        return None

    def impl(representation: Any, q: Any, cell: Any, point: Any, action: Any, current: Any, step: Any) -> None:
        # the semi-gradient step (S&B eq. 9.7): each active tile's weight moves by step / k
        coded = _code(representation, point)
        share = step / coded.shape[0]
        for j in range(coded.shape[0]):
            q[coded[j], action] += share

    return impl


@overload(q_refine, inline="always")
def _tiles_q_refine(representation: Any, q: Any, first_new: Any, n_nodes: Any) -> Any:
    if not isinstance(representation, TileCodingArraysType):
        return None

    def impl(representation: Any, q: Any, first_new: Any, n_nodes: Any) -> None:
        pass  # not the model's partition: a split changes nothing here

    return impl


@overload(reads_points, inline="always")
def _tiles_reads_points(representation: Any) -> Any:
    if not isinstance(representation, TileCodingArraysType):
        return None

    def impl(representation: Any) -> bool:
        return True

    return impl


def normalize_tiles(tiles: int | Sequence[int] | np.ndarray, n_dims: int) -> np.ndarray:
    """``tiles`` (intervals per dimension of one tiling) as int64 (d,); errors name the offending value."""
    try:
        return normalize_bins(tiles, n_dims)
    except (TypeError, ValueError) as error:
        raise type(error)(str(error).replace("bins", "tiles")) from None


class TileCoding(Representation):
    """``tilings`` offset tilings of ``tiles[d]`` intervals per dimension over ``[low, high]`` (module docstring).

    :param tilings: k, the number of tilings (>= 1); each point activates k rows
    :param tiles: intervals per dimension of one tiling: one int for all, or one per dimension (each >= 1)
    :param low: lower bounds, shape (d,), finite
    :param high: upper bounds, shape (d,), finite and > low
    :param size: hash the tiles into this many rows (>= 1); None numbers every tile exactly
        (k · Π(tiles[d] + 1) rows)
    """

    def __init__(
        self,
        tilings: int,
        tiles: int | Sequence[int] | np.ndarray,
        low: Sequence[float] | np.ndarray,
        high: Sequence[float] | np.ndarray,
        size: int | None = None,
    ) -> None:
        if isinstance(tilings, bool) or not isinstance(tilings, (int, np.integer)) or not 1 <= int(tilings) <= 4096:
            raise ValueError(f"tilings must be an int in [1, 4096], got {tilings!r}")
        low_arr = np.asarray(low, dtype=np.float64).ravel()
        high_arr = np.asarray(high, dtype=np.float64).ravel()
        if low_arr.shape != high_arr.shape or low_arr.size == 0:
            raise ValueError(f"low and high must be non-empty and of the same shape, got {low_arr.shape} and {high_arr.shape}")
        if not (np.all(np.isfinite(low_arr)) and np.all(np.isfinite(high_arr)) and np.all(high_arr > low_arr)):
            raise ValueError(f"tile coding needs finite bounds with high > low, got low={low_arr} high={high_arr}")
        self.tilings = int(tilings)
        self.tiles = normalize_tiles(tiles, low_arr.size)
        self.low = low_arr
        self.high = high_arr
        per_dim = [int(t) + 1 for t in self.tiles]
        self.tiling_size = math.prod(per_dim)
        exact_rows = self.tilings * self.tiling_size
        if size is None:
            if exact_rows > MAX_CELLS:
                raise ValueError(
                    f"{self.tilings} tilings of tiles {self.tiles.tolist()} have {exact_rows} tiles, more than any table "
                    f"can hold ({MAX_CELLS}); hash them into fewer rows with size="
                )
            self.size: int | None = None
            self._rows = exact_rows
        else:
            if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 1 <= int(size) <= MAX_CELLS:
                raise ValueError(f"size must be None or an int in [1, {MAX_CELLS}], got {size!r}")
            self.size = int(size)
            self._rows = self.size
        # tiles per unit of each dimension, and each tiling's displacement in tiles: ((j (2d + 1)) mod k) / k
        self.scale = self.tiles / (self.high - self.low)
        j, d = np.arange(self.tilings)[:, None], np.arange(low_arr.size)[None, :]
        self.offsets = ((j * (2 * d + 1)) % self.tilings) / self.tilings
        strides = np.ones(low_arr.size, dtype=np.int64)
        for i in range(low_arr.size - 2, -1, -1):
            strides[i] = strides[i + 1] * per_dim[i + 1]
        self.strides = strides
        self.meta = np.array([self.tiling_size, self._rows, 0 if self.size is None else 1], dtype=np.int64)

    @property
    def n_rows(self) -> int:
        return self._rows

    @property
    def n_dims(self) -> int:
        return int(self.low.size)

    @property
    def n_active(self) -> int:
        return self.tilings

    def kernel(self) -> Any:
        """Tile coding as compiled code takes it (a ``TileCodingArrays`` StructRef; made once per process)."""
        if getattr(self, "_kernel", None) is None:
            self._kernel = make_struct(
                TileCodingArrays,
                {
                    "low": self.low,
                    "scale": self.scale,
                    "tiles": self.tiles,
                    "offsets": self.offsets,
                    "strides": self.strides,
                    "meta": self.meta,
                    "rows": np.zeros(self.tilings, dtype=np.int64),
                },
            )
        return self._kernel

    def rows(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, self.n_dims)
        out = np.empty((points.shape[0], self.tilings), dtype=np.int64)
        tile_rows_batch(points, self.low, self.scale, self.tiles, self.offsets, self.strides, self.meta, out)
        return out, np.ones(out.shape)

    def action_values(self, q: np.ndarray, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
        rows, _ = self.rows(points)
        out = np.empty((rows.shape[0], q.shape[1]))
        _sum_rows(q, rows, out)
        return out

    def initial_weight(self, initial_q_value: float) -> float:
        """The weight of every tile for which an untouched Q(s, a) is ``initial_q_value``."""
        return initial_q_value / self.tilings

    def __getstate__(self) -> dict[str, Any]:
        return {name: value for name, value in self.__dict__.items() if name != "_kernel"}

    def __repr__(self) -> str:
        return (
            f"TileCoding(tilings={self.tilings}, tiles={self.tiles.tolist()}, low={self.low.tolist()}, "
            f"high={self.high.tolist()}, size={self.size})"
        )
