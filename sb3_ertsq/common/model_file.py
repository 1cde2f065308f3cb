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

Reading refuses, with :class:`DamagedModelFileError`, a file that is not a zip, lacks a member or holds one it should
not, holds an array that is not a plain numeric ``.npy`` or a pickled entry anywhere in its JSON. It is bounded: every
member's inflated size is checked, from its header, before it is read (the JSON at most :data:`MAX_DATA_BYTES` and
:data:`MAX_JSON_DEPTH` levels deep, an ``.npy`` exactly the bytes its own header declares, all arrays together within
the machine's memory), encrypted members and compression methods other than stored and deflated are refused unread,
and arrays are read into one buffer each, without a second copy. Files written by sb3_ertsq 0.1 (SB3's
own layout) load too: their JSON's pickled entries are the ones listed in :data:`LEGACY_PICKLED_KEYS`, all of them
rebuilt from the rest of the file, so they are skipped unread; their ``.pth`` arrays are read with
``torch.load(weights_only=True)``. Saving such a model again writes the current format.
"""

from __future__ import annotations

import io
import json
import math
import platform
import tokenize
import zipfile
import zlib
from dataclasses import dataclass
from typing import Any, BinaryIO

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_ertsq.core.validation import physical_memory, shown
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
# What a file may make the reader allocate or walk: the JSON member's size and nesting (a model's is a few kB and
# four levels deep), and the members it may hold besides the arrays (text SB3 writes, never read back).
MAX_DATA_BYTES = 16 * 2**20
MAX_JSON_DEPTH = 32
TEXT_MEMBERS = frozenset({"_stable_baselines3_version", "system_info.txt"})
LEGACY_TEXT_MEMBERS = TEXT_MEMBERS | {"pytorch_variables.pth"}
COMPRESSION_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflated"}
# What zipfile and numpy raise on a damaged archive or member: NotImplementedError for a zip feature it lacks (a
# "version 6.4" member), RuntimeError for one that needs a password.
ZIP_READ_ERRORS = (
    *(zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, ValueError),
    *(NotImplementedError, RuntimeError),
)
# Arrays are inflated this many bytes at a time into their buffers.
READ_CHUNK_BYTES = 2**22
# An .npy header longer than this is not one numpy writes (numpy's own reading limit is 10,000 bytes).
MAX_NPY_HEADER_BYTES = 10_000


class DamagedModelFileError(ValueError):
    """A model file that is truncated, corrupted, holds pickled data, or holds arrays that break the model's invariants."""


class WrongAlgorithmError(DamagedModelFileError):
    """A sound model file of another algorithm than the class asked to load it (``held``: the class name it holds)."""

    def __init__(self, origin: str, expected: str, held: Any) -> None:
        super().__init__(f"{origin} does not hold a {expected} model (it holds {held!r})")
        self.expected, self.held = expected, held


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
    """A description of a Box, Discrete, MultiDiscrete (flat), Tuple or Dict space that :func:`space_from_json`
    rebuilds exactly."""
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {key: space_to_json(sub) for key, sub in space.spaces.items()}}
    if isinstance(space, spaces.Tuple):
        return {"type": "Tuple", "spaces": [space_to_json(sub) for sub in space.spaces]}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.MultiBinary) and len(space.shape) == 1:
        return {"type": "MultiBinary", "n": int(space.shape[0])}
    if isinstance(space, spaces.MultiDiscrete) and space.nvec.ndim == 1:
        return {"type": "MultiDiscrete", "nvec": [int(n) for n in space.nvec], "start": [int(s) for s in space.start]}
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "low": to_json(space.low, "low"),
            "high": to_json(space.high, "high"),
            "shape": list(space.shape),
            "dtype": np.dtype(space.dtype).name,
        }
    raise TypeError(
        f"cannot describe the space {space} in a model file (Box, Discrete, flat MultiDiscrete and MultiBinary, "
        "Tuple and Dict can be)"
    )


def space_from_json(description: Any) -> spaces.Space:
    """The space a :func:`space_to_json` description stands for; ValueError for anything else (an entry of the wrong
    type, a size beyond int64, bounds whose shape is not the space's: a description is never broadcast)."""
    if not isinstance(description, dict) or description.get("type") not in SPACE_READERS:
        raise ValueError(f"not a space description: {shown(description)}")
    return SPACE_READERS[description["type"]](description)


def _dict_space(description: dict[str, Any]) -> spaces.Space:
    subspaces = description.get("spaces")
    if not isinstance(subspaces, dict):
        raise ValueError(f"a Dict space's 'spaces' must be an object, got {shown(subspaces)}")
    return spaces.Dict({key: space_from_json(sub) for key, sub in subspaces.items()})


def _tuple_space(description: dict[str, Any]) -> spaces.Space:
    parts = description.get("spaces")
    if not isinstance(parts, list) or not parts:
        raise ValueError(f"a Tuple space's 'spaces' must be a non-empty list, got {shown(parts)}")
    return spaces.Tuple([space_from_json(sub) for sub in parts])


def _discrete_space(description: dict[str, Any]) -> spaces.Space:
    n, start = _json_int(description, "n", 1), _json_int(description, "start", -(2**62))
    return spaces.Discrete(n, start=start)


def _multi_discrete_space(description: dict[str, Any]) -> spaces.Space:
    nvec, firsts = description.get("nvec"), description.get("start")
    if not (isinstance(nvec, list) and isinstance(firsts, list) and 0 < len(nvec) == len(firsts) <= 64):
        raise ValueError(f"a MultiDiscrete space needs lists 'nvec' and 'start' of one length, got {shown(description)}")
    sizes = [_json_int({"n": n}, "n", 1) for n in nvec]
    starts = [_json_int({"start": value}, "start", -(2**62)) for value in firsts]
    return spaces.MultiDiscrete(sizes, start=starts)


def _multi_binary_space(description: dict[str, Any]) -> spaces.Space:
    n = description.get("n")
    if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 64):  # (2**64 values: no table holds more)
        raise ValueError(f"a MultiBinary space's n must be an int in [1, 64], got {shown(n)}")
    return spaces.MultiBinary(n)


def _box_space(description: dict[str, Any]) -> spaces.Space:
    dtype_name = description.get("dtype")
    if dtype_name not in NUMERIC_DTYPES:
        raise ValueError(f"a Box's dtype must be one of {sorted(NUMERIC_DTYPES)}, got {shown(dtype_name)}")
    shape = description.get("shape")
    if not isinstance(shape, list) or len(shape) > 32 or not all(_is_int(n) and 0 <= n < 2**31 for n in shape):
        raise ValueError(f"a Box's shape must be a list of non-negative ints, got {shown(shape)}")
    bounds = []
    for name in ("low", "high"):
        try:
            with np.errstate(over="raise", invalid="raise"):
                array = np.asarray(from_json(description.get(name)), dtype=np.dtype(dtype_name))
        except (TypeError, OverflowError, ArithmeticError) as error:
            raise ValueError(f"a Box's {name} is not an array of {dtype_name}: {error}") from None
        if array.shape != tuple(shape) or (array.dtype.kind == "f" and np.isnan(array).any()):
            raise ValueError(f"a Box's {name} must be a {shape} array of numbers, got {shown(description.get(name))}")
        bounds.append(array)
    return spaces.Box(low=bounds[0], high=bounds[1], shape=tuple(shape), dtype=np.dtype(dtype_name))


# The kinds of space a model file describes, and how each is read back
SPACE_READERS = {
    "Dict": _dict_space,
    "Tuple": _tuple_space,
    "Discrete": _discrete_space,
    "MultiDiscrete": _multi_discrete_space,
    "MultiBinary": _multi_binary_space,
    "Box": _box_space,
}
# The dtypes a Box in a model file may have (space_to_json writes np.dtype(...).name).
NUMERIC_DTYPES = frozenset(
    {f"float{bits}" for bits in (16, 32, 64)} | {f"{sign}int{bits}" for sign in ("", "u") for bits in (8, 16, 32, 64)}
)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _json_int(description: dict[str, Any], key: str, least: int) -> int:
    value = description.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or not least <= value < 2**62:
        raise ValueError(f"a Discrete space's {key} must be an int in [{least}, 2**62), got {shown(value)}")
    return int(value)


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
def read_model_file(source: bytes | BinaryIO, origin: str, expected: str = "sb3_ertsq model") -> ModelFile:
    """The contents of a model file, or :class:`DamagedModelFileError` saying first what is wrong with it.

    :param source: the file's bytes, or the file itself opened for binary reading (seekable: it is read in place,
        never whole into memory)
    :param origin: the file's name, for messages
    :param expected: what the caller expects the file to hold (an algorithm's name), for messages
    """
    try:
        archive = zipfile.ZipFile(io.BytesIO(source) if isinstance(source, bytes) else source)
        infos = {info.filename: info for info in archive.infolist()}
        for info in infos.values():
            _check_member(info, origin)
        if DATA_MEMBER not in infos:
            raise DamagedModelFileError(f"{origin} does not hold a {expected}: it has no '{DATA_MEMBER}' member")
        if infos[DATA_MEMBER].file_size > MAX_DATA_BYTES:
            raise DamagedModelFileError(
                f"{origin}: the '{DATA_MEMBER}' member inflates to {infos[DATA_MEMBER].file_size} bytes, more than a model's "
                f"JSON can hold ({MAX_DATA_BYTES})"
            )
        data = json.loads(archive.read(DATA_MEMBER).decode("utf-8"))
    except RecursionError:
        raise DamagedModelFileError(f"{origin}: the '{DATA_MEMBER}' member is nested too deep to be a model's JSON") from None
    except (*ZIP_READ_ERRORS, UnicodeDecodeError) as error:
        if isinstance(error, DamagedModelFileError):
            raise
        raise DamagedModelFileError(f"{origin} is not a readable model file (truncated or corrupted): {error}") from error
    if not isinstance(data, dict):
        raise DamagedModelFileError(f"{origin}: the '{DATA_MEMBER}' member is not a JSON object")
    if json_depth(data) > MAX_JSON_DEPTH:
        raise DamagedModelFileError(f"{origin}: the '{DATA_MEMBER}' member is nested deeper than {MAX_JSON_DEPTH} levels")
    with archive:
        if data.get("format") == FORMAT:
            return _read_current(archive, infos, data, origin)
        if "algorithm_name" in data and "_grid_bins" in data:
            return _read_legacy(archive, set(infos), data, origin)
    raise DamagedModelFileError(f"{origin} does not hold a {expected}: it is not an sb3_ertsq model file (no format stamp)")


def _check_member(info: zipfile.ZipInfo, origin: str) -> None:
    """Refuse, before it is read, a member that is encrypted or compressed in a way model files never are."""
    if info.flag_bits & 0x1:
        raise DamagedModelFileError(f"{origin}: the member {info.filename!r} is encrypted; model files never are")
    if info.compress_type not in COMPRESSION_METHODS:
        raise DamagedModelFileError(
            f"{origin}: the member {info.filename!r} uses compression method {info.compress_type}; model files use "
            f"{' or '.join(COMPRESSION_METHODS.values())} only"
        )


def json_depth(value: Any) -> int:
    """How deep parsed JSON nests (a scalar is 0), found without recursion."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is None:
            continue
        deepest = max(deepest, depth)
        stack.extend((child, depth + 1) for child in children)
    return deepest


def _refuse_pickles(data: dict[str, Any], origin: str, allowed: frozenset[str] = frozenset()) -> None:
    found = [where for where in pickled_entries(data) if where.removeprefix("data.") not in allowed]
    if found:
        raise DamagedModelFileError(
            f"{origin} holds pickled data at {', '.join(found)}: sb3_ertsq model files never need pickles, and loading "
            "one could run code from the file, so it is refused (nothing was unpickled)"
        )


def _read_current(archive: zipfile.ZipFile, infos: dict[str, zipfile.ZipInfo], data: dict[str, Any], origin: str) -> ModelFile:
    version = data.get("format_version")
    if version != FORMAT_VERSION:
        raise DamagedModelFileError(
            f"{origin} is in format version {version!r}; this sb3_ertsq ({__version__}) reads version {FORMAT_VERSION}"
        )
    _refuse_pickles(data, origin)
    members = []
    for name, info in sorted(infos.items()):
        if name == DATA_MEMBER or name in TEXT_MEMBERS:
            continue
        parts = name.split("/")
        if len(parts) != 3 or parts[0] != "arrays" or parts[1] not in ARRAY_GROUPS or not parts[2].endswith(".npy"):
            raise DamagedModelFileError(f"{origin}: unexpected member {name!r} (refused unread)")
        members.append(info)
    # every header first, then the memory they ask for together (as the constructor checks a model's): nothing is
    # allocated for a file that is refused
    headers = {info.filename: _npy_header(archive, info, origin) for info in members}
    total, available = sum(info.file_size for info in members), physical_memory()
    if available is not None and total > available:
        raise DamagedModelFileError(
            f"{origin}: its arrays inflate to {total / 1e9:.3g} GB, more than this machine's {available / 1e9:.3g} GB"
        )
    arrays: dict[str, dict[str, np.ndarray]] = {group: {} for group in ARRAY_GROUPS}
    for info in members:
        _, group, name = info.filename.split("/")
        arrays[group][name.removesuffix(".npy")] = _read_npy(archive, info, headers[info.filename], origin)
    return ModelFile(from_json(data), arrays)


@dataclass(frozen=True)
class NpyHeader:
    """What an ``.npy`` member's header declares."""

    shape: tuple[int, ...]
    fortran_order: bool
    dtype: np.dtype
    data_offset: int  # the bytes of the magic string and header

    @property
    def data_bytes(self) -> int:
        return math.prod(self.shape) * self.dtype.itemsize


def _npy_header(archive: zipfile.ZipFile, info: zipfile.ZipInfo, origin: str) -> NpyHeader:
    """The header of an ``.npy`` member, read alone: a plain numeric dtype, declaring exactly the bytes the member
    holds after it (so that nothing larger than the member is ever allocated for it)."""
    member = info.filename
    try:
        with archive.open(info) as handle:
            version = np.lib.format.read_magic(handle)
            read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, fortran_order, dtype = read_header(handle, max_header_size=MAX_NPY_HEADER_BYTES)
            header = NpyHeader(tuple(int(n) for n in shape), bool(fortran_order), dtype, handle.tell())
    except (*ZIP_READ_ERRORS, tokenize.TokenError, SyntaxError) as error:  # numpy tokenizes a header it upgrades
        message = f"{origin}: {member} is not a plain array (damaged, or holding pickled objects): {error}"
        raise DamagedModelFileError(message) from error
    if dtype.hasobject or dtype.kind not in "biuf" or dtype.fields is not None:
        pickled = ": pickled objects, refused unread" if dtype.hasobject else ""
        raise DamagedModelFileError(f"{origin}: {member} is not a plain array of numbers (dtype {dtype}{pickled})")
    if header.data_offset + header.data_bytes != info.file_size:
        raise DamagedModelFileError(
            f"{origin}: {member} declares a {list(header.shape)} {dtype} array ({header.data_bytes} bytes) but holds "
            f"{info.file_size - header.data_offset} bytes of data"
        )
    return header


def _read_npy(archive: zipfile.ZipFile, info: zipfile.ZipInfo, header: NpyHeader, origin: str) -> np.ndarray:
    """The array of an ``.npy`` member whose header was checked, read into one writeable buffer (no second copy)."""
    try:
        with archive.open(info) as handle:
            handle.read(header.data_offset)
            buffer = bytearray(header.data_bytes)
            view, filled = memoryview(buffer), 0
            # in chunks into the one buffer (zipfile's readinto would read it whole into a temporary first); the read
            # past the end makes zipfile check the member's CRC
            while filled < header.data_bytes:
                chunk = handle.read(min(READ_CHUNK_BYTES, header.data_bytes - filled))
                if not chunk:
                    break
                view[filled : filled + len(chunk)] = chunk
                filled += len(chunk)
            if filled != header.data_bytes or handle.read(1):
                raise DamagedModelFileError(f"{origin}: {info.filename} does not hold the bytes its header declares")
    except ZIP_READ_ERRORS as error:
        if isinstance(error, DamagedModelFileError):
            raise
        raise DamagedModelFileError(f"{origin}: {info.filename} cannot be read (truncated or corrupted): {error}") from error
    return np.frombuffer(buffer, dtype=header.dtype).reshape(header.shape, order="F" if header.fortran_order else "C")


def _read_legacy(archive: zipfile.ZipFile, names: set[str], data: dict[str, Any], origin: str) -> ModelFile:
    # sb3_ertsq 0.1 wrote SB3's layout: pickled entries only where listed, each rebuilt from the rest, never read
    _refuse_pickles(data, origin, allowed=LEGACY_PICKLED_KEYS)
    plain = {key: value for key, value in data.items() if not (isinstance(value, dict) and PICKLED_MARKER in value)}
    arrays: dict[str, dict[str, np.ndarray]] = {}
    unexpected = sorted(names - {DATA_MEMBER, *LEGACY_TEXT_MEMBERS, *LEGACY_MEMBERS.values()})
    if unexpected:
        raise DamagedModelFileError(f"{origin}: unexpected members {unexpected} (refused unread)")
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
