"""What a report is made of: one env's records paired by seed, and one row of a paired table."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_ertsq.experiment.engine.spec import EnvPlan
from sb3_ertsq.experiment.stats import PairedDifference


@dataclass
class EnvRecords:
    """One env's records, method by method, on the seeds every method has (in the spec's seed order)."""

    env: EnvPlan
    seeds: list[int]
    by_method: dict[str, list[dict[str, Any]]]
    missing: dict[str, list[int]]

    def lengths(self, method: str) -> np.ndarray:
        return np.asarray([record["lengths"] for record in self.by_method[method]], dtype=np.float64)


@dataclass(frozen=True)
class Comparison:
    """One row of a paired table: ``method`` - the reference on one metric, and the verdict."""

    method: str
    difference: PairedDifference
    holm_p: float
    verdict: str
    wins: int | None  # seeds on which the method is better than the reference (None for a pooled statistic)
