"""Hyperparameter files in rl-zoo3's format, and ``key=value`` overrides of them.

``sb3_ertsq/hyperparams/<algo>.yml`` maps env ids to the constructor keyword arguments of the algorithm, plus the
keys rl-zoo3 adds (:data:`EXTRA_KEYS`: ``policy``, ``n_timesteps``, ``n_envs``, ``env_kwargs``), so that rl-zoo3 reads
them as they are (docs/zoo.md). The files hold the paper's
settings (Tables I and III) for the built-in envs. A scheduled ``learning_rate`` or ``exploration_rate`` is written
as the model files write SB3's schedules, e.g. ``{schedule: LinearSchedule, start: 0.5, end: 0.05, end_fraction: 1.0}``.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from sb3_ertsq.common.save_util import SCHEDULED
from sb3_ertsq.common.schedules import schedule_from_json
from sb3_ertsq.core.validation import shown
from sb3_ertsq.experiment.registry import ExperimentError, algorithm_class

# Keys of an rl-zoo3-style entry that are not the algorithm's hyperparameters: the policy (rl-zoo3 names it in every
# entry; ours is always TabularPolicy, and callers pass the env first, where SB3 takes the policy), budget and envs.
EXTRA_KEYS = ("policy", "n_timesteps", "n_envs", "env_kwargs")
# Constructor arguments that a run sets itself (or that are not hyperparameters).
RESERVED = frozenset({"self", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model"})
HYPERPARAMS_ENV_VAR = "SB3_ERTSQ_HYPERPARAMS"


def hyperparams_dirs() -> list[Path]:
    """Where the per-algorithm YAML files are looked for, in order.

    ``$SB3_ERTSQ_HYPERPARAMS``, then the package's own ``sb3_ertsq/hyperparams`` (the same folder in a checkout,
    an editable install and a wheel).
    """
    found: list[Path] = []
    if os.environ.get(HYPERPARAMS_ENV_VAR):
        found.append(Path(os.environ[HYPERPARAMS_ENV_VAR]))
    found.append(Path(__file__).resolve().parents[1] / "hyperparams")
    return found


# Subfolders of the hyperparameter folders with entries for other settings than the top-level files' (e.g. the
# tile-coded entries of ``tile_coding/<algo>.yml``)
VARIANTS = ("tile_coding",)


def default_hyperparams_file(algo: str, variant: str | None = None) -> Path | None:
    """The ``<algo>.yml`` (``<variant>/<algo>.yml``) of the first folder of :func:`hyperparams_dirs` that has one."""
    for folder in hyperparams_dirs():
        candidate = (folder if variant is None else folder / variant) / f"{algo}.yml"
        if candidate.is_file():
            return candidate
    return None


def allowed_hyperparameters(cls: type) -> list[str]:
    """The keys a hyperparameter entry may hold for ``cls``: its constructor's kwargs plus :data:`EXTRA_KEYS`."""
    names = [name for name in inspect.signature(cls).parameters if name not in RESERVED]
    return [*dict.fromkeys([*names, *EXTRA_KEYS])]


# What a hyperparameter file or a -p value may hold: its text, and its values counted with every alias expanded (a
# 300-byte YAML "billion laughs" expands to 10^9 values once copied or printed; a real entry holds a few dozen).
MAX_YAML_BYTES = 2**20
MAX_YAML_VALUES = 100_000


def read_yaml(text: str, what: str) -> Any:
    """``text`` as YAML (safe_load), refused with ExperimentError when it is larger than :data:`MAX_YAML_BYTES` or
    expands, aliases followed, to more than :data:`MAX_YAML_VALUES` values. The aliases of safe_load share their
    objects, so the count is made before anything walks the values out (copying, printing, saving the config)."""
    if len(text) > MAX_YAML_BYTES:
        raise ExperimentError(f"{what}: {len(text)} characters of YAML, more than the {MAX_YAML_BYTES} allowed")
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ExperimentError(f"{what} is not valid YAML: {shown(str(error), 300)}") from error
    except RecursionError:
        raise ExperimentError(f"{what}: the YAML is nested too deep") from None
    if expanded_size(value) > MAX_YAML_VALUES:
        raise ExperimentError(f"{what}: the YAML expands, its aliases followed, to more than {MAX_YAML_VALUES} values")
    return value


def expanded_size(value: Any) -> int:
    """How many values ``value`` holds with every shared (aliased) object counted each time it appears; computed
    once per object, so a bomb is measured without being expanded."""
    sizes: dict[int, int] = {}
    order: list[Any] = []
    stack, seen = [value], set()
    while stack:  # children before parents, without recursion
        item = stack.pop()
        if id(item) in seen or not isinstance(item, (dict, list)):
            continue
        seen.add(id(item))
        order.append(item)
        stack.extend(item.values() if isinstance(item, dict) else item)

    def size(item: Any) -> int:
        return sizes.get(id(item), 1)

    for item in reversed(order):
        children = [*item.keys(), *item.values()] if isinstance(item, dict) else item
        sizes[id(item)] = min(1 + sum(size(child) for child in children), MAX_YAML_VALUES + 1)
    return size(value)


def parse_overrides(items: Sequence[str], flag: str = "-p") -> dict[str, Any]:
    """``["key=value", ...]`` (the values of ``flag``) as a dict, each value read as YAML (numbers, lists, booleans,
    null, strings)."""
    overrides: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ExperimentError(f"{flag} expects key=value, got {shown(item)}")
        overrides[key] = read_yaml(text, f"{flag} {shown(key)}") if text.strip() else None
    return overrides


def read_hyperparams_file(path: Path) -> dict[str, Any]:
    """The mapping of env ids to entries that ``path`` holds (an empty file holds none); ExperimentError otherwise."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ExperimentError(f"the hyperparameter file {path} is not UTF-8 text: {error}") from error
    except OSError as error:
        raise ExperimentError(f"cannot read the hyperparameter file {path}: {error}") from error
    content = read_yaml(text, f"the hyperparameter file {path}")
    if content is None:
        return {}
    if not isinstance(content, dict):
        raise ExperimentError(f"{path} must map env ids to hyperparameters, got {type(content).__name__}")
    return content


def load_hyperparams(path: Path | None, env_id: str) -> tuple[dict[str, Any], str | None]:
    """The YAML entry of ``env_id`` in ``path`` and a notice when there is none (the library defaults apply).

    :param path: an rl-zoo3-style file (a mapping of env ids to mappings), or None
    :param env_id: the env id
    :return: (the entry, a notice or None)
    """
    if path is None:
        return {}, "no hyperparameter file found; using the library defaults"
    content = read_hyperparams_file(path)
    if env_id not in content:
        known = ", ".join(map(str, content)) or "none"
        return {}, f"{path} has no entry for {env_id} (it has: {known}); using the library defaults"
    entry = content[env_id] or {}
    if not isinstance(entry, dict):
        raise ExperimentError(f"{path}: the entry of {env_id} must be a mapping, got {shown(entry)}")
    return dict(entry), None


def resolve_hyperparams(cls: type, entry: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``entry`` updated by ``overrides``; a key that ``cls`` does not take raises, naming it and the allowed ones."""
    merged = {**entry, **overrides}
    allowed = allowed_hyperparameters(cls)
    unknown = [key for key in merged if key not in allowed]
    if unknown:
        raise ExperimentError(
            f"unknown hyperparameter{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} for "
            f"{cls.__name__}; allowed: {', '.join(allowed)}"
        )
    for key in SCHEDULED:
        if isinstance(merged.get(key), dict):
            try:
                merged[key] = schedule_from_json(key, merged[key])
            except ValueError as error:
                raise ExperimentError(f"{key}: {error}") from error
    return merged


def paper_hyperparams(algo: str, env_id: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The constructor kwargs of ``<algo>.yml`` for ``env_id`` (the paper's settings), updated by ``overrides``.

    The rl-zoo3 keys (``policy``, ``n_timesteps``, ...) are left out: the result goes straight to the constructor,
    after the env (``ERTSQ(env_id, **settings)``).
    """
    path = default_hyperparams_file(algo)
    entry, notice = load_hyperparams(path, env_id)
    if notice is not None:
        raise ExperimentError(notice)
    settings = resolve_hyperparams(algorithm_class(algo), entry, overrides or {})
    for key in EXTRA_KEYS:
        settings.pop(key, None)
    return settings
