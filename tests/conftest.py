import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# Every env steps with its physics invariants checked (a body outside the arena raises).
# Set, not defaulted: an exported AIMEM_DEBUG=0 must not switch the checks off in the tests.
os.environ["AIMEM_DEBUG"] = "1"

import numpy as np
import pytest

from aimem_marl.rod_bearing import INFO_FIELDS, RodBearingEnv


def check_flat_infos(infos: dict) -> None:
    """Every consumer's contract: per agent a flat dict with exactly INFO_FIELDS, each value a
    number, a bool or an int8 array of shape (8,) (what TorchRL stores as a tensor)."""
    for agent, info in infos.items():
        assert tuple(info) == INFO_FIELDS, (agent, tuple(info))
        for key, value in info.items():
            if isinstance(value, np.ndarray):
                assert value.dtype == np.int8 and value.shape == (8,), (agent, key)
            else:
                assert isinstance(value, bool | int | float), (agent, key, type(value))


@pytest.fixture(autouse=True)
def _flat_infos_everywhere(monkeypatch):
    """Every env any test builds hands out flat infos, at reset and at every step."""
    original = RodBearingEnv._infos

    def checked(self):
        infos = original(self)
        check_flat_infos(infos)
        return infos

    monkeypatch.setattr(RodBearingEnv, "_infos", checked)
