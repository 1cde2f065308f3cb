"""Fuzzing model files: whatever a file holds, ``load()`` returns a working model (it saves a file that loads back the
same and, on the env it was saved for, predicts and learns) or raises :class:`DamagedModelFileError`, never anything
else (no crash in a kernel, no MemoryError, no half-built model).

Three kinds of damage are drawn: a JSON entry of ``data`` replaced by any JSON value or removed, an array member
replaced by an array of another dtype, shape or values (NaN, infinities, huge and negative numbers), and bytes of the
zip overwritten or cut. The fast test draws 60 files per algorithm (360), the ``slow`` one 500 per algorithm (3,000).
"""

from __future__ import annotations

import functools
import inspect
import io
import json
import warnings
import zipfile
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from model_files import data_of, rewrite, saved

from sb3_ertsq import ERTSQ, DamagedModelFileError, DynaQ, ERQLearning, PrioritizedERTSQ, QLearning, TreeDynaQ

pytestmark = pytest.mark.timeout(1200, method="thread")  # a hang in load() is a failure, not a stalled suite

CLASSES = {cls.__name__: cls for cls in (QLearning, DynaQ, ERQLearning, TreeDynaQ, ERTSQ, PrioritizedERTSQ)}
SMALL = {"model_memory": 300, "state_memory": 400, "buffer_size": 300, "planning_steps": 3}


@functools.cache
def saved_file(name: str) -> bytes:
    """A small trained model of class ``name``, saved (once per test process)."""
    cls = CLASSES[name]
    accepted = inspect.signature(cls.__init__).parameters
    kwargs = {key: value for key, value in SMALL.items() if key in accepted}
    return saved(cls("MazeEnv-v0", seed=0, **kwargs).learn(600))


JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.sampled_from([0, 1, -1, 2**31, 2**63, 10**30])
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8)
    | st.fixed_dictionaries({"float": st.sampled_from(["nan", "inf", "-inf"])}),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=12,
)


def json_paths(value: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to an entry of parsed JSON (keys of dicts, indices of lists)."""
    found = [path] if path else []
    if isinstance(value, dict):
        for key, item in value.items():
            found.extend(json_paths(item, (*path, key)))
    elif isinstance(value, list):
        for index, item in enumerate(value[:3]):
            found.extend(json_paths(item, (*path, index)))
    return found


def edited(data: dict[str, Any], path: tuple[Any, ...], value: Any, remove: bool) -> dict[str, Any]:
    data = json.loads(json.dumps(data))
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    if remove:
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    return data


def array_members(raw: bytes) -> list[str]:
    return sorted(name for name in zipfile.ZipFile(io.BytesIO(raw)).namelist() if name.endswith(".npy"))


# Each strategy draws a small description of the damage (so a failing case reads as what was done to the file), which
# damage() then applies to the saved file.
@st.composite
def array_damage(draw: st.DrawFn, name: str) -> tuple[Any, ...]:
    member = draw(st.sampled_from(array_members(saved_file(name))))
    original = np.load(io.BytesIO(zipfile.ZipFile(io.BytesIO(saved_file(name))).read(member)))
    dtype = draw(st.sampled_from([original.dtype.str, "<f8", "<f4", "<i8", "<i4", "|u1", "|b1"]))
    shape = draw(
        st.sampled_from([original.shape, (), (0,), (3,), original.shape[:1], (*original.shape, 1), original.shape[::-1]])
    )
    specials = [np.nan, np.inf, -np.inf, -1, 0, 2**31 - 1, 10**6, -(10**6), 1e300]
    edits = draw(st.lists(st.tuples(st.integers(0, 2**20), st.sampled_from(specials)), min_size=1, max_size=4))
    return ("array", member, dtype, shape, edits)


@st.composite
def json_damage(draw: st.DrawFn, name: str) -> tuple[Any, ...]:
    path = draw(st.sampled_from(json_paths(data_of(saved_file(name)))))
    remove = draw(st.booleans())
    return ("json", path, None if remove else draw(JSON), remove)


@st.composite
def byte_damage(draw: st.DrawFn, name: str) -> tuple[Any, ...]:
    size = len(saved_file(name))
    if draw(st.booleans()):
        return ("cut", draw(st.integers(0, size - 1)))
    return ("bytes", draw(st.lists(st.tuples(st.integers(0, size - 1), st.integers(0, 255)), min_size=1, max_size=8)))


def damage_of(name: str) -> st.SearchStrategy[tuple[Any, ...]]:
    """Damage to a saved model of class ``name``, of one of three kinds."""
    return st.one_of(json_damage(name), array_damage(name), byte_damage(name))


def damaged(name: str, damage: tuple[Any, ...]) -> bytes:
    raw, kind = saved_file(name), damage[0]
    if kind == "json":
        _, path, value, remove = damage
        return rewrite(raw, {"data": json.dumps(edited(data_of(raw), path, value, remove)).encode()})
    if kind == "array":
        _, member, dtype, shape, edits = damage
        original = np.load(io.BytesIO(zipfile.ZipFile(io.BytesIO(raw)).read(member)))
        array = np.resize(original, shape).astype(dtype)  # the original values where they fit, then the edits
        flat = array.reshape(-1)
        with np.errstate(invalid="ignore", over="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for index, value in edits if flat.size else []:
                flat[index % flat.size] = value if flat.dtype.kind == "f" else np.array(value).astype(flat.dtype)
        buffer = io.BytesIO()
        np.save(buffer, array)
        return rewrite(raw, {member: buffer.getvalue()})
    if kind == "cut":
        return raw[: damage[1]]
    content = bytearray(raw)
    for index, value in damage[1]:
        content[index] = value
    return bytes(content)


def check_loads_soundly_or_is_refused(name: str, content: bytes) -> None:
    cls = CLASSES[name]
    try:
        model = cls.load(io.BytesIO(content))
    except DamagedModelFileError as error:
        assert str(error) and "Traceback" not in str(error)
        return
    # what loads is a working model: it saves a file that loads back the same, and, where its spaces are still the
    # env's (an edited Box bound is a valid model of another env), it predicts and learns a little
    again = cls.load(io.BytesIO(saved(model)))
    assert np.array_equal(again.q_table, model.q_table)
    try:
        model.set_env("MazeEnv-v0")
    except ValueError as error:
        assert "does not match" in str(error) or "discretizes with" in str(error), error
        return
    observation = model.get_env().reset()
    action, _ = model.predict(observation, deterministic=True)
    assert model.action_space.contains(int(action[0]))
    model.learn(64, reset_num_timesteps=False)
    assert np.all(np.isfinite(model.q_table))


FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("name", CLASSES)
@FAST
@given(data=st.data())
def test_any_damage_loads_soundly_or_is_refused(name: str, data: st.DataObject) -> None:
    check_loads_soundly_or_is_refused(name, damaged(name, data.draw(damage_of(name))))


@pytest.mark.slow
@pytest.mark.parametrize("name", CLASSES)
@settings(FAST, max_examples=500)
@given(data=st.data())
def test_any_damage_loads_soundly_or_is_refused_thousands(name: str, data: st.DataObject) -> None:
    check_loads_soundly_or_is_refused(name, damaged(name, data.draw(damage_of(name))))
