"""Named numpy arrays in one block of shared memory that a second process maps by file descriptor.

The block is an anonymous memory file (``memfd_create`` on Linux; elsewhere a file in the temporary folder that is
unlinked the moment it is created). It never has a name under ``/dev/shm``, so no process death — of the learner,
the planner or both — can leave a segment behind: the memory is freed when the last process that maps it exits.
Python's ``multiprocessing.shared_memory`` is not used: on Python 3.11 its resource tracker unlinks or warns about
segments that an attaching process registered (CPython gh-82300).

The other process receives the descriptor over a ``multiprocessing`` connection (``reduction.send_handle``, which
works under every start method) and the :class:`BlockLayout` (names, dtypes, shapes, offsets) as plain data.
"""

from __future__ import annotations

import mmap
import os
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

# Every array starts on its own cache line, so that arrays written by different processes never share one.
ALIGNMENT = 64


class SharedMemoryError(OSError):
    """Shared memory for the planner could not be reserved (too little memory, or ``/dev/shm`` too small)."""


@dataclass(frozen=True)
class BlockLayout:
    """Where each array lies in the block: ``(name, dtype, shape, byte offset)``, and the block's size (the dtypes
    themselves, so that a structured record keeps its fields)."""

    entries: tuple[tuple[str, np.dtype, tuple[int, ...], int], ...]
    size: int

    @classmethod
    def of(cls, specs: Mapping[str, tuple[np.dtype, tuple[int, ...]]]) -> BlockLayout:
        entries, offset = [], 0
        for name, (dtype, shape) in specs.items():
            dtype = np.dtype(dtype)
            entries.append((name, dtype, tuple(int(n) for n in shape), offset))
            nbytes = dtype.itemsize * int(np.prod(shape, dtype=np.int64))
            offset += -(-max(nbytes, 1) // ALIGNMENT) * ALIGNMENT
        return cls(tuple(entries), max(offset, ALIGNMENT))


def available_memory() -> float:
    """Bytes of memory a new allocation can take now (MemAvailable on Linux; infinite where unknown)."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return float("inf")


def _anonymous_file(size: int) -> int:
    """A descriptor of ``size`` bytes of memory with no name anywhere, reserved now (not on first touch)."""
    # checked first: reserving more than there is would push the machine into its out-of-memory killer
    limit = min(available_memory(), _free_bytes("/dev/shm") if os.path.isdir("/dev/shm") else float("inf"))
    if size > limit:
        raise SharedMemoryError(
            12,
            f"could not reserve {size / 1e6:.1f} MB of shared memory for the planner process: only {limit / 1e6:.1f} MB "
            "are available (memory, and free space in /dev/shm). Free memory, enlarge /dev/shm (docker: --shm-size), "
            "or use planner='inline'",
        )
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("sb3_ertsq-planner", os.MFD_CLOEXEC)
        where = "memory (memfd)"
    else:  # pragma: no cover - macOS and other systems without memfd
        fd, path = tempfile.mkstemp(prefix="sb3_ertsq-planner-")
        os.unlink(path)
        where = f"the temporary folder {tempfile.gettempdir()}"
    try:
        os.ftruncate(fd, size)
        if hasattr(os, "posix_fallocate"):
            # reserve the pages now: a full tmpfs then fails here with ENOSPC, not later with SIGBUS on first write
            os.posix_fallocate(fd, 0, size)
    except OSError as error:
        os.close(fd)
        free = _free_bytes("/dev/shm" if sys.platform.startswith("linux") else tempfile.gettempdir())
        raise SharedMemoryError(
            error.errno,
            f"could not reserve {size / 1e6:.1f} MB of shared memory in {where} for the planner process "
            f"({os.strerror(error.errno or 0)}; {free / 1e6:.1f} MB free in /dev/shm or the temporary folder). "
            "Free memory, enlarge /dev/shm (docker: --shm-size), or use planner='inline'",
        ) from error
    return fd


def _free_bytes(folder: str) -> float:
    try:
        stats = os.statvfs(folder)
    except OSError:
        return float("nan")
    return float(stats.f_bavail * stats.f_frsize)


class SharedBlock:
    """Arrays in one shared mapping: :meth:`create` in the owner, :meth:`attach` in the other process."""

    def __init__(self, fd: int, layout: BlockLayout) -> None:
        self.fd = fd
        self.layout = layout
        self._map: mmap.mmap | None = mmap.mmap(fd, layout.size)
        self.arrays: dict[str, np.ndarray] = {
            name: np.frombuffer(
                self._map, dtype=np.dtype(dtype), count=int(np.prod(shape, dtype=np.int64)), offset=offset
            ).reshape(shape)
            for name, dtype, shape, offset in layout.entries
        }

    @classmethod
    def create(cls, specs: Mapping[str, tuple[np.dtype, tuple[int, ...]]]) -> SharedBlock:
        """A zero-filled block holding arrays of these dtypes and shapes."""
        layout = BlockLayout.of(specs)
        return cls(_anonymous_file(layout.size), layout)

    @classmethod
    def holding(cls, arrays: Mapping[str, np.ndarray]) -> SharedBlock:
        """A block holding copies of ``arrays``."""
        block = cls.create({name: (array.dtype, array.shape) for name, array in arrays.items()})
        for name, array in arrays.items():
            np.copyto(block.arrays[name], array)
        return block

    @classmethod
    def attach(cls, fd: int, layout: BlockLayout) -> SharedBlock:
        """The block of another process, from a descriptor received with ``multiprocessing.reduction.recv_handle``."""
        return cls(fd, layout)

    def close(self) -> None:
        """Drop this process's mapping and descriptor (the memory goes when no process maps it any more).

        Arrays still referenced elsewhere keep the mapping alive until they are collected.
        """
        self.arrays = {}
        if self._map is not None:
            try:
                self._map.close()
            except BufferError:
                pass  # views are still alive; the mapping goes with the last of them
            self._map = None
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
