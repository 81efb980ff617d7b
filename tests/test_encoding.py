import math

import numpy as np
import pytest

from aimem_marl import encoding


def test_team_status_quantises_heading_to_n_e_s_w():
    assert encoding.team_status(math.pi / 2) == 0  # N
    assert encoding.team_status(0.1) == 1  # E
    assert encoding.team_status(-math.pi / 2 + 0.3) == 2  # S
    assert encoding.team_status(math.pi - 0.2) == 3  # W
    assert encoding.team_status(-math.pi + 0.2) == 3


def test_target_status_sectors_front_left_rear_right():
    assert [encoding.target_status(b) for b in (0.0, 1.2, 3.0, -1.2, -3.0)] == [0, 1, 2, 3, 2]


def test_target_bearing_is_relative_to_heading_left_positive():
    bearing = encoding.target_bearing(math.pi / 2, (0.0, 0.0), (-1.0, 0.0))
    assert bearing == pytest.approx(math.pi / 2)


def test_one_hot_code_has_two_hot_bits_and_bipolar_form():
    code = encoding.DEFAULT_CODE
    binary = code.encode(2, 1, "binary")
    assert binary.tolist() == [0, 0, 1, 0, 0, 1, 0, 0]
    assert code.encode(2, 1, "bipolar").tolist() == [-1, -1, 1, -1, -1, 1, -1, -1]
    assert code.minimum_distance() == 2
    assert code.all_antigens().shape == (16, 8)
    with pytest.raises(ValueError, match="read-only"):
        binary[0] = 1  # cached arrays are read-only


def test_custom_code_plugs_in_and_is_validated():
    rng = np.random.default_rng(0)
    table = rng.permutation(np.array([[int(b) for b in f"{i:05b}"] for i in range(16)]))
    code = encoding.AntigenCode(table.reshape(4, 4, 5), name="five_bit")
    assert code.n_bits == 5
    with pytest.raises(ValueError, match="distinct"):
        encoding.AntigenCode(np.zeros((4, 4, 8)))
    with pytest.raises(ValueError, match="shape"):
        encoding.AntigenCode(np.zeros((4, 8)))
    with pytest.raises(ValueError, match="representation"):
        encoding.DEFAULT_CODE.encode(0, 0, "ternary")


def test_wrap_angle_maps_minus_pi_to_pi():
    # The documented range is (-pi, pi]: the bearing's sign at exactly pi is fixed.
    assert encoding.wrap_angle(-math.pi) == math.pi
