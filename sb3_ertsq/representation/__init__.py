"""How an observation becomes the rows of a table: discrete(·) of section 3.1 and the seam beyond it.

- :mod:`~sb3_ertsq.representation.uniform_grid`: the uniform grid, the first representation;
- :mod:`~sb3_ertsq.representation.discretize`: the wrapper that applies it to an env (observations ``{"state", "cell"}``);
- :mod:`~sb3_ertsq.representation.tile_coding`: tile coding, Q as the sum of k offset tilings' weights;
- :mod:`~sb3_ertsq.representation.factory`: the representation an algorithm's ``policy_kwargs`` name.
"""

from sb3_ertsq.representation.discretize import CELL_KEY, STATE_KEY, DiscretizeObservation
from sb3_ertsq.representation.tile_coding import TileCoding
from sb3_ertsq.representation.uniform_grid import Bounds, UniformGrid

__all__ = ["CELL_KEY", "STATE_KEY", "Bounds", "DiscretizeObservation", "TileCoding", "UniformGrid"]
