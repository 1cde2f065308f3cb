from sb3_ertsq.erts_q.erts_q import ERTSQ

__all__ = ["ERTSQ"]
