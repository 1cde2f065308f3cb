from sb3_ertsq.tree_dyna_q.tree_dyna_q import TreeDynaQ

__all__ = ["TreeDynaQ"]
