from sb3_ertsq.er_q_learning.er_q_learning import ERQLearning

__all__ = ["ERQLearning"]
