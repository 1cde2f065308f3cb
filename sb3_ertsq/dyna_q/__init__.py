from sb3_ertsq.dyna_q.dyna_q import DynaQ

__all__ = ["DynaQ"]
