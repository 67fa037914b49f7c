"""hybridnav: multi-drone navigation combining a PPO policy with expert rules.

Public entry points: :func:`make_env`, :func:`make_aec_env`, :mod:`hybridnav.vecenv`,
:func:`load_scenario`.
"""

from hybridnav.config import ScenarioConfig, load_scenario, scenario_names
from hybridnav.errors import ConfigError, HybridnavError

__version__ = "0.1.0"


def make_env(scenario, **overrides):  # type: ignore[no-untyped-def]
    """A PettingZoo ``ParallelEnv`` for a scenario name, TOML path or config (fields overridable)."""
    from hybridnav.env import parallel_env

    return parallel_env(scenario, **overrides)


def make_aec_env(scenario, **overrides):  # type: ignore[no-untyped-def]
    """The same environment through PettingZoo's AEC API (drones act in turn)."""
    from hybridnav.env import env

    return env(scenario, **overrides)


__all__ = ["ConfigError", "HybridnavError", "ScenarioConfig", "load_scenario", "make_aec_env",
           "make_env", "scenario_names", "__version__"]
