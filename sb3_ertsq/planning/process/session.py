"""A tree method's planning in its own process (``planner="lockstep"`` or ``"async"``), as its model sees it.

:class:`PlannerSession` holds the shared block that the model's learned arrays live in (allocated once, at
construction, so every other part of the package sees the same arrays as inline), the planner process (started
lazily, on ``learn()``), and the learner's two compiled kernels: :func:`~.kernels.learner_step` (eq. 3 on the real
step, then hand it over) and :func:`~.kernels.learner_act` (lockstep: act once the planner is done). It turns the
learner step's statuses (BLOCKED, HANDED_OVER) into waiting, folds the planner's statistics into the model's, pauses
the planner for a consistent snapshot, and stops it, mending what a dying planner may have left half-changed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from sb3_ertsq.common.kernels import STAT_PLANNING_TD, STAT_PLANNING_UPDATES
from sb3_ertsq.core.faults import OK, NonFiniteValueError
from sb3_ertsq.core.structs import bind_kernel, make_struct
from sb3_ertsq.models.repair import prepare_repairs, repair_state_memory, repair_tree
from sb3_ertsq.models.state_memory import StateMemory
from sb3_ertsq.models.tree.model import TreeModel
from sb3_ertsq.planning.process import kernels as pk
from sb3_ertsq.planning.process.planner import PlannerProcess
from sb3_ertsq.planning.process.protocol import PlannerError, PlannerTimeoutError
from sb3_ertsq.planning.process.shared_arrays import SharedBlock
from sb3_ertsq.representation.base import Representation


class PlannerSession:
    """The planner process of one model, and everything the learner does to work with it.

    :param mode: ``"lockstep"`` or ``"async"``
    :param arrays: the model's learned arrays by name (``q_table`` and every ``learner_state`` buffer), copied into
        one shared block; :attr:`arrays` are the shared ones, which the model must use from now on
    """

    def __init__(self, mode: str, arrays: Mapping[str, np.ndarray]) -> None:
        self.mode = mode
        self.block = SharedBlock.holding(arrays)
        self.planner: PlannerProcess | None = None
        self._send: Callable[[], int] | None = None
        self._act: Callable[[], int] | None = None

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        return self.block.arrays

    # ---------------------------------------------------------------- learn()
    def start(
        self,
        n_envs: int,
        tree: TreeModel,
        recorded_states: StateMemory,
        representation: Representation,
        q_representation: Representation,
        record: np.dtype,
        window: int,
        timeout: float,
        planner_seed_state: np.ndarray,
    ) -> PlannerProcess:
        """The running planner process for ``n_envs`` env copies, started if needed (its :attr:`~PlannerProcess.record`
        is where the model writes its hyperparameters before :meth:`bind`)."""
        if self.planner is not None and (not self.planner.alive or self.planner.n_envs != n_envs):
            self.stop()
        if self.planner is None:
            if self.mode == "async" and window < n_envs:
                raise ValueError(
                    f"planner_window={window} is narrower than one step of the {n_envs} env copies: the learner could "
                    f"never hand a step over; use planner_window >= {n_envs}"
                )
            # the kernels that mend a model after a killed planner, loaded now rather than while mending
            prepare_repairs(tree, recorded_states)
            self.planner = PlannerProcess(
                self.mode,
                self.block,
                {"tree": type(tree).struct_class, "recorded_states": type(recorded_states).struct_class},
                representation,
                q_representation,
                record,
                recorded_states.capacity,
                n_envs,
                representation.n_dims,
                n_envs if self.mode == "lockstep" else window,
                timeout,
                planner_seed_state,
            )
        return self.planner

    def bind(self, values: dict[str, Any], timeout: float) -> Callable[[], int]:
        """Tell the started planner that a ``learn()`` starts and bind the learner's step over ``values`` (the step's
        fields, the planner's record among them)."""
        assert self.planner is not None
        self.planner.begin_learn(timeout)
        struct = make_struct(pk.ProcessLearnerArrays, {**values, **self.planner.channel.arrays})
        self._act = bind_kernel(pk.learner_act, struct)
        self._send = bind_kernel(pk.learner_step, struct)
        return self._send

    def resolve(self, status: int) -> int:
        """A learner step's status made final: BLOCKED (async, the rate limiter held the step back: nothing was done)
        waits for the planner and tries again; HANDED_OVER (lockstep) waits for the planner's T updates, then acts.
        Returns OK, or the fault code (the learner's or the planner's)."""
        planner = self.planner
        if planner is None or status not in (pk.BLOCKED, pk.HANDED_OVER):
            return status
        assert self._send is not None and self._act is not None
        while status == pk.BLOCKED and not planner.fault:
            planner.wait_for_progress()
            status = self._send()
        if status == pk.HANDED_OVER and not planner.fault:
            planner.wait_for_step()
            if not planner.fault:
                status = self._act()
        return planner.fault or status

    def end(self) -> int:
        """Drain the planner (every handed-over step fully planned) and let it rest; returns its fault code (0: none)."""
        planner = self.planner
        if planner is None:
            return OK
        planner.end_learn()
        return planner.fault

    # ---------------------------------------------------------------- while learning
    @property
    def concurrent(self) -> bool:
        """Whether the planner may be changing the model right now (async, during ``learn()``)."""
        return self.planner is not None and self.mode == "async" and self.planner.learning

    def fold_statistics(self, stats: np.ndarray) -> None:
        """async: add the planner's own planning statistics to the model's ``stats`` (lockstep writes them in place)."""
        if self.planner is not None and self.mode == "async":
            taken = self.planner.take_planning_stats()
            stats[STAT_PLANNING_TD] += taken[STAT_PLANNING_TD]
            stats[STAT_PLANNING_UPDATES] += taken[STAT_PLANNING_UPDATES]

    def statistics(self) -> dict[str, float]:
        """The planner's logger values during a ``learn()`` (none outside one)."""
        return self.planner.statistics() if self.planner is not None and self.planner.learning else {}

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """The model's arrays held still: an async planner pauses meanwhile (nothing to do otherwise)."""
        planner = self.planner if self.concurrent else None
        if planner is None:
            yield
            return
        planner.pause()
        try:
            yield
        finally:
            planner.resume()

    # ---------------------------------------------------------------- stopping
    def fail(self, error: BaseException | None, stats: np.ndarray, tree: TreeModel, recorded_states: StateMemory) -> None:
        """After Ctrl-C, a fault or a planner error: leave no process behind, then mend a half-changed tree or I_R."""
        if self.planner is None:
            return
        if isinstance(error, NonFiniteValueError) and not self.planner.fault:
            # a step the learner refused: the planner is sound, so it first learns every step handed to it before
            # (else a model saved now would lack up to planner_window steps of the tree's data)
            with contextlib.suppress(PlannerError):
                self.planner.end_learn()
        self.fold_statistics(stats)
        self.stop(graceful=not isinstance(error, PlannerTimeoutError))
        # a planner that died mid-update may have left the tree or I_R half-changed: check, and mend
        for done in (repair_tree(tree), repair_state_memory(recorded_states)):
            if done is not None and error is not None:
                error.add_note(done)

    def stop(self, graceful: bool = True) -> None:
        """Stop the planner process, if one runs (the arrays stay in the block; a later ``learn()`` starts another)."""
        planner, self.planner = self.planner, None
        if planner is not None:
            planner.close(graceful)
