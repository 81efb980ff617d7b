import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# Every env steps with its physics invariants checked (a body outside the arena raises).
# Set, not defaulted: an exported AIMEM_DEBUG=0 must not switch the checks off in the tests.
os.environ["AIMEM_DEBUG"] = "1"

import numpy as np
import pytest
from hypothesis import settings

from aimem_marl.rod_bearing import INFO_FIELDS, RodBearingEnv

# The suite's hypothesis tests draw the same examples on every run and every machine (seeded
# from each test's name, no example database), so a run's outcome depends on the code alone.
# `make fuzz` (AIMEM_FUZZ=explore) searches instead: fresh random examples each run, many
# more of them (tests/test_fuzz.py scales its own counts by the same factor), failures kept in
# .hypothesis/ and printed with the blob that replays them.
settings.register_profile("fixed", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, max_examples=2500, print_blob=True)


def pytest_configure(config):
    profile = os.environ.get("AIMEM_FUZZ", "fixed")
    if profile not in ("fixed", "explore"):
        raise pytest.UsageError(f"AIMEM_FUZZ: expected 'fixed' or 'explore', got {profile!r}")
    settings.load_profile(profile)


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


@pytest.fixture
def in_new_process():
    """``run(code) -> str``: what ``code`` prints, run by a new Python process from the
    repository root with a hash seed of its own (stripped of the last newline)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent

    def run(code: str) -> str:
        env = {**os.environ, "PYTHONHASHSEED": "4321"}
        done = subprocess.run(
            [sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr
        return done.stdout.rstrip("\n")

    return run
