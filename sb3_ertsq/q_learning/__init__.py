from sb3_ertsq.q_learning.q_learning import QLearning

__all__ = ["QLearning"]
