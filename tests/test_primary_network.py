"""The primary response's network: persistent dynamics, every constant live, every switch real."""

from __future__ import annotations

import json

import numpy as np
import pytest

import aimem_marl
from aimem_marl.behaviours import FORWARD, TURN_LEFT
from aimem_marl.encoding import DEFAULT_CODE
from controllers import REGISTRY, make_controller
from controllers.idiotypic import IdiotypicConfig, IdiotypicNetwork
from controllers.memory import HeteroAssociativeMemory, MemoryConfig
from controllers.teams import (
    ImmuneConfig,
    JointTeamController,
    LossyChannel,
    PerRobotController,
    with_overrides,
)
from experiments import ablations
from experiments.common import immune_config, parse_overrides, run_episode


def behaviours(config: ImmuneConfig, seed: int = 0, start: str = "N", cycles: int = 80) -> list:
    """The behaviour sequence of one seeded primary episode of the joint controller."""
    env = aimem_marl.parallel_env(start=start, max_cycles=cycles)
    controller = JointTeamController(env, config=config, seed=seed)
    controller.reset()
    chosen: list[int] = []

    def policy(observations, infos):
        actions = controller(observations, infos)
        chosen.append(int(actions["robot_0"]))
        return actions

    run_episode(env, policy, seed=seed, on_step=controller.observe)
    return chosen


# Each network constant through --immune, with the base configuration in which it acts.
# n_antibodies cannot change (the controllers need Table I's 4 behaviours); k3 acts only
# through a non-zero m_ij (the full mode with a random or learned matrix); temperature only
# under roulette selection; idiotypic_rate only when m_ij is learned; idiotypic_scale only
# with a random m_ij.
FULL_RANDOM = ["network.mode=full", "network.idiotypic_init=random"]
CONSTANTS = [
    ([], "network.k4=3"),
    ([], "network.k4=0.3"),
    ([], "network.k5=0.5"),
    ([], "network.k5=0"),
    ([], "network.dt=0.1"),
    ([], "network.substeps=1"),
    ([], "network.initial_stimulus=-2"),
    ([], "network.learning_rate=0.2"),
    ([], "network.normalise=false"),
    ([], "network.stimulus_range=1"),
    ([], "network.persistence=antigen"),
    ([], "network.selection=roulette"),
    ([], "network.mode=full"),  # with a random m_ij (idiotypic_init, below) it matters
    (["network.mode=full"], "network.idiotypic_init=random"),
    (["network.mode=full"], "network.learn_idiotypic=true"),
    (FULL_RANDOM, "network.k3=3"),
    (FULL_RANDOM, "network.k3=0"),
    (FULL_RANDOM, "network.idiotypic_scale=0.1"),
    (["network.mode=full", "network.learn_idiotypic=true"], "network.idiotypic_rate=0.5"),
    (["network.selection=roulette"], "network.temperature=1"),
]


@pytest.mark.parametrize(("base", "change"), CONSTANTS, ids=[c for _, c in CONSTANTS])
def test_each_network_constant_changes_a_seeded_primary_episode(base, change):
    before = behaviours(immune_config(base))
    after = behaviours(immune_config([*base, change]))
    if change == "network.mode=full":
        # Eq. 7 with m_ij = 0 is eq. 8 term for term: no change until m_ij is non-zero.
        assert after == before
        return
    assert after != before, f"{change} left the behaviour sequence unchanged"


@pytest.mark.parametrize("change", ["network.k4=3", "network.dt=0.1", "network.k5=0.5"])
def test_the_table_reads_no_network_constant(change):
    table = immune_config(["primary=table"])
    assert behaviours(table) == behaviours(immune_config(["primary=table", change]))


def test_stimuli_persist_across_antigens_and_restart_only_with_the_episode():
    env = aimem_marl.parallel_env()
    controller = JointTeamController(env, seed=0)
    cell = controller.cells[0]
    first = DEFAULT_CODE.encode(1, 1, "bipolar")
    second = DEFAULT_CODE.encode(1, 0, "bipolar")
    cell.network.reinforce(first, TURN_LEFT, 1.0)
    for _ in range(3):
        cell.respond(first, 2.0, 1.0)
        cell.decision = None
    carried = cell.network.stimulus
    assert carried[TURN_LEFT] > carried.max() - 1e-12  # turn left leads under `first`
    cell.respond(second, 2.0, 0.0)  # a new antigen: the lead carries over
    assert cell.network.select() == TURN_LEFT
    assert cell.network.stimulus[TURN_LEFT] > 0.5
    controller.reset()
    np.testing.assert_array_equal(cell.network.stimulus, np.full(4, 0.5))
    # persistence="antigen" restarts the stimuli at the new antigen instead.
    restart = JointTeamController(env, ImmuneConfig(IdiotypicConfig(persistence="antigen")))
    cell = restart.cells[0]
    cell.network.reinforce(first, TURN_LEFT, 1.0)
    cell.respond(first, 2.0, 1.0)
    cell.respond(second, 2.0, 0.0)
    assert np.ptp(cell.network.stimulus) < 0.1


def test_random_idiotypic_matrix_is_seeded_off_diagonal_and_survives_reset():
    config = IdiotypicConfig(mode="full", idiotypic_init="random", idiotypic_scale=0.3)
    a, b = IdiotypicNetwork(config, seed=4), IdiotypicNetwork(config, seed=4)
    np.testing.assert_array_equal(a.idiotypic_matrix, b.idiotypic_matrix)
    m = a.idiotypic_matrix
    assert np.all(np.diag(m) == 0) and np.abs(m).max() <= 0.3 and np.abs(m).max() > 0
    assert not np.array_equal(m, IdiotypicNetwork(config, seed=5).idiotypic_matrix)
    a.reset()
    np.testing.assert_array_equal(a.idiotypic_matrix, m)
    with pytest.raises(ValueError, match="IdiotypicConfig.idiotypic_init"):
        IdiotypicConfig(idiotypic_init="ones")


def test_greedy_table_is_argmax_of_learned_stimulation_with_seeded_ties():
    net = IdiotypicNetwork(IdiotypicConfig(learning_rate=1.0), seed=0)
    antigen = DEFAULT_CODE.encode(0, 0, "bipolar")
    net.reinforce(antigen, FORWARD, 0.4)
    assert all(net.greedy(antigen) == FORWARD for _ in range(10))
    unknown = DEFAULT_CODE.encode(2, 2, "bipolar")
    picks = {net.greedy(unknown) for _ in range(200)}
    assert picks == {0, 1, 2, 3}


# --- the heuristics' switches -----------------------------------------------------------


def _cell(**overrides):
    env = aimem_marl.parallel_env()
    controller = JointTeamController(env, config=with_overrides(ImmuneConfig(), overrides))
    return controller.cells[0]


ANTIGEN = DEFAULT_CODE.encode(1, 0, "bipolar")


def test_failure_reinforcement_minus_one_or_proportional_to_the_loss():
    for mode, expected in (("minus_one", -0.5), ("proportional", -0.25)):
        cell = _cell(failure_reinforcement=mode, prime_from_memory=False)
        cell.respond(ANTIGEN, 2.0, 0.0)
        behaviour = cell.decision.behaviour
        # D rose by half a forward step (0.05 m): a loss of 0.5 forward steps.
        cell.learn(2.05, 0.0)
        assert cell.network.stimulation(ANTIGEN)[behaviour] == pytest.approx(expected)


def test_fulfilment_needs_d_not_to_rise_only_when_switched_on():
    # A step that brings the bearing term down by more than D rose (J fell, D rose 2 mm).
    for needs, fulfilled in ((True, False), (False, True)):
        cell = _cell(fulfil_needs_distance=needs, prime_from_memory=False)
        cell.respond(ANTIGEN, 2.0, 0.5)
        behaviour = cell.decision.behaviour
        cell.learn(2.002, 0.0)
        assert bool(cell.network.stimulation(ANTIGEN)[behaviour] > 0) is fulfilled


def test_memory_decisions_train_the_network_only_when_switched_on():
    for learn, trained in ((True, True), (False, False)):
        cell = _cell(learn_from_memory=learn, prime_from_memory=False)
        cell.memory.memorize(ANTIGEN, FORWARD)
        assert cell.respond(ANTIGEN, 2.0, 0.0).source == "memory"
        cell.learn(1.9, 0.0)
        assert bool(cell.network.stimulation(ANTIGEN)[FORWARD] != 0) is trained


def test_memorise_only_the_best_or_any_fulfilling_behaviour():
    for only_best, stored in ((True, 0), (False, 1)):
        cell = _cell(memorize_only_best=only_best, prime_from_memory=False)
        cell.network.reinforce(ANTIGEN, TURN_LEFT, 1.0)  # turn left is the network's best
        cell.respond(ANTIGEN, 2.0, 0.0)
        cell.decision.behaviour = FORWARD  # ... but forward ran and fulfilled
        cell.learn(1.95, 0.0)
        assert len(cell.memory) == stored


def test_a_failed_recall_is_unsuitable_again_only_when_switched_on():
    for unsuitable, second in ((True, "network"), (False, "memory")):
        cell = _cell(failed_recall_unsuitable=unsuitable, prime_from_memory=False)
        cell.memory.memorize(ANTIGEN, FORWARD)
        assert cell.respond(ANTIGEN, 2.0, 0.0).source == "memory"
        cell.learn(2.05, 0.0)  # D rose: the recall failed
        assert cell.respond(ANTIGEN, 2.05, 0.0).source == second


def test_update_order_selects_before_or_after_integrating_the_new_antigen():
    """Before selection, a learned antigen's stimulation wins at once; after it, the first
    choice is made on the level stimuli (a seeded tie-break), and the network integrates
    the same step either way, in network decisions only."""
    first = {}
    for order in ("before_selection", "after_selection"):
        picks = []
        for seed in range(12):
            env = aimem_marl.parallel_env()
            config = with_overrides(
                ImmuneConfig(), {"update_order": order, "prime_from_memory": False}
            )
            cell = JointTeamController(env, config=config, seed=seed).cells[0]
            cell.network.reinforce(ANTIGEN, TURN_LEFT, 1.0)
            picks.append(cell.respond(ANTIGEN, 2.0, 0.0).behaviour)
            first[order, seed] = cell.network.stimulus.copy()
        if order == "before_selection":
            assert set(picks) == {TURN_LEFT}
        else:
            assert set(picks) != {TURN_LEFT}
    assert all(
        np.array_equal(first["before_selection", k], first["after_selection", k]) for k in range(12)
    )
    for order, integrated in (("before_selection", True), ("after_selection", False)):
        cell = _cell(update_order=order, prime_from_memory=False)
        cell.network.reinforce(ANTIGEN, TURN_LEFT, 1.0)
        cell.memory.memorize(ANTIGEN, FORWARD)
        level = cell.network.stimulus.copy()
        assert cell.respond(ANTIGEN, 2.0, 0.0).source == "memory"
        assert (not np.array_equal(cell.network.stimulus, level)) is integrated


def test_memorize_threshold_default_is_zero_as_documented():
    assert ImmuneConfig().memorize_threshold == 0.0
    assert "Default 0.0" in ImmuneConfig.__doc__


def test_immune_config_rejects_unknown_modes_naming_the_field():
    with pytest.raises(ValueError, match="ImmuneConfig.primary"):
        ImmuneConfig(primary="lookup")
    with pytest.raises(ValueError, match="ImmuneConfig.failure_reinforcement"):
        ImmuneConfig(failure_reinforcement="zero")
    with pytest.raises(ValueError, match="ImmuneConfig.learn_from_memory"):
        ImmuneConfig(learn_from_memory="yes")
    with pytest.raises(ValueError, match="ImmuneConfig.update_order"):
        ImmuneConfig(update_order="paper")
    with pytest.raises(ValueError, match="ImmuneConfig.failed_recall_unsuitable"):
        ImmuneConfig(failed_recall_unsuitable=1)
    # Numbers must be numbers: --immune's JSON values could be a bool or a list.
    for overrides, field in (
        ({"coupling": True}, "ImmuneConfig.coupling"),
        ({"bearing_weight": [1]}, "ImmuneConfig.bearing_weight"),
        ({"memory.theta": True}, "MemoryConfig.theta"),
        ({"memory.alpha": [2]}, "MemoryConfig.alpha"),
    ):
        with pytest.raises(ValueError, match=field):
            with_overrides(ImmuneConfig(), overrides)
    env = aimem_marl.parallel_env()
    with pytest.raises(ValueError, match="ImmuneConfig.memory.n_inputs: expected 8"):
        JointTeamController(env, config=with_overrides(ImmuneConfig(), {"memory.n_inputs": 3}))


# --- --immune ------------------------------------------------------------------------------


def test_parse_overrides_reads_json_values_and_names_the_flag():
    assert parse_overrides(["network.k4=2", "use_memory=false", "primary=table"], "--immune") == {
        "network.k4": 2,
        "use_memory": False,
        "primary": "table",
    }
    with pytest.raises(ValueError, match="--immune 'k4': expected FIELD=VALUE"):
        parse_overrides(["k4"], "--immune")
    with pytest.raises(ValueError, match="given twice"):
        parse_overrides(["a=1", "a=2"], "--env")
    with pytest.raises(ValueError, match="--immune: .*unknown field 'network.k9'"):
        immune_config(["network.k9=1"])
    with pytest.raises(ValueError, match="IdiotypicConfig.dt"):
        immune_config(["network.dt=-1"])


def test_evaluate_records_immune_overrides_in_config_json(tmp_path):
    from experiments.cli import main

    out = tmp_path / "eval"
    code = main(
        [
            "evaluate",
            "--controller",
            "joint-table",
            "--episodes",
            "1",
            "--immune",
            "network.k4=2",
            "--immune",
            "memory.theta=0.5",
            "--env",
            "max_cycles=40",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    config = json.loads((out / "config.json").read_text())
    assert config["immune_overrides"] == {"network.k4": 2, "memory.theta": 0.5}
    assert config["immune"]["network"]["k4"] == 2 and config["immune"]["memory"]["theta"] == 0.5


def test_demo_records_immune_overrides_and_rejects_them_for_a_reference(tmp_path, capsys):
    from experiments.cli import main

    out = tmp_path / "demo"
    args = ["demo", "--max-cycles", "20", "--out", str(out), "--immune", "network.k5=0.2"]
    assert main([*args, "--controller", "joint"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["controller"] == "joint-immune"
    assert config["immune"]["network"]["k5"] == 0.2
    assert main([*args, "--controller", "oracle"]) == 2
    assert "--immune" in capsys.readouterr().err


def test_registry_offers_the_table_and_the_lossy_channel():
    env = aimem_marl.parallel_env()
    table = make_controller("joint-table", env, seed=0)
    assert table.config.primary == "table"
    assert make_controller("joint-immune", env, seed=0).config.primary == "network"
    # joint-immune keeps the immune config's primary (a study's table rows rely on it).
    table_config = ImmuneConfig(primary="table")
    assert make_controller("joint-immune", env, immune=table_config).config.primary == "table"
    lossy = make_controller("per-robot-lossy", env, seed=0, channel_p=0.25)
    assert lossy.memory_mode == "lossy" and lossy.cells[0].memory.p == 0.25
    assert REGISTRY["per-robot-lossy"].learns_online


# --- decentralised per-robot controllers ---------------------------------------------------


def test_an_option_a_controller_name_fixes_cannot_be_overridden():
    env = aimem_marl.parallel_env(start="N")
    for name, option, value in (
        ("per-robot-common", "seeding", "independent"),
        ("per-robot-shared", "memory", "private"),
        ("per-robot-lossy", "memory", "shared"),
        ("joint-table", "primary", "network"),
    ):
        with pytest.raises(ValueError, match=f"controller {name}: its name fixes {option}="):
            make_controller(name, env, seed=0, **{option: value})
    # The same value, or an option the name does not fix, is taken.
    make_controller("per-robot-common", env, seed=0, seeding="common")
    make_controller("per-robot-shared", env, seed=0, seeding="common")


def test_per_robot_controller_runs_with_empty_infos():
    env = aimem_marl.parallel_env(start="N", max_cycles=60)
    controller = PerRobotController(env, seed=0, memory="shared", seeding="common")
    controller.reset()

    def blind(observations, infos):
        return controller(observations, {agent: {} for agent in infos})

    result, _ = run_episode(
        env, blind, seed=0, on_step=lambda a, r, i: controller.observe(a, r, {k: {} for k in i})
    )
    assert result.steps > 0
    assert controller.counts()["network"] > 0 and controller.memory_size() > 0


def test_a_robots_decision_ignores_its_partners_observation():
    env = aimem_marl.parallel_env(start="E")
    observations, infos = env.reset(seed=3)
    decisions = []
    for shift in (0.0, 0.7, -1.3):
        controller = PerRobotController(env, seed=3, memory="private")
        controller.reset()
        changed = {k: v.copy() for k, v in observations.items()}
        changed["robot_1"] = changed["robot_1"] + np.float32(shift)
        run = []
        for _ in range(6):  # several decisions, with learning in between
            run.append(controller(changed, {})["robot_0"])
        decisions.append(run)
    assert decisions[0] == decisions[1] == decisions[2]


def test_lossy_channel_delivers_each_write_with_probability_p():
    config = MemoryConfig()
    antigens = [DEFAULT_CODE.encode(t, q, "bipolar") for t in range(4) for q in range(4)]
    for p in (0.0, 1.0, 0.5):
        own, partner = HeteroAssociativeMemory(config), HeteroAssociativeMemory(config)
        channel = LossyChannel(own, [partner], p, np.random.default_rng(0))
        for antigen in antigens:
            channel.memorize(antigen, FORWARD)
        # One draw of the channel's stream per write: delivered where it falls below p.
        delivered = int((np.random.default_rng(0).random(16) < p).sum())
        assert len(own) == 16 and len(partner) == delivered
        assert channel.sent == 16 and channel.delivered == len(partner)
    with pytest.raises(ValueError, match="channel_p"):
        LossyChannel(own, [partner], 1.5, np.random.default_rng(0))


# --- the study -----------------------------------------------------------------------------


def test_heldout_starts_are_fixed_valid_and_unlike_the_cardinal_ones():
    poses = ablations.heldout_poses()
    assert poses == ablations.heldout_poses() and len(poses) == ablations.N_HELDOUT
    config = aimem_marl.RodBearingConfig()
    for x, y, _ in poses:
        assert np.hypot(x, y) >= config.start_distance
        assert max(abs(x), abs(y)) < config.arena_size / 2


def test_a_study_row_summarises_its_pairs_and_compares_with_the_default():
    tasks = ablations.tasks_for(
        "ablations", ablations.ABLATIONS[:2], ["cardinal", "heldout"], 2, 0, 2
    )
    study = ablations.run_study(tasks)["ablations"]
    default = study["default"]["cardinal"]
    assert default["n_pairs"] == 2 and default["same_primary_as_default"] == 2
    assert study["table (no network)"]["heldout"]["n_pairs"] == 2
    assert study["table (no network)"]["cardinal"]["same_primary_as_default"] == 0
    # One of the two seeded secondary runs of the cardinal task never lets D rise (fig7.rises).
    monotone = default["secondary_monotone"]
    assert (monotone["successes"], monotone["n"], monotone["rate"]) == (1, 2, 0.5)


def test_study_rows_do_not_depend_on_the_number_of_workers():
    tasks = ablations.tasks_for("ablations", ablations.ABLATIONS[:2], ["cardinal"], 1, 3, 1)
    assert ablations.run_study(tasks, workers=2) == ablations.run_study(tasks, workers=1)


def test_a_lossy_channel_at_p_0_is_private_memory_and_at_p_1_shared_memory():
    def outcomes(name, **options):
        env = aimem_marl.parallel_env(start="E")
        controller = make_controller(name, env, seed=1, **options)
        out = []
        for _ in range(2):
            controller.reset()
            result, _ = run_episode(env, controller, seed=1, on_step=controller.observe)
            out.append(tuple(result.distances))
        assert controller.memory_size() > 0  # rules were written, so the channel mattered
        return out

    assert outcomes("per-robot-lossy", channel_p=0.0) == outcomes("per-robot-private")
    assert outcomes("per-robot-lossy", channel_p=1.0) == outcomes("per-robot-shared")


def test_an_ablation_row_that_sets_env_fields_runs_in_that_world():
    """Setting.env goes over the scenario's env: a 5-step limit ends every episode at 5."""
    short = ablations.Setting("5 steps", "episodes of 5 control steps", env={"max_cycles": 5})
    task = ablations.Task("t", short, ablations.SCENARIOS["obstacles"], 2, 0, 2)
    row, _ = ablations.run_task(task)
    assert row["primary_steps"]["mean"] == 5 and row["secondary_steps"]["mean"] == 5
    assert row["primary_success"]["successes"] == 0


def test_a_random_idiotypic_matrix_both_stimulates_and_suppresses():
    from controllers.idiotypic import IdiotypicConfig, IdiotypicNetwork

    config = IdiotypicConfig(mode="full", idiotypic_init="random")
    m = IdiotypicNetwork(config, seed=0).idiotypic_matrix
    assert (m < 0).any() and (m > 0).any()


def _joint_cell(**overrides):
    from controllers.teams import ImmuneConfig, JointTeamController, with_overrides

    config = with_overrides(ImmuneConfig(), overrides)
    return JointTeamController(aimem_marl.parallel_env(), config=config).cells[0]


def test_proportional_failure_takes_the_rise_of_d_where_the_bearing_made_j_fall():
    from aimem_marl.encoding import DEFAULT_CODE

    antigen = DEFAULT_CODE.encode(1, 0, "bipolar")
    cell = _joint_cell(failure_reinforcement="proportional", prime_from_memory=False)
    cell.respond(antigen, 2.0, 0.5)
    behaviour = cell.decision.behaviour
    cell.learn(2.02, 0.0)  # J fell by the bearing; D rose 0.2 forward steps: not fulfilled
    assert cell.network.stimulation(antigen)[behaviour] == pytest.approx(0.5 * -0.2)


def test_a_step_that_changes_nothing_does_not_fulfil_the_objective_at_threshold_zero():
    from aimem_marl.encoding import DEFAULT_CODE

    antigen = DEFAULT_CODE.encode(1, 0, "bipolar")
    cell = _joint_cell(fulfil_threshold=0.0, prime_from_memory=False)
    cell.respond(antigen, 2.0, 0.0)
    behaviour = cell.decision.behaviour
    cell.learn(2.0, 0.0)
    assert cell.network.stimulation(antigen)[behaviour] < 0 and len(cell.memory) == 0
