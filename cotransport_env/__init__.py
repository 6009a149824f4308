"""cotransport-env: cooperative aerial transport with no peer communication.

The numerical core (``geometry``, ``dynamics``, ``control``, ``allocation``, ``trajectory``,
``feasibility``) is plain NumPy; the PettingZoo/Gymnasium environments sit on top of it.
"""

from cotransport_env.config import Config, ConfigError, load_config

__all__ = ["Config", "ConfigError", "load_config"]
__version__ = "0.1.0"
