"""The paper's environments, installed as ``sb3_ertsq.envs``."""
