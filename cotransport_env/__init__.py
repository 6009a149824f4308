"""cotransport-env: cooperative aerial transport with no peer communication.

The numerical core (``physics``, ``control``, ``sim``, ``trajectory``) is plain
functions over NumPy arrays, each equation one compiled row function (``jit``); the
PettingZoo/Gymnasium environments (``envs``) sit on top of it:

- ``parallel_env(config="paper_8quad", render_mode=None, **overrides)``: PettingZoo ParallelEnv
  (``cotransport_env.envs.parallel`` documents spaces, reward, terminations, infos and arguments);
- ``env(...)``: its AEC version;
- ``make_sb3_vec_env(num_envs, config, **overrides)``: the SB3 VecEnv with parameter sharing
  (it loads stable-baselines3 and torch);
- Gymnasium id ``cotransport_env/CoTransport-v0``: the centralised single-agent env, registered
  on import; ``gymnasium.make("cotransport_env:cotransport_env/CoTransport-v0")`` imports the
  package itself (Gymnasium >= 1.0 has no plugin entry points).

Pages per library (parallel, AEC, Gymnasium, SB3, TorchRL, RLlib, AgileRL) are in ``docs/``.
"""

from typing import Any

import gymnasium

if "cotransport_env/CoTransport-v0" not in gymnasium.registry:
    gymnasium.register(id="cotransport_env/CoTransport-v0",
                       entry_point="cotransport_env.envs.single_agent:CoTransportEnv")

# Imported on first use, so that ``import cotransport_env.<module>`` (a command's ``--help``
# among them) loads only that module and not the compiled core.
_LAZY = {"Config": "cotransport_env.config", "ConfigError": "cotransport_env.config",
         "load_config": "cotransport_env.config", "env": "cotransport_env.envs.aec",
         "parallel_env": "cotransport_env.envs.parallel",
         "make_sb3_vec_env": "cotransport_env.envs.sb3"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'cotransport_env' has no attribute {name!r}")


__all__ = ["Config", "ConfigError", "env", "load_config", "make_sb3_vec_env", "parallel_env"]
__version__ = "0.1.0"
