"""Why a compiled learning step refused a transition: the status codes the step kernels return.

A step kernel checks the real transition before it touches any array (a non-finite reward or observation, one beyond
±:data:`MAX_MAGNITUDE`, or an eq. 3 update that would leave Q non-finite) and returns the code instead of learning
from it; an update of the planning or replay phase that would leave Q non-finite is not applied either. ``learn()``
turns a non-zero code into :class:`NonFiniteValueError`.
"""

from __future__ import annotations

OK = 0
NON_FINITE_REWARD = 1
NON_FINITE_OBSERVATION = 2
NON_FINITE_UPDATE = 3
NON_FINITE_PLANNING_UPDATE = 4
VALUE_TOO_LARGE = 5

# The largest |reward| and |observation component| a step may bring. The models keep sums of squares of them (the
# tree's variances of eq. 6, over up to model_memory samples) and of TD errors: past ~1e150 they overflow to inf,
# and a model holding inf could not load its own file. No env meant to be learnt from comes near 1e100.
MAX_MAGNITUDE = 1e100

DESCRIPTIONS = {
    NON_FINITE_REWARD: "a non-finite reward",
    NON_FINITE_OBSERVATION: "a non-finite observation",
    NON_FINITE_UPDATE: "a reward whose eq. 3 update would make Q non-finite",
    NON_FINITE_PLANNING_UPDATE: "a planning or replay update that would make Q non-finite",
    VALUE_TOO_LARGE: f"a reward or observation beyond ±{MAX_MAGNITUDE:g} (the model's statistics of it would overflow)",
}


class NonFiniteValueError(ValueError):
    """An env gave a non-finite reward or observation, or one too large for the model's statistics (beyond
    ±``MAX_MAGNITUDE``), or an update would have made the Q-table non-finite.

    Raised by ``learn()`` at the step where it happened, before that step changed the model (a planning update
    that would overflow is refused alone: the step's real transition is then already learnt). The model stays
    finite, consistent and savable.
    """
