"""The primary response: eqs. (7)-(9) and the idiotypic network's selection and learning."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aimem_marl.encoding import DEFAULT_CODE
from controllers.idiotypic import (
    IdiotypicConfig,
    IdiotypicNetwork,
    antigen_key,
    idiotypic_rate,
    integrate_stimulus,
    simplified_rate,
    squash,
)

ANTIGEN = DEFAULT_CODE.encode(0, 0, "bipolar")
OTHER_ANTIGEN = DEFAULT_CODE.encode(1, 2, "bipolar")


def trained_network(config: IdiotypicConfig, m: list[float], seed: int = 0) -> IdiotypicNetwork:
    """A network whose stimulation of ANTIGEN is exactly ``m`` (learning rate 1)."""
    net = IdiotypicNetwork(config, seed=seed)
    assert config.learning_rate == 1.0
    for behaviour, value in enumerate(m):
        net.reinforce(ANTIGEN, behaviour, value)
    np.testing.assert_array_equal(net.stimulation(ANTIGEN), m)
    return net


# --- eq. (9) -------------------------------------------------------------------------------


def test_squash_matches_eq_9_values() -> None:
    np.testing.assert_allclose(squash(0.5), 0.5)
    np.testing.assert_allclose(squash(0.0), 1.0 / (1.0 + np.exp(0.5)))
    np.testing.assert_allclose(squash(0.0), 0.3775406687981454)
    np.testing.assert_allclose(squash(1.5), 0.7310585786300049)
    np.testing.assert_allclose(squash(np.array([-10.0, 40.0])), [2.7536e-05, 1.0], rtol=1e-3)


def test_squash_is_c_exp_element_by_element_and_keeps_shape_and_extremes() -> None:
    stimulus = np.random.default_rng(0).normal(0.0, 5.0, (3, 4))
    expected = [[1.0 / (1.0 + math.exp(0.5 - value)) for value in row] for row in stimulus]
    got = squash(stimulus)
    assert got.shape == (3, 4)
    assert got.tolist() == expected  # bit for bit
    # exp(0.5 - A) overflows for A far below 0: the concentration is 0, not an error.
    np.testing.assert_array_equal(squash(np.array([-1e4, 1e4])), [0.0, 1.0])


def test_matvec_sums_each_row_in_index_order() -> None:
    from controllers.idiotypic import _matvec

    rng = np.random.default_rng(1)
    matrix, vector = rng.normal(size=(4, 4)), rng.normal(size=4)
    ordered = [((r[0] * vector[0] + r[1] * vector[1]) + r[2] * vector[2]) + r[3] * vector[3]
               for r in matrix.tolist()]  # fmt: skip
    assert _matvec(matrix, vector).tolist() == ordered  # bit for bit
    # A transposed (non-contiguous) matrix is summed in the same index order, bit for bit.
    ordered_t = [((r[0] * vector[0] + r[1] * vector[1]) + r[2] * vector[2]) + r[3] * vector[3]
                 for r in matrix.T.tolist()]  # fmt: skip
    assert _matvec(matrix.T, vector).tolist() == ordered_t
    np.testing.assert_allclose(_matvec(matrix.T, vector), matrix.T @ vector, rtol=1e-12)


def test_squash_fed_back_on_itself_erases_the_state() -> None:
    # NOTES.md: c <- squash(c) drives every start value to the fixed point 0.5, which is why
    # the network keeps the stimulus A and the concentration a apart.
    values = np.array([-5.0, 0.0, 0.9, 7.0])
    for _ in range(60):
        values = squash(values)
    np.testing.assert_allclose(values, 0.5, atol=1e-6)


# --- eqs. (7) and (8): one Euler step by hand ------------------------------------------------


def test_one_euler_step_of_eq_8_matches_hand_computation() -> None:
    # A = 0.5 everywhere, so a = 0.5; A' = A + dt (k4 m - k5) a
    #   = 0.5 + 0.1 * (1 * m - 0.1) * 0.5 for m = (1, 0, -1, 0.5).
    config = IdiotypicConfig(mode="simplified", k4=1.0, k5=0.1, dt=0.1, substeps=1, normalise=False)
    m = np.array([1.0, 0.0, -1.0, 0.5])
    new = integrate_stimulus(np.full(4, 0.5), m, np.zeros((4, 4)), config)
    np.testing.assert_allclose(new, [0.545, 0.495, 0.445, 0.52])
    # normalise (the default) shifts all four by the same amount, back to mean A0 = 0.5.
    shifted = integrate_stimulus(
        np.full(4, 0.5), m, np.zeros((4, 4)), dataclasses.replace(config, normalise=True)
    )
    np.testing.assert_allclose(shifted, np.array([0.545, 0.495, 0.445, 0.52]) - 0.00125)
    assert shifted.mean() == pytest.approx(0.5)
    np.testing.assert_allclose(
        simplified_rate(np.full(4, 0.5), m, 1.0, 0.1), [0.45, -0.05, -0.55, 0.2]
    )


def test_one_euler_step_of_eq_7_matches_hand_computation() -> None:
    # Two antibodies, a = (0.5, 0.5), m = (0.2, -0.4), m_ij = [[0, 1], [0.5, 0]], k3 = 2:
    # dA_0 = m_10 a0 a1 - k3 m_01 a0 a1 + k4 m_0 a0 - k5 a0
    #      = 0.5*0.25 - 2*1*0.25 + 0.2*0.5 - 0.1*0.5 = 0.125 - 0.5 + 0.1 - 0.05 = -0.325
    # dA_1 = m_01 a1 a0 - k3 m_10 a1 a0 + k4 m_1 a1 - k5 a1
    #      = 1*0.25 - 2*0.5*0.25 - 0.4*0.5 - 0.1*0.5 = 0.25 - 0.25 - 0.2 - 0.05 = -0.25
    # A' = 0.5 + 0.1 * dA = (0.4675, 0.475)
    m_ij = ((0.0, 1.0), (0.5, 0.0))
    a = np.array([0.5, 0.5])
    m = np.array([0.2, -0.4])
    rate = idiotypic_rate(a, m, np.array(m_ij), k3=2.0, k4=1.0, k5=0.1)
    np.testing.assert_allclose(rate, [-0.325, -0.25])
    config = IdiotypicConfig(
        n_antibodies=2,
        mode="full",
        k3=2.0,
        k4=1.0,
        k5=0.1,
        dt=0.1,
        substeps=1,
        initial_stimulus=0.5,
        learning_rate=1.0,
        idiotypic_matrix=m_ij,
        normalise=False,
    )
    net = IdiotypicNetwork(config, seed=0)
    net.reinforce(ANTIGEN, 0, 0.2)
    net.reinforce(ANTIGEN, 1, -0.4)
    net.step(ANTIGEN)
    np.testing.assert_allclose(net.stimulus, [0.4675, 0.475])


def test_eq_7_uses_the_corrected_stimulation_term() -> None:
    # Farmer's term is m_ji a_i a_j; the paper's printed m_ji a_j a_j would make antibody 0's
    # stimulation independent of its own concentration. With a0 = 0 it must vanish.
    m_ij = np.array([[0.0, 0.0], [1.0, 0.0]])  # antibody 1 stimulates antibody 0
    rate = idiotypic_rate(np.array([0.0, 0.8]), np.zeros(2), m_ij, k3=0.0, k4=0.0, k5=0.0)
    np.testing.assert_allclose(rate, [0.0, 0.0])
    rate = idiotypic_rate(np.array([0.5, 0.8]), np.zeros(2), m_ij, k3=0.0, k4=0.0, k5=0.0)
    np.testing.assert_allclose(rate, [0.4, 0.0])


def test_full_mode_without_idiotypic_terms_equals_simplified_mode() -> None:
    m = [0.3, -0.2, 0.7, 0.1]
    full = trained_network(IdiotypicConfig(mode="full", learning_rate=1.0), m)
    simple = trained_network(IdiotypicConfig(mode="simplified", learning_rate=1.0), m)
    for _ in range(5):
        full.step(ANTIGEN)
        simple.step(ANTIGEN)
    np.testing.assert_allclose(full.stimulus, simple.stimulus)


# --- selection -------------------------------------------------------------------------------


def test_simplified_network_always_picks_argmax_stimulation() -> None:
    rng = np.random.default_rng(1)
    config = IdiotypicConfig(mode="simplified", learning_rate=1.0)
    for case in range(100):
        m = rng.uniform(-1.0, 1.0, size=4)
        net = trained_network(config, m.tolist(), seed=case)
        for _ in range(int(rng.integers(1, 20))):
            net.step(ANTIGEN)
            assert net.select() == int(np.argmax(m))


def test_non_zero_idiotypic_matrix_changes_the_winner() -> None:
    # The antigen favours antibody 0 (m_0 = 0.5 > m_1 = 0.4); m_01 = 1 makes antibody 0
    # stimulate antibody 1 and antibody 1 suppress antibody 0 (eq. 7).
    m = [0.5, 0.4, 0.0, 0.0]
    matrix = ((0.0, 1.0, 0.0, 0.0), (0.0,) * 4, (0.0,) * 4, (0.0,) * 4)
    simple = trained_network(IdiotypicConfig(mode="simplified", learning_rate=1.0), m)
    full = trained_network(
        IdiotypicConfig(mode="full", learning_rate=1.0, idiotypic_matrix=matrix), m
    )
    for _ in range(3):
        simple.step(ANTIGEN)
        full.step(ANTIGEN)
        assert simple.select() == 0
        assert full.select() == 1
    assert full.concentration[1] > full.concentration[0]


def test_seeded_tie_breaking_is_reproducible_and_uses_every_behaviour() -> None:
    def choices(seed: int) -> list[int]:
        net = IdiotypicNetwork(IdiotypicConfig(), seed=seed)
        picks = []
        for _ in range(60):
            net.step(ANTIGEN)  # nothing learned: every stimulus stays equal, always a tie
            picks.append(net.select())
        return picks

    assert choices(3) == choices(3)
    assert choices(3) != choices(4)
    assert set(choices(3)) == {0, 1, 2, 3}


def test_get_and_set_state_replay_the_same_choices() -> None:
    net = IdiotypicNetwork(IdiotypicConfig(selection="roulette", temperature=0.5), seed=7)
    net.reinforce(ANTIGEN, 2, 0.3)
    net.step(ANTIGEN)
    state = net.get_state()
    first = [net.select() for _ in range(30)]
    net.reinforce(ANTIGEN, 1, 1.0)  # change everything after the snapshot
    net.step(OTHER_ANTIGEN)
    net.set_state(state)
    assert [net.select() for _ in range(30)] == first
    np.testing.assert_array_equal(net.stimulation(ANTIGEN), [0.0, 0.0, 0.15, 0.0])


def test_roulette_follows_the_softmax_of_concentrations() -> None:
    # A temperature at which every behaviour keeps a share: argmax, or another temperature
    # (a / T**2 is a / 0.25 here), is 0.1 or more away from the softmax on some behaviour.
    config = IdiotypicConfig(selection="roulette", temperature=0.5, learning_rate=1.0)
    net = trained_network(config, [1.0, 0.0, -0.5, -1.0], seed=0)
    for _ in range(3):
        net.step(ANTIGEN)
    a = net.concentration
    p = np.exp(a / 0.5) / np.exp(a / 0.5).sum()
    assert p.max() < 0.6 and p.min() > 0.1
    picks = np.array([net.select() for _ in range(4000)])  # seeded: the same picks every run
    np.testing.assert_allclose(np.bincount(picks, minlength=4) / 4000, p, atol=0.03)


# --- learning --------------------------------------------------------------------------------


def test_reinforce_moves_stimulation_towards_clipped_improvement() -> None:
    net = IdiotypicNetwork(IdiotypicConfig(learning_rate=0.5), seed=0)
    net.reinforce(ANTIGEN, 2, 0.4)
    np.testing.assert_allclose(net.stimulation(ANTIGEN), [0.0, 0.0, 0.2, 0.0])
    net.reinforce(ANTIGEN, 2, 5.0)  # clipped to 1: 0.5 * 0.2 + 0.5 * 1
    np.testing.assert_allclose(net.stimulation(ANTIGEN), [0.0, 0.0, 0.6, 0.0])
    net.reinforce(ANTIGEN, 0, -3.0)  # clipped to -1: suppressed
    np.testing.assert_allclose(net.stimulation(ANTIGEN), [-0.5, 0.0, 0.6, 0.0])
    np.testing.assert_array_equal(net.stimulation(OTHER_ANTIGEN), np.zeros(4))
    assert net.n_antigens == 1


def test_reinforce_averages_the_gain_as_measured_when_clipping_is_off() -> None:
    net = IdiotypicNetwork(IdiotypicConfig(learning_rate=0.5, clip_reinforcement=False), seed=0)
    net.reinforce(ANTIGEN, 2, 5.0)
    net.reinforce(ANTIGEN, 0, -3.0)
    np.testing.assert_allclose(net.stimulation(ANTIGEN), [-1.5, 0.0, 2.5, 0.0])


def test_eq9_read_literally_squashes_the_state_itself() -> None:
    """squash_feedback: each Euler step moves the concentration c by dt * rate(c) and then
    sets c <- squash(c); the state is the concentration, in (0, 1), and selection reads it."""
    config = IdiotypicConfig(
        squash_feedback=True, normalise=False, substeps=1, dt=0.5, k4=1.0, k5=0.1
    )
    m = np.array([1.0, -1.0, 0.0, 0.5])
    c = np.full(4, 0.5)
    new = integrate_stimulus(c, m, np.zeros((4, 4)), config)
    expected = squash(c + config.dt * simplified_rate(c, m, config.k4, config.k5))
    np.testing.assert_array_equal(new, expected)
    # By hand (dt 0.5, k4 1, k5 0.1): c + 0.5 (m - 0.1) 0.5, then eq. 9.
    moved = [0.725, 0.225, 0.475, 0.6]
    np.testing.assert_allclose(new, [1 / (1 + math.exp(0.5 - x)) for x in moved], rtol=1e-14)
    net = IdiotypicNetwork(dataclasses.replace(config, substeps=2), seed=0)
    net.reinforce(ANTIGEN, 3, 1.0)
    for _ in range(50):
        net.step(ANTIGEN)
    np.testing.assert_array_equal(net.concentration, net.stimulus)
    assert ((net.concentration > 0) & (net.concentration < 1)).all()
    assert net.select() == 3
    # A contraction: from any start the concentrations settle at the same point, the past
    # forgotten (the default reading keeps the lead the past gave).
    other = IdiotypicNetwork(dataclasses.replace(config, substeps=2), seed=0)
    other.reinforce(ANTIGEN, 3, 1.0)
    other.add_stimulus(np.array([0.4, -0.3, 0.2, -0.1]))
    for _ in range(50):
        other.step(ANTIGEN)
    np.testing.assert_allclose(other.concentration, net.concentration, atol=1e-9)


def test_stimulation_is_keyed_by_antigen_values_not_dtype() -> None:
    net = IdiotypicNetwork(IdiotypicConfig(learning_rate=1.0), seed=0)
    net.reinforce(ANTIGEN, 1, 0.5)
    np.testing.assert_array_equal(net.stimulation(ANTIGEN.astype(np.int64)), [0, 0.5, 0, 0])
    net.reinforce((0, 3), 3, 0.25)  # a (team status, target status) tuple is a key too
    np.testing.assert_array_equal(net.stimulation((0, 3)), [0, 0, 0, 0.25])
    assert antigen_key(ANTIGEN) == antigen_key(list(ANTIGEN))
    with pytest.raises(ValueError, match="antigen"):
        antigen_key(np.array([0.5, 1.0]))


def test_learned_idiotypic_matrix_lets_the_rewarded_antibody_suppress_the_others() -> None:
    config = IdiotypicConfig(mode="full", learn_idiotypic=True, idiotypic_rate=0.5)
    net = IdiotypicNetwork(config, seed=0)
    net.reinforce(ANTIGEN, 2, 0.8)
    expected = np.zeros((4, 4))
    expected[[0, 1, 3], 2] = 0.4
    np.testing.assert_allclose(net.idiotypic_matrix, expected)
    net.reinforce(ANTIGEN, 2, -0.8)
    expected[[0, 1, 3], 2] = 0.5 * 0.4 - 0.5 * 0.8
    np.testing.assert_allclose(net.idiotypic_matrix, expected)
    assert not IdiotypicNetwork(IdiotypicConfig(), seed=0).idiotypic_matrix.any()


def test_reset_forgets_everything_and_reset_stimulus_keeps_learning() -> None:
    matrix = tuple(tuple(0.1 if i != j else 0.0 for j in range(4)) for i in range(4))
    config = IdiotypicConfig(
        mode="full", learn_idiotypic=True, idiotypic_matrix=matrix, initial_stimulus=0.2
    )
    net = IdiotypicNetwork(config, seed=0)
    net.reinforce(ANTIGEN, 1, 1.0)
    net.step(ANTIGEN)
    net.reset_stimulus()
    np.testing.assert_array_equal(net.stimulus, np.full(4, 0.2))
    assert net.stimulation(ANTIGEN)[1] == 0.5
    net.reset()
    np.testing.assert_array_equal(net.stimulus, np.full(4, 0.2))
    np.testing.assert_array_equal(net.stimulation(ANTIGEN), np.zeros(4))
    np.testing.assert_array_equal(net.idiotypic_matrix, np.array(matrix))
    assert net.n_antigens == 0


def test_reset_with_seed_replays_tie_breaking() -> None:
    net = IdiotypicNetwork(IdiotypicConfig(), seed=11)
    first = [net.select() for _ in range(20)]
    net.reset(seed=11)
    assert [net.select() for _ in range(20)] == first


# --- validation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_antibodies", 0),
        ("mode", "partial"),
        ("k3", -1.0),
        ("k5", float("nan")),
        ("dt", 0.0),
        ("dt", 5.0),
        ("substeps", 0),
        ("selection", "best"),
        ("temperature", 0.0),
        ("learning_rate", 0.0),
        ("learning_rate", 1.5),
        ("idiotypic_rate", -0.1),
        ("idiotypic_matrix", ((0.0, 1.0), (1.0, 0.0))),
    ],
)
def test_config_rejects_out_of_range_fields_naming_them(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"IdiotypicConfig.{field}"):
        IdiotypicConfig(**{field: value})


def test_reinforce_rejects_bad_behaviour_and_improvement() -> None:
    net = IdiotypicNetwork(IdiotypicConfig(), seed=0)
    with pytest.raises(ValueError, match="behaviour"):
        net.reinforce(ANTIGEN, 4, 0.1)
    with pytest.raises(ValueError, match="improvement"):
        net.reinforce(ANTIGEN, 0, float("inf"))


def test_stimulus_range_clips_the_stimulus_on_both_sides_of_its_start():
    from controllers.idiotypic import IdiotypicConfig, integrate_stimulus

    c = IdiotypicConfig(stimulus_range=0.1, normalise=False, substeps=1, dt=1.0)
    s = np.array([0.5, 5.0, -5.0, 0.5])
    new = integrate_stimulus(s, np.array([1.0, 1.0, -1.0, 0.0]), np.zeros((4, 4)), c)
    assert new[1] == 0.6 and new[2] == 0.4


def test_squash_fed_back_with_normalise_squashes_then_recentres():
    # The *paper literal, eq. 9 on c* row runs with normalise on: squash first, then shift.
    from controllers.idiotypic import IdiotypicConfig, integrate_stimulus, simplified_rate, squash

    c = IdiotypicConfig(squash_feedback=True, normalise=True, substeps=1)
    m, s = np.array([1.0, -1.0, 0.0, 0.5]), np.full(4, 0.5)
    expected = squash(s + c.dt * simplified_rate(s, m, c.k4, c.k5))
    expected += c.initial_stimulus - expected.mean()
    np.testing.assert_allclose(integrate_stimulus(s, m, np.zeros((4, 4)), c), expected)


def test_prime_clips_the_stimulation_to_its_documented_range():
    from aimem_marl.encoding import DEFAULT_CODE
    from controllers.idiotypic import IdiotypicConfig, IdiotypicNetwork

    net = IdiotypicNetwork(IdiotypicConfig(), seed=0)
    antigen = DEFAULT_CODE.encode(0, 0, "bipolar")
    assert net.prime(antigen, np.array([3.0, -3.0, 0.2, 0.0]))
    np.testing.assert_array_equal(net.stimulation(antigen), [1.0, -1.0, 0.2, 0.0])
