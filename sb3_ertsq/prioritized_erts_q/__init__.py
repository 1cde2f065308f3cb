from sb3_ertsq.prioritized_erts_q.prioritized_erts_q import PrioritizedERTSQ

__all__ = ["PrioritizedERTSQ"]
