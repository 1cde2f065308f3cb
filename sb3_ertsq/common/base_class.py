"""The base class shared by every algorithm of the package: a tabular Q-function over discrete(·) behind SB3's API.

It owns what all the paper's methods share (Algorithm 2, steps 1-6): acting ε-greedily on s_t = discrete(i_t),
stepping the env, the Q-learning update of eq. 3, the SB3 plumbing (callbacks on every env step, Monitor statistics,
logger, progress bar), the refusal of non-finite steps, deferred Ctrl-C, and persistence through model files that never
unpickle (:mod:`sb3_ertsq.common.save_util`). A subclass adds its model components and one compiled per-step kernel
(:meth:`_component_specs`, :meth:`_step_kernel` and its record, :meth:`_hyperparameters`; docs/architecture.md).
"""

from __future__ import annotations

import io
import pathlib
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import safe_mean
from stable_baselines3.common.vec_env import VecEnv, unwrap_vec_normalize

from sb3_ertsq.callbacks.defaults import attach_default_callbacks, logger_writes
from sb3_ertsq.callbacks.periods import calls_until_due, needs_episode_ends, skip_calls
from sb3_ertsq.common import save_util
from sb3_ertsq.common.chunks import FIRST_CHUNK_STEPS, MAX_CHUNK_EPISODES, BoundChunks, bind_chunk, chunk_size
from sb3_ertsq.common.kernels import (
    N_STATS,
    STAT_PLANNING_TD,
    STAT_PLANNING_UPDATES,
    STAT_REAL_TD,
    STAT_REAL_UPDATES,
    epsilon_greedy,
    step_fault_message,
)
from sb3_ertsq.common.model_file import (
    DamagedModelFileError,
    ModelFile,
    WrongAlgorithmError,
    from_json,
    read_model_file,
    write_model_file,
)
from sb3_ertsq.common.policies import ArrayBank, TabularPolicy, q_table_shape
from sb3_ertsq.common.schedules import (
    SCHEDULE_REFRESH_STEPS,
    Schedule,
    check_schedule,
    exploration_schedule,
    schedule_value,
)
from sb3_ertsq.common.traces import trace_arrays
from sb3_ertsq.core.faults import NonFiniteValueError
from sb3_ertsq.core.files import atomic_write
from sb3_ertsq.core.interrupts import DeferredInterrupt
from sb3_ertsq.core.records import fill_record, new_record
from sb3_ertsq.core.rng import seed_state
from sb3_ertsq.core.structs import bind_kernel, make_struct
from sb3_ertsq.core.validation import check_int, check_memory, check_real, check_seed
from sb3_ertsq.models.component import ModelComponent
from sb3_ertsq.representation.base import Representation
from sb3_ertsq.representation.discrete_spaces import is_discrete_space, observation_points
from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY
from sb3_ertsq.representation.factory import check_policy_kwargs, make_representation
from sb3_ertsq.representation.uniform_grid import Bounds, UniformGrid
from sb3_ertsq.vec_env.env_util import make_discretized_vec_env
from sb3_ertsq.vec_env.transitions import TransitionSource, VecEnvTransitions
from sb3_ertsq.vec_env.util import describe_env, env_id_of, env_observation_space, max_episode_steps

SelfTabularAlgorithm = TypeVar("SelfTabularAlgorithm", bound="TabularAlgorithm")
ComponentT = TypeVar("ComponentT", bound=ModelComponent)


# learn() without total_timesteps: this many episodes at the env's time limit, or this many steps without one
EPISODES_IN_DEFAULT_BUDGET = 100
DEFAULT_BUDGET_WITHOUT_TIME_LIMIT = 100_000


class TabularAlgorithm(BaseAlgorithm):
    """Base of the tabular algorithms: ε-greedy Q-learning (eq. 3) on discrete(·), plus a subclass's planning.

    :param policy: the policy class or alias (only ``"TabularPolicy"``); an env id or env may be passed first
        instead, as in ``QLearning("MazeEnv-v0")``
    :param env: the env id, gymnasium env or VecEnv to learn from
    :param learning_rate: β of eq. 3, in (0, 1]: a constant or an SB3 schedule (a callable of the progress remaining)
    :param gamma: γ of eq. 3, in [0, 1]
    :param exploration_rate: ε of ε-greedy, in [0, 1]: a constant or an SB3 schedule
    :param exploration_fraction: with a value, ε follows DQN's schedule: linear from ``exploration_initial_eps`` to
        ``exploration_final_eps`` over this fraction of learning, then constant (None: ``exploration_rate``)
    :param exploration_initial_eps: ε at the start of DQN's schedule
    :param exploration_final_eps: ε at the end of DQN's schedule (None: ``exploration_rate``)
    :param bins: cells per state dimension of discrete(·); None uses the env's ``default_bins``, else 10
    :param bounds: ``(low, high)`` of the grid, overriding the observation bounds (needed for infinite ones)
    :param initial_q_value: the value every Q(s, a) starts from
    :param trace_decay: λ of Watkins's Q(λ) on the real transitions (replacing traces, cut at exploratory
        actions), in [0, 1); 0 is eq. 3's one-step update (sb3_ertsq.common.traces)
    :param stats_window_size: episodes averaged for ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean``
    :param tensorboard_log: the log folder for TensorBoard (None: no TensorBoard)
    :param policy_kwargs: extra arguments for the policy
    :param verbose: 0 silent, 1 training information, 2 debug
    :param seed: seed of every random draw (the model's own PRNG, the env and the action space), in [0, 2**32 - 1]
    :param device: kept for SB3 compatibility; tables live on the CPU
    :param _init_setup_model: whether to build the tables at construction (False when loading)
    """

    policy_aliases: ClassVar[dict[str, type[TabularPolicy]]] = {"TabularPolicy": TabularPolicy}  # type: ignore[assignment]
    # the StructRef of the step kernel's fields (sb3_ertsq.core.structs) and the record of its hyperparameters
    # (sb3_ertsq.core.records)
    step_struct: ClassVar[type]
    # the Q representations the algorithm can learn with (sb3_ertsq.representation.factory; the tree's partition is
    # the tree methods')
    q_representations: ClassVar[tuple[str, ...]] = ("grid", "tile_coding")
    # whether the algorithm's model learns on the continuous state (the tree methods': discrete spaces are refused)
    models_continuous_state: ClassVar[bool] = False
    hyperparameter_record: ClassVar[np.dtype]
    policy: TabularPolicy
    learner_state: ArrayBank

    def __init__(
        self,
        policy: str | type[TabularPolicy] | GymEnv = "TabularPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 0.5,
        gamma: float = 0.99,
        exploration_rate: float | Schedule = 0.1,
        exploration_fraction: float | None = None,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float | None = None,
        bins: int | Sequence[int] | None = None,
        bounds: Bounds | None = None,
        initial_q_value: float = 0.0,
        trace_decay: float = 0.0,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        # The env may come first: QLearning("MazeEnv-v0"), as with the design card's ERTSQ("MazeEnv-v0").
        if env is None and not isinstance(policy, type) and not (isinstance(policy, str) and policy in self.policy_aliases):
            policy, env = "TabularPolicy", policy
        if isinstance(policy, str) and policy not in self.policy_aliases:
            raise ValueError(f"unknown policy {policy!r}; {type(self).__name__} supports {list(self.policy_aliases)}")
        if str(device) not in ("auto", "cpu"):
            warnings.warn(f"{type(self).__name__} keeps its tables on the CPU; device={device!r} is ignored", stacklevel=2)
        self.gamma = check_real("gamma", gamma, 0.0, 1.0)
        self.exploration_rate = check_schedule("exploration_rate", exploration_rate, 0.0, 1.0)
        self.exploration_fraction = (
            None if exploration_fraction is None else check_real("exploration_fraction", exploration_fraction, 0.0, 1.0, True)
        )
        self.exploration_initial_eps = check_real("exploration_initial_eps", exploration_initial_eps, 0.0, 1.0)
        self.exploration_final_eps = (
            None if exploration_final_eps is None else check_real("exploration_final_eps", exploration_final_eps, 0.0, 1.0)
        )
        self.exploration_schedule = exploration_schedule(
            self.exploration_rate, self.exploration_fraction, self.exploration_initial_eps, self.exploration_final_eps
        )
        learning_rate = check_schedule("learning_rate", learning_rate, 0.0, 1.0, low_open=True)
        self.initial_q_value = check_real("initial_q_value", initial_q_value, -np.inf, np.inf, True, True)
        self.trace_decay = check_real("trace_decay", trace_decay, 0.0, 1.0, high_open=True)
        stats_window_size = check_int("stats_window_size", stats_window_size, 1)
        verbose = check_int("verbose", verbose, 0)
        seed = check_seed(seed, bits=32)  # SB3 seeds NumPy's global generator, which takes no other
        if tensorboard_log is not None and not isinstance(tensorboard_log, (str, pathlib.Path)):
            raise TypeError(f"tensorboard_log must be a folder path or None, got {tensorboard_log!r}")
        check_policy_kwargs(policy_kwargs, type(self).__name__, self.q_representations)
        self.bins = bins
        self.bounds = bounds
        self.algorithm_name = type(self).__name__
        grid: UniformGrid | None = None
        if env is not None:
            env, grid = make_discretized_vec_env(env, bins=bins, bounds=bounds)
        super().__init__(
            policy=policy,  # type: ignore[arg-type]
            env=env,
            learning_rate=learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device="cpu",
            support_multi_env=True,
            monitor_wrapper=False,
            seed=seed,
            supported_action_spaces=(gym.spaces.Discrete,),
        )
        self.env_id: str | None = None
        if grid is not None:
            self._set_grid(grid)
            self._adopt_spaces(env)  # type: ignore[arg-type]
            self.q_representation()  # a representation that does not fit the grid is refused here
        self._transient_reset()
        self._update_schedules()
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ set-up
    def _set_grid(self, grid: UniformGrid) -> None:
        # Plain lists of Python ints/floats: saved in the model file's JSON exactly, never pickled.
        self._grid_bins = [int(b) for b in grid.bins]
        self._grid_low = [float(x) for x in grid.low]
        self._grid_high = [float(x) for x in grid.high]

    def q_representation(self) -> Representation:
        """How this model represents Q (``policy_kwargs``' ``representation``; the grid by default), over its grid."""
        kwargs = self.policy_kwargs or {}
        return make_representation(kwargs.get("representation", "grid"), kwargs.get("representation_kwargs"), self.grid)

    @property
    def grid(self) -> UniformGrid:
        """The grid of discrete(·) this model's Q-table is indexed by."""
        return UniformGrid(self._grid_bins, self._grid_low, self._grid_high)

    def _adopt_spaces(self, venv: VecEnv) -> None:
        """The model's spaces are its env's own, as SB3 users expect (``model.observation_space ==
        env.observation_space``); the discretized space ``{"state", "cell"}`` of the table is the policy's."""
        space = env_observation_space(venv)
        if self.models_continuous_state and is_discrete_space(space):
            raise TypeError(
                f"{type(self).__name__}'s tree models the continuous state to split it; {describe_env(venv)}'s observation "
                f"space {space} is discrete, a table already: use QLearning, ERQLearning or DynaQ on it"
            )
        self._discretized_space = venv.observation_space
        self.observation_space = space
        self.env_id = env_id_of(venv)

    @property
    def discretized_observation_space(self) -> gym.spaces.Dict:
        """The observations of the env after discrete(·): ``{"state": Box (float64), "cell": Discrete(n_cells)}``."""
        return self._discretized_space  # type: ignore[return-value]

    def _transient_reset(self) -> None:
        self._source: TransitionSource | None = None
        self._source_env: VecEnv | None = None
        # (the observation, the actions chosen for it) when the last learn() ended after a whole step
        self._pending_actions: tuple[Any, np.ndarray] | None = None
        # i_t of the step under way (the states a refused step's error reads Q at)
        self._step_state = np.zeros((0, 0))
        # the eligibility traces (trace_decay > 0), per env copy; made at the first learn()
        self._trace_state: dict[str, np.ndarray] | None = None

    def _setup_model(self) -> None:
        if not hasattr(self, "_grid_bins"):
            raise ValueError(f"{type(self).__name__} needs an env to size its tables (pass env=...)")
        specs = self._component_specs()
        self._check_memory(specs)
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(  # type: ignore[assignment]
            self._discretized_space,
            self.action_space,
            grid_bins=self._grid_bins,
            grid_low=self._grid_low,
            grid_high=self._grid_high,
            initial_q_value=self.initial_q_value,
            q_representation=self.q_representation(),
            **self.policy_kwargs,
        )
        self.learner_state = ArrayBank()
        self.learner_state.add("rng_state", seed_state(self.seed))
        self.learner_state.add("stats", np.zeros(N_STATS))
        for prefix, (kind, config) in specs.items():
            for name, array in kind(**config).arrays().items():
                self.learner_state.add(f"{prefix}_{name}", array)
        self._setup_learner_state()
        self._place_arrays()
        self._components: dict[str, ModelComponent] = {}
        for prefix, (kind, config) in specs.items():
            # the algorithm's view of the component: the same object over the live buffers, validated at load
            live = {name: self._array(f"{prefix}_{name}") for name in kind.ARRAY_NAMES}
            self._components[prefix] = kind.from_arrays(live, copy=False, validate=False, **config)
        self._bind_representation()
        self._transient_reset()
        self._predict_rng = np.random.default_rng(self.seed)

    def _component_specs(self) -> dict[str, tuple[type[ModelComponent], dict[str, Any]]]:
        """The subclass's model components by buffer prefix: (class, constructor arguments); their arrays become the
        buffers ``<prefix>_<name>``."""
        return {}

    def _setup_learner_state(self) -> None:
        """Register the subclass's other learned arrays on ``self.learner_state``."""

    def _bind_representation(self) -> None:
        """Bind the Q representation to the live model arrays it reads (the tree's partition; none by default)."""

    def _place_arrays(self) -> None:
        """Move the learned arrays where they must live (the tree methods' planner process: shared memory)."""

    def _component_labels(self) -> dict[str, str]:
        """How the memory check names each component: by the constructor arguments that size it."""
        return {}

    def _other_array_bytes(self) -> dict[str, int]:
        """Bytes of the learned arrays outside the components (by what they are), for the memory check."""
        return {}

    def _check_memory(self, specs: dict[str, tuple[type[ModelComponent], dict[str, Any]]]) -> None:
        """Refuse, before allocating anything, a model whose arrays would not fit in this machine's memory."""
        representation = self.q_representation()
        if isinstance(representation, UniformGrid):
            what = f"the Q-table ({self.grid.n_cells} cells of bins {self._grid_bins} x {self.n_actions} actions)"
        else:
            what = f"the Q-table ({representation.n_rows} rows of {representation!r} x {self.n_actions} actions)"
        needs = {what: 8 * representation.n_rows * self.n_actions}
        if self.trace_decay > 0.0:
            needs["the eligibility traces' index (one per Q-table entry and env copy)"] = (
                4 * representation.n_rows * self.n_actions
            )
        labels = self._component_labels()
        for prefix, (kind, config) in specs.items():
            needs[labels.get(prefix, f"the {kind.description}")] = kind.array_bytes(**config)
        needs.update(self._other_array_bytes())
        check_memory(type(self).__name__, needs)

    def _component(self, prefix: str, kind: type[ComponentT]) -> ComponentT:
        component = self._components[prefix]
        assert isinstance(component, kind)
        return component

    @property
    def beta(self) -> float:
        """β of eq. 3 now (SB3's ``learning_rate``, at the progress of the last schedule refresh)."""
        return self._beta_now

    @property
    def epsilon(self) -> float:
        """ε of ε-greedy now (DQN's ``exploration_rate``, at the progress of the last schedule refresh)."""
        return self._epsilon_now

    @property
    def scheduled(self) -> bool:
        """Whether β or ε follows a schedule (else both are constants and nothing is refreshed)."""
        return callable(self.learning_rate) or callable(self.exploration_schedule)

    def _update_schedules(self) -> None:
        """β and ε at the current progress remaining (sb3_ertsq.common.schedules)."""
        progress = self._current_progress_remaining
        self._beta_now = schedule_value("learning_rate", self.learning_rate, progress, 0.0, 1.0, low_open=True)
        self._epsilon_now = schedule_value("exploration_rate", self.exploration_schedule, progress, 0.0, 1.0)

    @property
    def n_actions(self) -> int:
        return int(self.action_space.n)  # type: ignore[attr-defined]

    @property
    def q_table(self) -> np.ndarray:
        """Q(s, a), shape (n_cells, n_actions); a live view of the policy's buffer."""
        return self.policy.q_table

    def _array(self, name: str) -> np.ndarray:
        return self.learner_state.view(name)

    # ------------------------------------------------------------------ the per-step kernel
    def _step_kernel(self) -> Callable[..., int]:
        """The compiled step of this algorithm: ``status = step(a)`` over its :attr:`step_struct`.

        It is called once per env step (sb3_ertsq.core.structs): it learns from the transition, plans,
        advances i_t to the reset observation, writes the next ε-greedy actions into ``actions`` and returns 0, or
        refuses the transition and returns a fault code (sb3_ertsq.core.faults).
        """
        raise NotImplementedError

    def _hyperparameters(self) -> dict[str, Any]:
        """The values of this algorithm's record (:attr:`hyperparameter_record`) now, by field: here β, γ and ε (at the
        progress of the last schedule refresh); a subclass adds its own."""
        return {
            "learning_rate": self.beta,
            "gamma": self.gamma,
            "exploration_rate": self.epsilon,
            "trace_decay": self.trace_decay,
        }

    def _transient_kernel_arrays(self) -> dict[str, np.ndarray]:
        """Kernel arrays that are derived afresh on every ``learn()`` and never saved (none by default)."""
        return {}

    def _refresh_record(self) -> None:
        """Write the hyperparameters' current values into the record the step reads (``learn()``'s start, and every
        schedule refresh)."""
        fill_record(self._record, self._hyperparameters())

    def _bind_kernel(
        self, source: TransitionSource, state: np.ndarray, cell: np.ndarray, actions: np.ndarray
    ) -> Callable[[], int]:
        self._record = new_record(self.hyperparameter_record)
        self._refresh_record()
        struct = make_struct(self.step_struct, self._step_values(source, state, cell, actions))
        return bind_kernel(self._step_kernel(), struct)

    def _refresh_schedules(self) -> None:
        """Move β and ε to the current progress and write them into the step's record (every SCHEDULE_REFRESH_STEPS)."""
        self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
        self._update_schedules()
        self._refresh_record()

    def _step_values(
        self, source: TransitionSource, state: np.ndarray, cell: np.ndarray, actions: np.ndarray
    ) -> dict[str, Any]:
        """Every value a step's StructRef may take, by field name (sb3_ertsq.core.structs): the learned arrays by
        buffer name, each model component's own StructRef by its prefix, the step buffers, the representation and the
        hyperparameters' record."""
        return {
            **self.learner_state.views(),
            **{prefix: component.struct() for prefix, component in self._components.items()},
            "q": self.policy.q_table,
            "q_representation": self.policy.q_representation.kernel(),
            "rng": self._array("rng_state"),
            "state": state,
            "cell": cell,
            "actions": actions,
            "next_state": source.next_state,
            "next_cell": source.next_cell,
            "reset_state": source.reset_state,
            "reset_cell": source.reset_cell,
            "rewards": source.rewards,
            "terminated": source.terminated,
            "dones": source.dones,
            **self._traces(source.n_envs),
            "representation": self.grid.kernel(),
            "hyperparameters": self._record,
            **self._transient_kernel_arrays(),
        }

    def _traces(self, n_envs: int) -> dict[str, np.ndarray]:
        """The eligibility traces of each env copy (sb3_ertsq.common.traces): kept from one ``learn()`` to the next
        (so that ``learn(a) + learn(b)`` is ``learn(a + b)``), new for another number of env copies or a reset env."""
        traces = self._trace_state
        if traces is None or traces["trace_counts"].shape[0] != n_envs:
            representation, traced = self.policy.q_representation, self.trace_decay > 0.0
            traces = trace_arrays(n_envs, self.policy.q_table.size, representation.n_active, traced)
            self._trace_state = traces
        return traces

    def _transition_source(self) -> TransitionSource:
        assert self.env is not None
        if self._source is None or self._source_env is not self.env:
            self._source = self.env if isinstance(self.env, TransitionSource) else VecEnvTransitions(self.env)
            self._source_env = self.env
        return self._source

    # ------------------------------------------------------------------ learning
    def learn(
        self: SelfTabularAlgorithm,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int | None = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfTabularAlgorithm:
        """Learn for ``total_timesteps`` env steps (summed over env copies); ``callback`` runs on every VecEnv step.

        Ctrl-C stops learning at the end of the step under way (a second Ctrl-C at once) and raises
        ``KeyboardInterrupt``; the model stays consistent with its env, so ``learn()`` can go on from there.

        :param total_timesteps: the number of env steps to learn for; None: :meth:`default_total_timesteps`
        :param callback: an SB3 callback, a list of them, or None
        :param log_interval: dump the logs every ``log_interval`` episodes (>= 1; None: never)
        :param tb_log_name: the TensorBoard run name (default: the algorithm's class name)
        :param reset_num_timesteps: start the step counter (and the env) afresh; False goes on where the last call
            stopped: ``learn(a)`` then ``learn(b, reset_num_timesteps=False)`` is ``learn(a + b)`` bit for bit
            (budgets in whole vectorized steps)
        :param progress_bar: show a tqdm/rich progress bar
        """
        if self.env is None:
            raise ValueError(f"{type(self).__name__} has no env: pass one at construction, to load(), or set_env()")
        budget_note = None
        if total_timesteps is None:
            total_timesteps, rule = self.default_total_timesteps()
            budget_note = f"{type(self).__name__}.learn(): no total_timesteps given; learning for {total_timesteps} ({rule})"
        total_timesteps = check_int("total_timesteps", total_timesteps, 0)
        if log_interval is not None:
            log_interval = check_int("log_interval", log_interval, 1)
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
        )
        if self.scheduled:
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            self._update_schedules()
        if budget_note is not None:
            self.logger.info(budget_note)
        callback.on_training_start(locals(), globals())
        source = self._transition_source()
        assert isinstance(self._last_obs, dict)
        state = np.array(self._last_obs[STATE_KEY], dtype=np.float64).reshape(source.n_envs, source.n_dims)
        cell = np.array(self._last_obs[CELL_KEY], dtype=np.int64).reshape(source.n_envs)
        if not np.all(np.isfinite(state)):
            raise NonFiniteValueError(
                f"{describe_env(self.env)}: the observation to act from is not finite ({state.tolist()}); "
                "learn() with reset_num_timesteps=True resets the env"
            )
        actions = np.zeros(source.n_envs, dtype=np.int64)
        pending = self._pending_actions
        continuing = not reset_num_timesteps and pending is not None and pending[0] is self._last_obs
        if not continuing:
            self._trace_state = None  # a new episode for every env copy: no trace goes on
        if continuing and pending is not None and pending[1].shape == actions.shape:
            # continuing: the actions the last step chose for this observation, so that learn(a) then learn(b) is learn(a + b)
            actions[:] = pending[1]
        else:
            epsilon_greedy(
                self.policy.q_representation.kernel(),
                self.policy.q_table,
                cell,
                state,
                self.epsilon,
                self._array("rng_state"),
                actions,
            )
        self._pending_actions = None
        self._step_state = state
        learn_step = self._bind_kernel(source, state, cell, actions)
        infos = source.infos
        callback.update_locals(
            {
                "self": self,
                "actions": actions,
                "rewards": source.rewards,
                "dones": source.dones,
                "infos": infos,
                "callback": callback,
                "log_interval": log_interval,
            }
        )
        steps_before = self.num_timesteps
        completed = False
        with DeferredInterrupt() as interrupt:
            try:
                self._learn_loop(total_timesteps, source, learn_step, cell, actions, callback, log_interval, interrupt.pending)
            except BaseException as error:
                self._learning_failed(error)
                raise
            else:
                self._learning_ended()
                completed = True
            finally:
                # the observation to act from next is the env's current one, however the loop ended
                if self.num_timesteps != steps_before:
                    state[:], cell[:] = source.reset_state, source.reset_cell
                self._last_obs = {STATE_KEY: state.copy(), CELL_KEY: cell.copy()}
        # after whole steps, ``actions`` are the ε-greedy choice for that observation (not after a refused step)
        self._pending_actions = (self._last_obs, actions.copy()) if completed else None
        callback.on_training_end()
        if interrupt.pending[0]:
            self._learning_failed(None)
            raise KeyboardInterrupt
        return self

    def _learning_ended(self) -> None:
        """After the learning loop ended normally (the tree methods' planner: drain it)."""

    def _learning_failed(self, error: BaseException | None) -> None:
        """After the learning loop raised ``error`` or was interrupted (None) (the tree methods' planner: stop it)."""

    def close(self) -> None:
        """Release what the model holds beyond its arrays: the tree methods' planner process (the env is yours).

        The model stays usable: a later ``learn()`` starts what it needs again. Also called on leaving a ``with``
        block and, for a model that is garbage collected or alive at interpreter exit, automatically.
        """

    def __enter__(self: SelfTabularAlgorithm) -> SelfTabularAlgorithm:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def default_total_timesteps(self) -> tuple[int, str]:
        """The budget of ``learn()`` called without one, and the rule that gave it.

        100 episodes at the env's time limit (the built-in envs: 200,000 steps for the mountain car, 500,000 for
        the maze, where the paper's settings of every method reach the paper's threshold within 16-75 episodes);
        100,000 steps for an env without a time limit.
        """
        limit = max_episode_steps(self.env)
        if limit is None:
            return DEFAULT_BUDGET_WITHOUT_TIME_LIMIT, "the env has no time limit: 100,000 steps"
        return EPISODES_IN_DEFAULT_BUDGET * limit, f"{EPISODES_IN_DEFAULT_BUDGET} episodes at the env's time limit of {limit}"

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """SB3's callback set-up, plus the default logging callbacks (sb3_ertsq.callbacks.defaults)."""
        return super()._init_callback(attach_default_callbacks(self, callback, progress_bar), progress_bar=False)

    def _learn_loop(
        self,
        total_timesteps: int,
        source: TransitionSource,
        learn_step: Callable[[], int],
        cell: np.ndarray,
        actions: np.ndarray,
        callback: BaseCallback,
        log_interval: int | None,
        interrupted: list[bool],
    ) -> None:
        # Chunks where the env and every callback allow them (sb3_ertsq.common.chunks), else one step at a time.
        chunks = bind_chunk(learn_step, actions, source.chunk_workspaces()) if calls_until_due(callback) is not None else None
        if chunks is None:
            self._learn_step_by_step(total_timesteps, source, learn_step, cell, actions, callback, log_interval, interrupted)
        else:
            self._learn_in_chunks(total_timesteps, source, chunks, cell, actions, callback, log_interval, interrupted)

    def _learn_step_by_step(
        self,
        total_timesteps: int,
        source: TransitionSource,
        learn_step: Callable[[], int],
        cell: np.ndarray,
        actions: np.ndarray,
        callback: BaseCallback,
        log_interval: int | None,
        interrupted: list[bool],
    ) -> None:
        # The hot loop: one env step, one compiled learning step, one callback call per VecEnv step.
        n_envs = source.n_envs
        step_transitions = source.step_transitions
        on_step = callback.on_step
        infos = source.infos
        refresh = SCHEDULE_REFRESH_STEPS if self.scheduled else 0
        countdown = refresh
        while self.num_timesteps < total_timesteps:
            n_done = step_transitions(actions)
            self.num_timesteps += n_envs
            fault = learn_step()
            if fault:
                self._step_status(fault, source, cell, actions)
            if source.infos is not infos:
                infos = source.infos
                callback.update_locals({"infos": infos})
            if n_done:
                self._on_episodes_end(source, n_done, log_interval)
            if refresh:
                countdown -= 1
                if not countdown:
                    countdown = refresh
                    self._refresh_schedules()
            if not on_step() or interrupted[0]:
                break

    def _learn_in_chunks(
        self,
        total_timesteps: int,
        source: TransitionSource,
        chunks: BoundChunks,
        cell: np.ndarray,
        actions: np.ndarray,
        callback: BaseCallback,
        log_interval: int | None,
        interrupted: list[bool],
    ) -> None:
        # The step-by-step loop's work, done for the last step of each chunk: the steps before it returned no status,
        # refreshed no schedule, and no callback's call on them mattered (sb3_ertsq.callbacks.periods); the episodes
        # they ended, no callback and no log dump needed: their statistics are added below.
        n_envs = source.n_envs
        run_chunk, ended = chunks
        each_end = needs_episode_ends(callback)
        # a log dump that writes nowhere only restarts the mean TD error: the chunk does that itself (learn_chunk)
        writes = logger_writes(self)
        quiet_dumps = log_interval if log_interval is not None and not writes else 0
        on_step = callback.on_step
        infos = source.infos
        refresh = SCHEDULE_REFRESH_STEPS if self.scheduled else 0
        countdown = refresh
        size = FIRST_CHUNK_STEPS
        while self.num_timesteps < total_timesteps:
            limit = min(size, -(-(total_timesteps - self.num_timesteps) // n_envs))
            due = calls_until_due(callback)
            if due is None:
                raise RuntimeError(f"{type(callback).__name__}: a callback's period may not change while learning")
            limit = min(limit, due, countdown) if refresh else min(limit, due)
            max_ended = 1 if each_end else MAX_CHUNK_EPISODES
            if log_interval is not None and writes:
                max_ended = min(max_ended, log_interval - self._episode_num % log_interval)  # the next log dump's
            began = time.perf_counter()
            taken, n_done, status, n_ended = run_chunk(limit, max_ended, quiet_dumps, self._episode_num)
            size = chunk_size(size, taken, limit, time.perf_counter() - began)
            self.num_timesteps += n_envs * taken
            if taken > 1:
                skip_calls(callback, taken - 1, self.num_timesteps - n_envs)
            if n_ended > n_done:
                self._episodes_ended(source.ended_episodes(ended[: n_ended - n_done]))
            source.refresh_infos(n_done)
            if status:
                self._step_status(status, source, cell, actions)
            if source.infos is not infos:
                infos = source.infos
                callback.update_locals({"infos": infos})
            if n_done:
                self._on_episodes_end(source, n_done, log_interval)
            if refresh:
                countdown -= taken
                if not countdown:
                    countdown = refresh
                    self._refresh_schedules()
            if not on_step() or interrupted[0]:
                break

    def _step_status(self, status: int, source: TransitionSource, cell: np.ndarray, actions: np.ndarray) -> None:
        """A step kernel's non-zero status: here always a fault (a planner process adds its own statuses)."""
        self._raise_fault(status, source, cell, actions)

    def _raise_fault(self, fault: int, source: TransitionSource, cell: np.ndarray, actions: np.ndarray) -> None:
        """The error of a step the kernel refused: which env copy, when, and what (sb3_ertsq.core.faults)."""
        q, representation = self.policy.q_table, self.policy.q_representation
        taken = representation.action_values(q, self._step_state, cell)[np.arange(cell.size), actions]
        next_best = representation.action_values(q, source.next_state, source.next_cell).max(axis=1)
        what = step_fault_message(fault, source, taken, next_best, self.beta, self.gamma, self.num_timesteps)
        raise NonFiniteValueError(f"{describe_env(self.env)}, {what}")

    def _episodes_ended(self, statistics: list[dict[str, Any]]) -> None:
        """Episodes that ended inside a chunk, before its last step (no callback and no log dump needed them): into
        Monitor's statistics as ``_on_episodes_end`` would have put them, in order."""
        assert self.ep_info_buffer is not None
        self.ep_info_buffer.extend(statistics)
        self._episode_num += len(statistics)

    def _on_episodes_end(self, source: TransitionSource, n_done: int, log_interval: int | None) -> None:
        self._update_info_buffer(source.infos, source.dones)
        before = self._episode_num
        self._episode_num += n_done
        self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
        if log_interval is not None and before // log_interval != self._episode_num // log_interval:
            self.dump_logs()

    def dump_logs(self) -> None:
        """Write the episode statistics, speed and mean real TD error to the logger."""
        assert self.ep_info_buffer is not None
        stats = self._array("stats")
        if not logger_writes(self):
            # nothing would be written (no output format): only the mean TD error starts afresh, as after a dump
            stats[STAT_REAL_TD] = stats[STAT_REAL_UPDATES] = 0.0
            return
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed)
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if len(self.ep_info_buffer) > 0 and len(self.ep_info_buffer[0]) > 0:
            self.logger.record("rollout/ep_rew_mean", safe_mean([info["r"] for info in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([info["l"] for info in self.ep_info_buffer]))
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        if stats[STAT_REAL_UPDATES] > 0:
            self.logger.record("train/td_error", stats[STAT_REAL_TD] / stats[STAT_REAL_UPDATES])
            stats[STAT_REAL_TD] = stats[STAT_REAL_UPDATES] = 0.0
        self.logger.record("train/learning_rate", self.beta)
        self.logger.record("rollout/exploration_rate", self.epsilon)
        self.logger.dump(step=self.num_timesteps)

    def planning_statistics(self, reset: bool = True) -> tuple[int, float]:
        """Planning (or replay) updates since the last call, and their mean |TD error| (NaN when none)."""
        stats = self._array("stats")
        updates = int(stats[STAT_PLANNING_UPDATES])
        mean_td = stats[STAT_PLANNING_TD] / updates if updates else float("nan")
        if reset:
            stats[STAT_PLANNING_TD] = stats[STAT_PLANNING_UPDATES] = 0.0
        return updates, float(mean_td)

    # ------------------------------------------------------------------ acting
    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Greedy actions for the env's observations, single or batched (continuous states of shape (d,) or (n, d);
        a discrete space's values: an int, a tuple, a dict, or a VecEnv's batch of them), or for discretized pairs;
        ε-greedy unless deterministic."""
        space = self.observation_space
        if is_discrete_space(space) and not (
            isinstance(observation, dict) and (STATE_KEY in observation or CELL_KEY in observation)
        ):
            points, batched = observation_points(space, observation)
            observation = {STATE_KEY: points if batched else points[0]}
        actions, state = self.policy.predict(observation, state, episode_start, deterministic=True)
        if not deterministic and self.epsilon > 0.0:
            explore = self._predict_rng.random(actions.shape) < self.epsilon
            actions = np.where(explore, self._predict_rng.integers(self.n_actions, size=actions.shape), actions)
        return actions, state

    # ------------------------------------------------------------------ env handling
    def set_env(self, env: GymEnv | str, force_reset: bool = True) -> None:
        """Use ``env`` from now on, discretized with this model's grid, with any number of copies.

        Its observation and action spaces must be the model's: a ValueError names both otherwise.
        """
        venv, _ = make_discretized_vec_env(env, grid=self.grid)
        for what, theirs, ours in (
            ("observation space", venv.observation_space, self._discretized_space),
            ("action space", venv.action_space, self.action_space),
        ):
            if theirs != ours:
                raise ValueError(f"the env's {what} {theirs} does not match the model's {ours}")
        self._vec_normalize_env = unwrap_vec_normalize(venv)
        if force_reset:
            self._last_obs = None
        self.n_envs = venv.num_envs
        self.env = venv
        self._adopt_spaces(venv)
        self._transient_reset()

    # ------------------------------------------------------------------ persistence
    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "learner_state"], []

    def save(self, path: str | pathlib.Path | io.BufferedIOBase, exclude: Any = None, include: Any = None) -> None:
        """Save the model as JSON and arrays, never pickles (sb3_ertsq.common.model_file).

        A path is written atomically (a temporary file beside it, then renamed over it), keeping the mode of the file
        it replaces; a symbolic link at the path is replaced, not followed; ``.zip`` is added to a path without a
        suffix, as SB3 does. What would not load back is refused before anything is written (a ValueError naming it):
        a saved file always loads.
        """
        if exclude is not None or include is not None:
            raise ValueError("sb3_ertsq model files hold a fixed set of entries: exclude and include are not supported")
        data = save_util.file_data(self, self.grid)
        arrays = {"policy": {"q_table": self.policy.q_table}, "learner_state": self.learner_state.views()}
        self._check_savable(data)
        if isinstance(path, (str, pathlib.Path)):
            target = pathlib.Path(path)
            target = target.with_suffix(".zip") if target.suffix == "" else target
            atomic_write(target, lambda handle: write_model_file(handle, data, arrays))
        else:
            write_model_file(path, data, arrays)

    def _check_savable(self, data: dict[str, Any]) -> None:
        """Refuse to write what ``load()`` would refuse: arguments the constructor rejects (an attribute set to a bad
        value after construction), or arrays that break an invariant."""
        problems = self._array_problems(
            {"policy": {"q_table": self.policy.q_table}, "learner_state": self.learner_state.views()}
        )
        try:
            # the arguments as load() reads them back (schedules rebuilt from their JSON), then as the constructor does
            arguments = save_util.saved_arguments(type(self), ModelFile(data, {}), "the model")
            type(self)(env=None, _init_setup_model=False, **from_json(arguments))
        except (TypeError, ValueError) as error:
            problems.append(f"its arguments are not valid: {error}")
        if problems:
            raise ValueError(
                f"{type(self).__name__} cannot be saved, its file would not load: {'; '.join(problems)}; nothing was written"
            )

    @classmethod
    def load(
        cls: type[SelfTabularAlgorithm],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | str | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfTabularAlgorithm:
        """Load a model saved by ``save``, without unpickling anything.

        A truncated, corrupted, foreign or pickle-holding file, or one whose values or arrays are not valid, raises
        :class:`~sb3_ertsq.DamagedModelFileError` saying what is wrong; ``kwargs`` override saved constructor arguments and are
        validated like them; ``env`` must match the model's spaces (ValueError naming both otherwise).

        ``custom_objects`` is taken for SB3's signature and ignored: in SB3 it stands in for saved objects that cannot be
        unpickled, and these files hold none (rl-zoo3's ``enjoy`` passes placeholders for ``learning_rate``,
        ``lr_schedule`` and ``clip_range`` this way). To change a saved value, pass it in ``kwargs``.
        """
        if custom_objects is not None and not isinstance(custom_objects, dict):
            raise ValueError(f"custom_objects must be a dict or None, got {custom_objects!r}")
        with save_util.opened_source(path) as (source, origin):
            file = read_model_file(source, origin, expected=cls.__name__)
        model = cls._from_file(file, origin, kwargs)
        if env is not None:
            model.set_env(env, force_reset=force_reset)
        return model

    @classmethod
    def _from_file(
        cls: type[SelfTabularAlgorithm], file: ModelFile, origin: str, overrides: dict[str, Any]
    ) -> SelfTabularAlgorithm:
        """A model from ``file``: arguments validated by the constructor, arrays checked, then copied in."""
        algorithm = file.data.get("algorithm_name" if file.legacy else "algorithm")
        if algorithm != cls.__name__:
            raise WrongAlgorithmError(origin, cls.__name__, algorithm)
        arguments = from_json(save_util.saved_arguments(cls, file, origin))
        try:
            cls(env=None, _init_setup_model=False, **arguments)
        except (TypeError, ValueError) as error:
            raise DamagedModelFileError(f"{origin}: the saved {cls.__name__} arguments are not valid: {error}") from error
        # the caller's overrides are the caller's input: their errors are theirs, not the file's
        model = cls(env=None, _init_setup_model=False, **{**arguments, **overrides})
        grid = save_util.saved_grid(file, origin)
        model._set_grid(grid)
        model._discretized_space, model.action_space = save_util.saved_spaces(file, grid, origin)
        model._check_spaces_against_grid(origin)
        model.observation_space = save_util.saved_env_space(file, model._discretized_space, origin)
        model.env_id = save_util.saved_env_id(file, origin)
        save_util.restore_counters(model, file, origin)
        model._update_schedules()  # β and ε where the saved progress left them
        q_table = file.arrays["policy"].get("q_table")
        try:
            needed = q_table_shape(model.q_representation(), model.n_actions)
        except (TypeError, ValueError) as error:
            raise DamagedModelFileError(f"{origin}: the saved representation is not valid: {error}") from error
        if q_table is not None and q_table.shape != needed:
            raise DamagedModelFileError(
                f"{origin}: the Q-table is {list(q_table.shape)}, the representation and action space need {list(needed)}"
            )
        try:
            model._setup_model()
        except ValueError as error:  # the arrays the file's arguments ask for do not fit this machine
            if overrides:
                raise
            raise DamagedModelFileError(f"{origin}: {error}") from error
        model._commit_arrays(file.arrays, origin)
        return model

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: th.device | str = "auto") -> None:
        """Load arrays from a model file or a ``get_parameters()`` dict; all are checked before any is copied in."""
        if isinstance(load_path_or_dict, dict):
            arrays, origin = save_util.parameter_arrays(load_path_or_dict), "the given parameters"
        else:
            with save_util.opened_source(load_path_or_dict) as (source, origin):
                arrays = read_model_file(source, origin).arrays
        self._commit_arrays(arrays, origin)

    def _commit_arrays(self, arrays: dict[str, dict[str, np.ndarray]], origin: str) -> None:
        """Copy ``arrays`` into the model's buffers once every one of them is checked (never half-way)."""
        arrays = self._upgrade_arrays(arrays)
        problems = self._array_problems(arrays)
        if problems:
            raise DamagedModelFileError(f"{origin}: {'; '.join(problems)}")
        np.copyto(self.policy.q_table, arrays["policy"]["q_table"])
        for name, live in self.learner_state.views().items():
            np.copyto(live, arrays["learner_state"][name])

    def _array_problems(self, arrays: dict[str, dict[str, np.ndarray]]) -> list[str]:
        """Why ``arrays`` (by group and name) cannot become this model's arrays; empty when they can."""
        expected = {"policy": {"q_table": self.policy.q_table}, "learner_state": self.learner_state.views()}
        problems = save_util.array_problems(expected, arrays, self._components)
        return problems or self._learner_state_problems(arrays["learner_state"])

    def _upgrade_arrays(self, arrays: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, np.ndarray]]:
        """Arrays of a file written before a layout change, in today's layout (none here; the tree methods have one)."""
        return arrays

    def _learner_state_problems(self, learner_state: dict[str, np.ndarray]) -> list[str]:
        """Invariant violations in learned arrays outside the model components (here: any non-finite float)."""
        owned = {f"{prefix}_{name}" for prefix, c in self._components.items() for name in c.ARRAY_NAMES}
        return [
            f"{name} holds non-finite values"
            for name, array in learner_state.items()
            if name not in owned and array.dtype.kind == "f" and not np.all(np.isfinite(array))
        ]

    def _check_spaces_against_grid(self, origin: str) -> None:
        """The saved spaces must fit the grid and the Q-table (a file whose parts disagree is damaged)."""
        grid, observation, action = self.grid, self._discretized_space, self.action_space
        fits = (
            isinstance(action, gym.spaces.Discrete)
            and int(action.start) == 0
            and isinstance(observation, gym.spaces.Dict)
            and set(observation.spaces) == {STATE_KEY, CELL_KEY}
            and isinstance(observation[STATE_KEY], gym.spaces.Box)
            and observation[STATE_KEY].shape == (grid.n_dims,)
            and observation[CELL_KEY] == gym.spaces.Discrete(grid.n_cells)
        )
        if not fits:
            raise DamagedModelFileError(f"{origin}: the spaces {observation} / {action} do not fit the grid {grid}")
