"""aimem_marl.libm: C's math library element by element, which the batched env and the
networks use instead of numpy's CPU-chosen vector code (numpy's own sin and cos only where
they are libm's)."""

import math

import numpy as np
import pytest

from aimem_marl import libm
from aimem_marl.vector import RodBearingVecEnv

UNARY = [(libm.cos, math.cos), (libm.sin, math.sin), (libm.exp, math.exp)]
BINARY = [(libm.hypot, math.hypot), (libm.atan2, math.atan2)]


@pytest.fixture(params=["element-by-element", "numpy-where-libm"])
def trig_path(request, monkeypatch):
    """Each test below on both of cos's and sin's paths (numpy's only where it is libm's)."""
    if request.param == "element-by-element":
        monkeypatch.setattr(libm, "NUMPY_TRIG_IS_LIBM", False)
    elif not libm.NUMPY_TRIG_IS_LIBM:
        pytest.skip("numpy's sin and cos are not libm's on this CPU")
    return request.param


@pytest.mark.parametrize(("ours", "theirs"), UNARY, ids=["cos", "sin", "exp"])
def test_unary_functions_are_math_element_by_element_in_the_input_shape(ours, theirs, trig_path):
    x = np.random.default_rng(0).uniform(-30.0, 30.0, (7, 3, 2))
    out = ours(x)
    assert out.shape == x.shape and out.dtype == np.float64
    assert out.ravel().tolist() == [theirs(v) for v in x.ravel().tolist()]
    # A strided view and a 0-d input keep their shapes too.
    view = x[:, ::2, 1]
    assert ours(view).tolist() == [[theirs(v) for v in row] for row in view.tolist()]
    assert ours(np.float64(0.25)).shape == ()


@pytest.mark.parametrize(("ours", "theirs"), BINARY, ids=["hypot", "atan2"])
def test_binary_functions_are_math_pair_by_pair(ours, theirs):
    rng = np.random.default_rng(1)
    a, b = rng.normal(0.0, 5.0, (2, 40, 2))
    out = ours(a, b)
    assert out.shape == a.shape
    assert out.ravel().tolist() == list(map(theirs, a.ravel().tolist(), b.ravel().tolist()))


def test_exp_overflows_to_infinity_as_numpy_does():
    assert libm.exp(np.array([1000.0, -1000.0, 0.0])).tolist() == [math.inf, 0.0, 1.0]


def test_numpy_trig_counts_as_libm_only_without_avx512():
    from numpy._core._multiarray_umath import __cpu_features__

    if __cpu_features__["AVX512F"]:
        assert not libm.NUMPY_TRIG_IS_LIBM
    else:  # numpy loops over libm here: the import-time probe agreed
        assert libm.NUMPY_TRIG_IS_LIBM


def test_the_batched_env_steps_without_numpys_vector_trigonometry_where_it_is_not_libm(
    monkeypatch,
):
    """numpy's float64 sin and cos are Intel's SVML on CPUs with AVX-512, a last bit apart from
    the single env's libm for some angles: there the batched env must not call them."""
    monkeypatch.setattr(libm, "NUMPY_TRIG_IS_LIBM", False)
    vec = RodBearingVecEnv(4, start="random", max_cycles=5)
    vec.reset(seed=3)
    actions = np.random.default_rng(3).integers(0, 4, (12, 4, 2))

    def refuse(*args, **kwargs):
        raise AssertionError("numpy's vector sin/cos called")

    monkeypatch.setattr(np, "cos", refuse)
    monkeypatch.setattr(np, "sin", refuse)
    for batch in actions:  # with autoresets (max_cycles=5)
        vec.step(batch)
    vec.state()
    vec.close()


def run_batched(steps: int) -> list[np.ndarray]:
    vec = RodBearingVecEnv(6, start="random", max_cycles=25, layout="overlap")
    out = [vec.reset(seed=11)[0]]
    for batch in np.random.default_rng(11).integers(0, 4, (steps, 6, 2)):
        obs, rewards, *_ = vec.step(batch)
        out += [obs, rewards, vec.state()]
    vec.close()
    return out


def test_both_trig_paths_give_the_batched_env_the_same_bits(monkeypatch):
    if not libm.NUMPY_TRIG_IS_LIBM:
        pytest.skip("numpy's sin and cos are not libm's on this CPU")
    fast = run_batched(120)
    monkeypatch.setattr(libm, "NUMPY_TRIG_IS_LIBM", False)
    slow = run_batched(120)
    assert all(np.array_equal(a, b) for a, b in zip(fast, slow, strict=True))


def test_the_numpy_path_is_numpys_own_sin_and_cos_on_every_cpu(monkeypatch):
    """Where numpy's are libm's, cos and sin hand the array to numpy as it is (checked here
    whatever this CPU's numpy does: the path, not the probe)."""
    monkeypatch.setattr(libm, "NUMPY_TRIG_IS_LIBM", True)
    x = np.random.default_rng(1).uniform(-30.0, 30.0, (5, 4))
    view = x[:, ::2]
    for ours, numpys in ((libm.cos, np.cos), (libm.sin, np.sin)):
        assert ours(x).tobytes() == numpys(x).tobytes() and ours(x).shape == x.shape
        assert ours(view).tobytes() == numpys(view).tobytes()
        assert ours([0.5, 1.0]).dtype == np.float64


@pytest.mark.parametrize("avx512", [True, None])
def test_numpy_trig_is_not_taken_for_libm_where_avx512_is_or_may_be_there(monkeypatch, avx512):
    monkeypatch.setattr(libm, "cpu_has_avx512", lambda: avx512)
    assert libm._numpy_trig_is_libm() is False


def test_numpys_hypot_differs_from_maths_for_some_pairs_and_libms_for_none():
    """Why the batched env takes libm's hypot: numpy's is a last bit apart from ``math.hypot``
    for 532 of 100,000 seeded normal pairs on the development machine (about one in 190;
    the test allows 1 in 1,000 to 1 in 50 for other builds), ours for none."""
    a, b = np.random.default_rng(0).normal(0.0, 3.0, (2, 100_000))
    exact = np.array(list(map(math.hypot, a.tolist(), b.tolist())))
    differ = int((np.hypot(a, b) != exact).sum())
    assert 100 <= differ <= 2_000, differ
    assert (libm.hypot(a, b) == exact).all()
