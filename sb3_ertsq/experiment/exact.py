"""Exact returns on gymnasium's toy-text envs: the optimum, and what a table's greedy policy earns, with no sampling.

FrozenLake, Taxi and CliffWalking carry their own transition table (``env.unwrapped.P[s][a]``: a list of
``(probability, next state, reward, terminated)``); Blackjack is computed from its rules (an infinite deck, the
dealer drawing to 17, gymnasium's ``sab`` and ``natural`` flags). On both, a stationary policy's expected
undiscounted return within the env's time limit is computed by dynamic programming from the start distribution,
as an evaluation of infinitely many episodes would measure it.

The optimum is the best *stationary* policy (what a table's greedy policy can be), taken from value iteration with
no discount (the expected return, the success probability on FrozenLake), ties broken toward the action that is
best within the time limit, and evaluated within the time limit: FrozenLake 4x4 reaches the goal 0.74 of the time
in its 100 steps. ``Optimum.bound`` is the best *time-dependent* policy within the limit (an upper bound that a
policy of the state alone cannot always reach). Used by ``scripts/toy_text.py`` (docs/toy-text.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import gymnasium as gym
import numpy as np

# value iteration stops once no value moves by more than this (FrozenLake's success probabilities converge slowly)
TOLERANCE = 1e-12
MAX_SWEEPS = 1_000_000


@dataclass(frozen=True)
class Optimum:
    """The best stationary policy's expected return within the time limit, the policy, and the time-dependent bound."""

    value: float
    policy: np.ndarray  # the action per observation: (n_states,), or Blackjack's (32, 11, 2)
    bound: float


@dataclass
class TabularMDP:
    """A toy-text env's transition table as arrays: expected rewards R[s, a], the probability of going on to s' without
    the episode ending C[s, a, s'], the start distribution, and the time limit."""

    rewards: np.ndarray
    continues: np.ndarray
    start: np.ndarray
    horizon: int

    @classmethod
    def of(cls, env: gym.Env, horizon: int) -> TabularMDP:
        table = env.unwrapped.P  # type: ignore[attr-defined]
        n_states, n_actions = len(table), len(table[0])
        rewards = np.zeros((n_states, n_actions))
        continues = np.zeros((n_states, n_actions, n_states))
        for s in range(n_states):
            for a in range(n_actions):
                for probability, next_state, reward, terminated in table[s][a]:
                    rewards[s, a] += probability * reward
                    if not terminated:
                        continues[s, a, next_state] += probability
        start = np.asarray(env.unwrapped.initial_state_distrib, dtype=np.float64)  # type: ignore[attr-defined]
        return cls(rewards, continues, start, horizon)

    def q(self, values: np.ndarray) -> np.ndarray:
        return self.rewards + self.continues @ values

    def policy_return(self, policy: np.ndarray) -> float:
        """The expected return of ``policy`` (an action per state) within the time limit."""
        states = np.arange(len(policy))
        rewards, continues = self.rewards[states, policy], self.continues[states, policy]
        values = np.zeros(len(policy))
        for _ in range(self.horizon):
            values = rewards + continues @ values
        return float(self.start @ values)

    def optimum(self) -> Optimum:
        values = np.zeros(len(self.start))
        for _ in range(MAX_SWEEPS):
            updated = self.q(values).max(axis=1)
            if np.max(np.abs(updated - values)) <= TOLERANCE:
                values = updated
                break
            values = updated
        else:
            raise RuntimeError(f"value iteration did not converge in {MAX_SWEEPS} sweeps")
        bound_values = np.zeros(len(self.start))
        for _ in range(self.horizon):
            bound_q = self.q(bound_values)
            bound_values = bound_q.max(axis=1)
        q = self.q(values)
        # among the actions optimal without a limit, the one best with the whole limit ahead
        best = np.isclose(q, q.max(axis=1, keepdims=True), rtol=0.0, atol=1e-9)
        policy = np.where(best, bound_q, -np.inf).argmax(axis=1)
        return Optimum(self.policy_return(policy), policy, float(self.start @ bound_values))


# ---------------------------------------------------------------------------------------------- Blackjack
CARDS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 10, 10, 10)  # gymnasium's deck, drawn with replacement
P_CARD = 1.0 / len(CARDS)


def _hand_sum(total: int, ace: bool) -> int:
    return total + 10 if ace and total + 10 <= 21 else total


@cache
def _dealer_outcomes(total: int, ace: bool) -> dict[int, float]:
    """The dealer's final score (0: bust) from a hand of card total ``total``: it draws while under 17."""
    value = _hand_sum(total, ace)
    if value > 21:
        return {0: 1.0}
    if value >= 17:
        return {value: 1.0}
    outcomes: dict[int, float] = {}
    for card in CARDS:
        for score, probability in _dealer_outcomes(total + card, ace or card == 1).items():
            outcomes[score] = outcomes.get(score, 0.0) + P_CARD * probability
    return outcomes


class BlackjackRules:
    """Blackjack-v1 as gymnasium plays it; a policy is an action (0 stick, 1 hit) per observation
    ``(player's sum 0-31, dealer's card 1-10, usable ace 0-1)``, an array of shape (32, 11, 2)."""

    shape = (32, 11, 2)

    def __init__(self, sab: bool, natural: bool) -> None:
        self.sab, self.natural = sab, natural
        # per dealer card: (final score, dealer natural) -> probability, the hidden card drawn first
        self.dealer: dict[int, dict[tuple[int, bool], float]] = {}
        for shown in range(1, 11):
            outcomes: dict[tuple[int, bool], float] = {}
            for hidden in CARDS:
                natural_hand = sorted((shown, hidden)) == [1, 10]
                for score, probability in _dealer_outcomes(shown + hidden, 1 in (shown, hidden)).items():
                    key = (score, natural_hand)
                    outcomes[key] = outcomes.get(key, 0.0) + P_CARD * probability
            self.dealer[shown] = outcomes

    def stick(self, score: int, natural: bool, shown: int) -> float:
        value = 0.0
        for (dealer_score, dealer_natural), probability in self.dealer[shown].items():
            reward = float(np.sign(score - dealer_score))
            if self.sab and natural and not dealer_natural:
                reward = 1.0
            elif not self.sab and self.natural and natural and reward == 1.0:
                reward = 1.5
            value += probability * reward
        return value

    def _value(self, choose: Callable[[int, int, int, float, Callable[[], float]], float]) -> float:
        @cache
        def value(total: int, ace: bool, natural: bool, shown: int) -> float:
            def hit() -> float:
                expected = 0.0
                for card in CARDS:
                    new_total, new_ace = total + card, ace or card == 1
                    bust = _hand_sum(new_total, new_ace) > 21
                    expected += P_CARD * (-1.0 if bust else value(new_total, new_ace, False, shown))
                return expected

            score = _hand_sum(total, ace)
            usable = int(ace and total + 10 <= 21)
            return choose(score, shown, usable, self.stick(score, natural, shown), hit)

        expected = 0.0
        for first in CARDS:
            for second in CARDS:
                for shown in range(1, 11):
                    weight = P_CARD * P_CARD * (4 * P_CARD if shown == 10 else P_CARD)
                    expected += weight * value(first + second, 1 in (first, second), sorted((first, second)) == [1, 10], shown)
        return expected

    def policy_return(self, policy: np.ndarray) -> float:
        return self._value(lambda score, shown, usable, stick, hit: hit() if policy[score, shown, usable] else stick)

    def optimum(self) -> Optimum:
        policy = np.zeros(self.shape, dtype=np.int64)

        def best(score: int, shown: int, usable: int, stick: float, hit: Callable[[], float]) -> float:
            hitting = hit()
            policy[score, shown, usable] = int(hitting > stick)
            return max(stick, hitting)

        value = self._value(best)
        return Optimum(value, policy, value)  # a hand's history adds nothing the observation lacks: no better bound


# ---------------------------------------------------------------------------------------------- per env id
def exact_model(env_id: str, env_kwargs: dict[str, Any] | None = None) -> TabularMDP | BlackjackRules:
    """The exact model of a toy-text env (``gym.make(env_id, **env_kwargs)``); a ValueError for another env, or for
    an env with a transition table but no time limit (give one: ``env_kwargs={"max_episode_steps": ...}``)."""
    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        unwrapped = env.unwrapped
        if type(unwrapped).__name__ == "BlackjackEnv":
            return BlackjackRules(bool(unwrapped.sab), bool(unwrapped.natural))  # type: ignore[attr-defined]
        if not hasattr(unwrapped, "P") or not hasattr(unwrapped, "initial_state_distrib"):
            raise ValueError(
                f"{env_id}: no transition table (env.unwrapped.P and initial_state_distrib) to compute exact returns "
                "from; the toy-text envs FrozenLake, Taxi, CliffWalking and Blackjack have one"
            )
        horizon = env.spec.max_episode_steps if env.spec is not None else None
        if horizon is None:
            raise ValueError(
                f"{env_id} has no time limit, so a greedy policy that loops never ends its episode; give one: "
                "env_kwargs={'max_episode_steps': N}"
            )
        return TabularMDP.of(env, int(horizon))
    finally:
        env.close()


def greedy_policy(model: Any, exact: TabularMDP | BlackjackRules) -> np.ndarray:
    """The greedy action of ``model`` (a table method learnt on the env) for every observation of ``exact``."""
    if isinstance(exact, BlackjackRules):
        score, shown, usable = (axis.ravel() for axis in np.indices(exact.shape))
        actions, _ = model.predict((score, shown, usable), deterministic=True)
        return np.asarray(actions, dtype=np.int64).reshape(exact.shape)
    actions, _ = model.predict(np.arange(len(exact.start)), deterministic=True)
    return np.asarray(actions, dtype=np.int64)


__all__ = ["BlackjackRules", "Optimum", "TabularMDP", "exact_model", "greedy_policy"]
