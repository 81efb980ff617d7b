"""aimem-marl: the rod-bearing world of the artificial immune system memory study.

``aimem_marl`` is the world (kinematics, pymunk physics, the PettingZoo environment,
antigen encodings, rendering); it never imports ``controllers`` or ``experiments``.
"""

from __future__ import annotations

import pettingzoo

from aimem_marl.config import RodBearingConfig
from aimem_marl.rod_bearing import (
    AGENTS,
    INFO_FIELDS,
    START_NAMES,
    RodBearingEnv,
    env,
    parallel_env,
    raw_env,
)

ENV_ID = "aimem/RodBearing-v0"

__all__ = [
    "AGENTS",
    "ENV_ID",
    "INFO_FIELDS",
    "START_NAMES",
    "RodBearingConfig",
    "RodBearingEnv",
    "env",
    "parallel_env",
    "raw_env",
]
__version__ = "0.1.0"


def _register() -> None:
    for env_type, entry in (("parallel", parallel_env), ("aec", env)):
        try:
            pettingzoo.register(env_type, ENV_ID, entry)
        except Exception as error:  # already registered in this process
            if "already" not in str(error).lower():
                raise


_register()
