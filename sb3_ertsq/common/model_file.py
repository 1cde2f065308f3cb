"""The model file: a zip of JSON and ``.npy`` arrays whose loading never unpickles anything.

SB3's model files keep every attribute that is not plain JSON as a cloudpickle blob (the spaces, the policy class,
the episode buffers), and its loader unpickles them, so a crafted file runs code on ``load()``. The algorithms here
are plain numbers and arrays, so their files need no pickle at all:

====================================  ===========================================================================
member                                content
====================================  ===========================================================================
``data``                              JSON: the format and its version, the algorithm, its constructor arguments,
                                      the grid, the spaces (described, not pickled) and the training counters
``arrays/<group>/<name>.npy``         each learned array (``policy``: the Q-table; ``learner_state``: the PRNG
                                      state and the model components' arrays), read with ``allow_pickle=False``
``_stable_baselines3_version``, ...   text, as SB3 writes it (never read back)
====================================  ===========================================================================

Reading refuses, with :class:`DamagedModelFileError`, a file that is not a zip, lacks a member, holds an array that
is not a plain numeric ``.npy`` or holds a pickled entry anywhere in its JSON. Files written by sb3_ertsq 0.1 (SB3's
own layout) load too: their JSON's pickled entries are the ones listed in :data:`LEGACY_PICKLED_KEYS`, all of them
rebuilt from the rest of the file, so they are skipped unread; their ``.pth`` arrays are read with
``torch.load(weights_only=True)``. Saving such a model again writes the current format.
"""

from __future__ import annotations

import io
import json
import math
import platform
import zipfile
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_ertsq.version import __version__

FORMAT = "sb3_ertsq model"
FORMAT_VERSION = 2
DATA_MEMBER = "data"
ARRAY_GROUPS = ("policy", "learner_state")
# The entries SB3's save pickled in files of sb3_ertsq 0.1: each is rebuilt from the rest of the file on load.
LEGACY_PICKLED_KEYS = frozenset(
    {"policy_class", "observation_space", "action_space", "ep_info_buffer", "ep_success_buffer", "bounds", "device"}
)
LEGACY_MEMBERS = {"policy": "policy.pth", "learner_state": "learner_state.pth"}
# SB3 marks a pickled JSON entry with this key.
PICKLED_MARKER = ":serialized:"


class DamagedModelFileError(ValueError):
    """A model file that is truncated, corrupted, holds pickled data, or holds arrays that break the model's invariants."""


@dataclass
class ModelFile:
    """What a model file holds: its JSON ``data`` and its arrays by group and name."""

    data: dict[str, Any]
    arrays: dict[str, dict[str, np.ndarray]]
    legacy: bool = False


# ---------------------------------------------------------------------------------------------------- JSON values
def to_json(value: Any, where: str) -> Any:
    """``value`` as plain JSON (numpy scalars and arrays, tuples become numbers and lists); anything else is refused."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        if not math.isfinite(number):
            return {"float": repr(number)}
        return number
    if isinstance(value, np.ndarray):
        return to_json(value.tolist(), where)
    if isinstance(value, (list, tuple)):
        return [to_json(item, f"{where}[{k}]") for k, item in enumerate(value)]
    if isinstance(value, dict):
        return {str(key): to_json(item, f"{where}.{key}") for key, item in value.items()}
    raise TypeError(f"{where} = {value!r} cannot be saved: sb3_ertsq model files hold numbers, strings, lists and dicts")


def from_json(value: Any) -> Any:
    """The inverse of :func:`to_json` for the one non-JSON case, non-finite floats (``{"float": "inf"}``)."""
    if isinstance(value, dict):
        if set(value) == {"float"} and value["float"] in ("inf", "-inf", "nan"):
            return float(value["float"])
        return {key: from_json(item) for key, item in value.items()}
    if isinstance(value, list):
        return [from_json(item) for item in value]
    return value


def space_to_json(space: spaces.Space) -> dict[str, Any]:
    """A description of a Box, Discrete or Dict space that :func:`space_from_json` rebuilds exactly."""
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {key: space_to_json(sub) for key, sub in space.spaces.items()}}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "low": to_json(space.low, "low"),
            "high": to_json(space.high, "high"),
            "shape": list(space.shape),
            "dtype": np.dtype(space.dtype).name,
        }
    raise TypeError(f"cannot describe the space {space} in a model file (Box, Discrete and Dict are supported)")


def space_from_json(description: Any) -> spaces.Space:
    """The space a :func:`space_to_json` description stands for; ValueError for anything else."""
    if not isinstance(description, dict) or description.get("type") not in ("Dict", "Discrete", "Box"):
        raise ValueError(f"not a space description: {description!r}")
    kind = description["type"]
    if kind == "Dict":
        return spaces.Dict({str(key): space_from_json(sub) for key, sub in dict(description["spaces"]).items()})
    if kind == "Discrete":
        return spaces.Discrete(int(description["n"]), start=int(description["start"]))
    dtype = np.dtype(str(description["dtype"]))
    if dtype.kind not in "fiu":
        raise ValueError(f"a Box of dtype {dtype} is not a numeric space")
    low = np.asarray(from_json(description["low"]), dtype=dtype)
    high = np.asarray(from_json(description["high"]), dtype=dtype)
    return spaces.Box(low=low, high=high, shape=tuple(int(n) for n in description["shape"]), dtype=dtype)


def pickled_entries(value: Any, where: str = "data") -> list[str]:
    """Where ``value`` (parsed JSON) holds an SB3 pickled entry (a dict with a ``:serialized:`` key)."""
    if isinstance(value, dict):
        found = [where] if PICKLED_MARKER in value else []
        for key, item in value.items():
            found.extend(pickled_entries(item, f"{where}.{key}"))
        return found
    if isinstance(value, list):
        return [entry for k, item in enumerate(value) for entry in pickled_entries(item, f"{where}[{k}]")]
    return []


# ---------------------------------------------------------------------------------------------------- writing
def write_model_file(handle: io.BufferedIOBase | Any, data: dict[str, Any], arrays: dict[str, dict[str, np.ndarray]]) -> None:
    """Write the zip: ``data`` as JSON (with the format stamp), every array as an ``.npy`` member."""
    stamped = {"format": FORMAT, "format_version": FORMAT_VERSION, "sb3_ertsq_version": __version__, **data}
    with zipfile.ZipFile(handle, mode="w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(DATA_MEMBER, json.dumps(to_json(stamped, "data"), indent=1))
        for group, named in arrays.items():
            for name, array in named.items():
                buffer = io.BytesIO()
                np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
                archive.writestr(f"arrays/{group}/{name}.npy", buffer.getvalue())
        archive.writestr("_stable_baselines3_version", _sb3_version())
        archive.writestr("system_info.txt", f"OS: {platform.platform()}\nPython: {platform.python_version()}\n")


def _sb3_version() -> str:
    import stable_baselines3

    return str(stable_baselines3.__version__)


# ---------------------------------------------------------------------------------------------------- reading
def read_model_file(raw: bytes, origin: str, expected: str = "sb3_ertsq model") -> ModelFile:
    """The contents of a model file, or :class:`DamagedModelFileError` saying first what is wrong with it.

    :param raw: the file's bytes
    :param origin: the file's name, for messages
    :param expected: what the caller expects the file to hold (an algorithm's name), for messages
    """
    try:
        archive = zipfile.ZipFile(io.BytesIO(raw))
        names = set(archive.namelist())
        if DATA_MEMBER not in names:
            raise DamagedModelFileError(f"{origin} does not hold a {expected}: it has no '{DATA_MEMBER}' member")
        data = json.loads(archive.read(DATA_MEMBER).decode("utf-8"))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, UnicodeDecodeError, ValueError) as error:
        if isinstance(error, DamagedModelFileError):
            raise
        raise DamagedModelFileError(f"{origin} is not a readable model file (truncated or corrupted): {error}") from error
    if not isinstance(data, dict):
        raise DamagedModelFileError(f"{origin}: the '{DATA_MEMBER}' member is not a JSON object")
    with archive:
        if data.get("format") == FORMAT:
            return _read_current(archive, names, data, origin)
        if "algorithm_name" in data and "_grid_bins" in data:
            return _read_legacy(archive, names, data, origin)
    raise DamagedModelFileError(f"{origin} does not hold a {expected}: it is not an sb3_ertsq model file (no format stamp)")


def _refuse_pickles(data: dict[str, Any], origin: str, allowed: frozenset[str] = frozenset()) -> None:
    found = [where for where in pickled_entries(data) if where.removeprefix("data.") not in allowed]
    if found:
        raise DamagedModelFileError(
            f"{origin} holds pickled data at {', '.join(found)}: sb3_ertsq model files never need pickles, and loading "
            "one could run code from the file, so it is refused (nothing was unpickled)"
        )


def _read_current(archive: zipfile.ZipFile, names: set[str], data: dict[str, Any], origin: str) -> ModelFile:
    version = data.get("format_version")
    if version != FORMAT_VERSION:
        raise DamagedModelFileError(
            f"{origin} is in format version {version!r}; this sb3_ertsq ({__version__}) reads version {FORMAT_VERSION}"
        )
    _refuse_pickles(data, origin)
    arrays: dict[str, dict[str, np.ndarray]] = {group: {} for group in ARRAY_GROUPS}
    for member in sorted(names):
        if not member.startswith("arrays/"):
            continue
        parts = member.split("/")
        if len(parts) != 3 or parts[1] not in ARRAY_GROUPS or not parts[2].endswith(".npy"):
            raise DamagedModelFileError(f"{origin}: unexpected member {member!r}")
        arrays[parts[1]][parts[2].removesuffix(".npy")] = _read_npy(archive, member, origin)
    return ModelFile(from_json(data), arrays)


def _read_npy(archive: zipfile.ZipFile, member: str, origin: str) -> np.ndarray:
    try:
        array = np.load(io.BytesIO(archive.read(member)), allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as error:
        message = f"{origin}: {member} is not a plain array (damaged, or holding pickled objects): {error}"
        raise DamagedModelFileError(message) from error
    if not isinstance(array, np.ndarray) or array.dtype.kind not in "biuf":
        raise DamagedModelFileError(f"{origin}: {member} is not a numeric array")
    return array


def _read_legacy(archive: zipfile.ZipFile, names: set[str], data: dict[str, Any], origin: str) -> ModelFile:
    # sb3_ertsq 0.1 wrote SB3's layout: pickled entries only where listed, each rebuilt from the rest, never read
    _refuse_pickles(data, origin, allowed=LEGACY_PICKLED_KEYS)
    plain = {key: value for key, value in data.items() if not (isinstance(value, dict) and PICKLED_MARKER in value)}
    arrays: dict[str, dict[str, np.ndarray]] = {}
    for group, member in LEGACY_MEMBERS.items():
        if member not in names:
            raise DamagedModelFileError(f"{origin} is not a readable model file: it has no '{member}' member")
        try:
            state = th.load(io.BytesIO(archive.read(member)), map_location="cpu", weights_only=True)
        except Exception as error:  # torch raises many kinds for damaged or unsafe content
            raise DamagedModelFileError(
                f"{origin}: {member} is damaged or holds objects other than arrays (refused without running them): {error}"
            ) from error
        if not isinstance(state, dict) or not all(isinstance(v, th.Tensor) for v in state.values()):
            raise DamagedModelFileError(f"{origin}: {member} does not hold a dict of arrays")
        prefix = "arrays." if group == "policy" else ""
        arrays[group] = {key.removeprefix(prefix): tensor.numpy().copy() for key, tensor in state.items()}
    return ModelFile(plain, arrays, legacy=True)
