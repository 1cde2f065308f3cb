"""sb3_ertsq: ERTS-Q and its baselines as Stable-Baselines3 algorithms."""

from sb3_ertsq.version import __version__

__all__ = ["__version__"]
