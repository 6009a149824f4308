"""cotransport-env: cooperative aerial transport with no peer communication.

The numerical core (``physics``, ``control``, ``sim``, ``trajectory``, ``feasibility``) is plain
functions over NumPy arrays, each equation one compiled row function (``jit``); the
PettingZoo/Gymnasium environments (``envs``) sit on top of it:

- ``parallel_env(config="paper_8quad", render_mode=None, **overrides)``: PettingZoo ParallelEnv
  (``cotransport_env.envs.parallel`` documents spaces, reward, terminations, infos and arguments);
- ``env(...)``: its AEC version;
- ``make_sb3_vec_env(num_envs, config, **overrides)``: the SB3 VecEnv with parameter sharing
  (imported on first use: it loads stable-baselines3 and torch);
- Gymnasium id ``cotransport_env/CoTransport-v0``: the centralised single-agent env, registered
  on import; ``gymnasium.make("cotransport_env:cotransport_env/CoTransport-v0")`` imports the
  package itself (Gymnasium >= 1.0 has no plugin entry points).

Pages per library (parallel, AEC, Gymnasium, SB3, TorchRL, RLlib, AgileRL) are in ``docs/``.
"""

from typing import Any

import gymnasium

from cotransport_env.config import Config, ConfigError, load_config

if "cotransport_env/CoTransport-v0" not in gymnasium.registry:
    gymnasium.register(id="cotransport_env/CoTransport-v0",
                       entry_point="cotransport_env.envs.single_agent:CoTransportEnv")


def __getattr__(name: str) -> Any:
    # The environments load the compiled core; importing any submodule runs this file first, so
    # they are imported on first use, and ``import cotransport_env.config`` stays light.
    if name in ("env", "parallel_env"):
        from cotransport_env.envs import parallel

        return getattr(parallel, name)
    if name == "make_sb3_vec_env":
        from cotransport_env.envs.sb3 import make_sb3_vec_env

        return make_sb3_vec_env
    raise AttributeError(f"module 'cotransport_env' has no attribute {name!r}")


__all__ = ["Config", "ConfigError", "env", "load_config", "make_sb3_vec_env", "parallel_env"]
__version__ = "0.1.0"
