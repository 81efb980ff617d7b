"""C's math library on arrays, element by element: the same bits on every CPU.

The single env computes with :mod:`math`, which calls C's libm. numpy's own vector code for
float64 ``sin``, ``cos``, ``exp`` and others is chosen by the CPU: on a CPU with AVX-512 it is
Intel's SVML, whose last bit differs from libm's for some inputs (numpy issue #23523), and
``np.hypot`` differs from ``math.hypot`` in the last bit for about one pair in 200 (532 of
100,000 seeded normal pairs on the development machine, ``tests/test_libm.py``).
A trajectory turns on such a bit, so the batched env and the networks, which must give the
single env's numbers and the same numbers everywhere, go through these functions instead.
Element by element is slower than numpy's loop, so :func:`cos` and :func:`sin` hand their
arrays to numpy where numpy's are libm's here (:data:`NUMPY_TRIG_IS_LIBM`).
"""

from __future__ import annotations

import math

import numpy as np


def cpu_has_avx512() -> bool | None:
    """Whether numpy finds AVX-512 (AVX512F) on this CPU; None where numpy does not say."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:
        return None
    return bool(features["AVX512F"]) if "AVX512F" in features else None


def _numpy_trig_is_libm() -> bool:
    """Whether numpy's float64 ``sin`` and ``cos`` are libm's on this CPU.

    numpy (2.4, pinned in constraints.txt) has vector code for them only for CPUs with
    AVX-512 (SVML); elsewhere it loops over libm. Where numpy does not say which features
    the CPU has, or a probe of 4,097 angles in [-20, 20] finds a last bit apart, no.
    """
    if cpu_has_avx512() is not False:
        return False
    probe = np.linspace(-20.0, 20.0, 4097)
    values = probe.tolist()
    return np.cos(probe).tolist() == list(map(math.cos, values)) and np.sin(probe).tolist() == list(
        map(math.sin, values)
    )


# Read once, at import; the tests set it to False to run the element-by-element path.
NUMPY_TRIG_IS_LIBM: bool = _numpy_trig_is_libm()


def _apply(function: object, *arrays: np.ndarray) -> np.ndarray:
    """``function`` of each element (of each tuple of elements), float64, in the first's shape."""
    shape = np.shape(arrays[0])
    columns = [np.asarray(a, dtype=np.float64).ravel().tolist() for a in arrays]
    return np.fromiter(map(function, *columns), np.float64, math.prod(shape)).reshape(shape)


def cos(x: np.ndarray) -> np.ndarray:
    """``math.cos`` of each element (through numpy's ``cos`` where it is libm's)."""
    if NUMPY_TRIG_IS_LIBM:
        return np.cos(np.asarray(x, dtype=np.float64))
    return _apply(math.cos, x)


def sin(x: np.ndarray) -> np.ndarray:
    """``math.sin`` of each element (through numpy's ``sin`` where it is libm's)."""
    if NUMPY_TRIG_IS_LIBM:
        return np.sin(np.asarray(x, dtype=np.float64))
    return _apply(math.sin, x)


def hypot(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """``math.hypot`` of each pair of elements (``dx`` and ``dy`` of one shape)."""
    return _apply(math.hypot, dx, dy)


def atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``math.atan2`` of each pair of elements (``y`` and ``x`` of one shape)."""
    return _apply(math.atan2, y, x)


def exp(x: np.ndarray) -> np.ndarray:
    """``math.exp`` of each element, ``inf`` where it overflows (as numpy's ``exp``)."""
    return _apply(_exp_one, x)


def _exp_one(value: float) -> float:
    try:
        return math.exp(value)
    except OverflowError:
        return math.inf
