"""hybridnav: multi-drone navigation combining a PPO policy with expert rules.

Public entry points: :func:`make_env`, :func:`make_aec_env`, :mod:`hybridnav.vecenv`,
:func:`load_scenario`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from hybridnav.config import ScenarioConfig, load_scenario, scenario_names
from hybridnav.errors import ConfigError, HybridnavError

if TYPE_CHECKING:  # importing the env pulls in PettingZoo and gymnasium: only when one is made
    from pettingzoo import AECEnv

    from hybridnav.env import HybridNavParallelEnv

__version__ = "0.1.0"


def make_env(scenario: str | Path | ScenarioConfig, **options: Any) -> HybridNavParallelEnv:
    """A PettingZoo ``ParallelEnv`` for a shipped scenario name, a TOML path or a config.

    ``options``: ``render_mode`` (None, "ansi", "rgb_array", "human"), ``render_size`` (pixels), and any
    scenario field to override (validated; a bad one raises :class:`ConfigError` naming it).
    """
    from hybridnav.env import parallel_env

    return parallel_env(scenario, **options)


def make_aec_env(scenario: str | Path | ScenarioConfig, **options: Any) -> AECEnv:
    """The same environment through PettingZoo's AEC API (drones act in turn); options as :func:`make_env`."""
    from hybridnav.env import env

    return env(scenario, **options)


__all__ = ["ConfigError", "HybridnavError", "ScenarioConfig", "load_scenario", "make_aec_env",
           "make_env", "scenario_names", "__version__"]
