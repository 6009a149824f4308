"""The faces of the task: the batched task (``task``: actions, reward, terminations), the
PettingZoo parallel and AEC environments (``parallel``, ``aec``), the centralised Gymnasium
environment (``single_agent``), the SB3 VecEnv view (``sb3``) and rendering (``render``)."""
