"""The evaluation harness: one loop and one seeded list of start states for every controller."""

import copy
import json

import numpy as np
import pytest

from aimem_marl.config import RodBearingConfig
from aimem_marl.rod_bearing import RodBearingEnv
from controllers.reference import OracleController, RandomPolicy
from experiments import cli
from experiments.evaluate import (
    episode_seeds,
    evaluate,
    make_controller,
    parse_env_overrides,
    read_episodes_csv,
    summarise,
)

DEFAULT = RodBearingConfig()


def test_harness_scores_the_oracle_at_full_success_and_path_efficiency_one():
    seeds = episode_seeds(0, 8)
    rows, traces = evaluate(OracleController(RodBearingEnv(config=DEFAULT)), DEFAULT, seeds)
    summary = summarise(rows)
    assert summary["success_rate"] == 1.0
    assert summary["path_efficiency"] == pytest.approx(1.0)
    assert all(r["path_efficiency"] == pytest.approx(1.0) for r in rows)
    assert summary["rod_drops"] == 0 and summary["hazard_entries"] == 0
    assert {r["start"] for r in rows} <= {"N", "E", "S", "W"}
    assert len(traces) == 8 and all(t[-1] <= DEFAULT.target_radius for t in traces)


def test_the_oracle_is_as_fast_as_the_four_behaviours_allow_on_the_cardinal_starts():
    # 5 turns of 20 deg (a 90 deg turn cannot be made exactly; one correction) + 19 drives.
    rows, _ = evaluate(
        OracleController(RodBearingEnv(config=DEFAULT)), DEFAULT, episode_seeds(1, 8)
    )
    assert {r["steps"] for r in rows} == {24}


def test_continuous_oracle_succeeds_faster_than_the_discrete_one_without_straining_the_rod():
    config = RodBearingConfig(action_type="continuous", start="random")
    rows, _ = evaluate(OracleController(RodBearingEnv(config=config)), config, episode_seeds(2, 6))
    assert all(r["success"] and not r["rod_dropped"] for r in rows)
    assert all(r["path_efficiency"] == pytest.approx(1.0) for r in rows)
    cardinal = RodBearingConfig(action_type="continuous")
    rows, _ = evaluate(
        OracleController(RodBearingEnv(config=cardinal)), cardinal, episode_seeds(2, 4)
    )
    assert max(r["steps"] for r in rows) < 24


def test_every_controller_sees_the_same_start_states_in_the_same_order():
    seeds = episode_seeds(5, 10)
    env = RodBearingEnv(config=DEFAULT)
    oracle_rows, _ = evaluate(OracleController(env), DEFAULT, seeds)
    random_rows, _ = evaluate(RandomPolicy(env, seed=5), DEFAULT, seeds)
    assert [r["start"] for r in oracle_rows] == [r["start"] for r in random_rows]
    assert [r["episode_seed"] for r in random_rows] == seeds
    # The random team drops the rod within a few steps and never arrives.
    summary = summarise(random_rows)
    assert summary["success_rate"] == 0.0 and summary["path_efficiency"] == 0.0
    assert summary["rod_drops"] >= 8


def test_episode_seeds_depend_only_on_the_seed_and_a_longer_list_extends_a_shorter_one(
    in_new_process,
):
    # The same in a new process, whatever its hash seed.
    code = "from experiments.evaluate import episode_seeds; print(episode_seeds(3, 5))"
    assert in_new_process(code) == repr(episode_seeds(3, 5))
    assert episode_seeds(3, 8)[:5] == episode_seeds(3, 5)
    assert episode_seeds(3, 5) != episode_seeds(4, 5)
    with pytest.raises(ValueError, match="episodes"):
        episode_seeds(0, 0)


def test_learners_need_a_checkpoint():
    with pytest.raises(ValueError, match="--checkpoint"):
        make_controller("mappo", RodBearingEnv(config=DEFAULT), seed=0)


def test_immune_controllers_carry_their_memory_from_the_primary_episode():
    env = RodBearingEnv(config=DEFAULT)
    seeds = episode_seeds(0, 3)
    for name in ("joint-immune", "per-robot-shared"):
        controller = make_controller(name, env, seed=0)
        rows, _ = evaluate(controller, DEFAULT, seeds)
        assert [r["phase"] for r in rows] == ["primary", "secondary", "secondary"]
        assert summarise(rows)["primary_steps"] == rows[0]["steps"] > 0


def test_env_overrides_parse_json_values_and_keep_strings():
    assert parse_env_overrides(["max_cycles=50", "start=N", "target=[0.5, 0]"]) == {
        "max_cycles": 50,
        "start": "N",
        "target": [0.5, 0],
    }
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        parse_env_overrides(["max_cycles"])


def test_cli_writes_a_run_folder_that_reads_back(tmp_path):
    out = tmp_path / "oracle"
    code = cli.main(
        ["evaluate", "--controller", "oracle", "--episodes", "4", "--seed", "1", "--out", str(out)]
    )
    assert code == 0
    for name in ("config.json", "episodes.csv", "summary.json", "distances.png", "REPORT.md"):
        assert (out / name).is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success_rate"] == 1.0 and summary["controller"] == "oracle"
    rows = read_episodes_csv(out / "episodes.csv")
    assert len(rows) == 4 and all(r["success"] is True for r in rows)
    assert np.mean([r["path_efficiency"] for r in rows]) == pytest.approx(1.0)
    config = json.loads((out / "config.json").read_text())
    assert config["kind"] == "evaluation" and config["episode_seeds"] == episode_seeds(1, 4)


def test_cli_seed_seeds_the_controller_as_well_as_the_start_states(tmp_path):
    """``aimem evaluate --seed S`` plays the controller built with seed S on
    ``episode_seeds(S, K)``: the same rows as that controller in process, other rows than the
    same episodes played by a controller of another seed."""
    out = tmp_path / "joint"
    argv = ["evaluate", "--controller", "joint-immune", "--episodes", "3", "--seed", "3"]
    assert cli.main([*argv, "--out", str(out)]) == 0
    rows = read_episodes_csv(out / "episodes.csv")
    env = RodBearingEnv(config=DEFAULT)
    seeds = episode_seeds(3, 3)

    def played(seed):
        episodes, _ = evaluate(make_controller("joint-immune", env, seed=seed), DEFAULT, seeds)
        return [(r["steps"], r["distance_increases"]) for r in episodes]

    assert [(r["steps"], r["distance_increases"]) for r in rows] == played(3)
    assert played(0) != played(3)


def test_compare_reports_iqm_with_intervals_per_controller_and_learning_curves(tmp_path):
    from experiments.compare import compare

    runs = []
    for name, seeds in (("oracle", (0, 1, 2)), ("random", (0, 1))):
        for seed in seeds:
            out = tmp_path / f"{name}_{seed}"
            cli.main(
                f"evaluate --controller {name} --episodes 12 --seed {seed} --out {out}".split()
            )
            runs.append(out)
    train_dir = tmp_path / "ippo_train"
    cli.main(
        f"train --algo ippo --total-steps 128 --num-envs 2 --num-steps 32 --update-epochs 1 "
        f"--out {train_dir} --eval-episodes 0 --no-progress".split()
    )
    evaluated = tmp_path / "ippo_eval"
    cli.main(
        f"evaluate --controller ippo --checkpoint {train_dir} --episodes 4 --label ippo-tiny "
        f"--out {evaluated}".split()
    )
    runs += [train_dir, evaluated]
    rows, costs = compare(runs, tmp_path / "cmp", reps=2000)
    table = {row["controller"]: row for row in rows}
    oracle, rand, ippo = table["oracle"], table["random"], table["ippo-tiny"]
    assert (oracle["success"].point, oracle["success"].low, oracle["success"].high) == (1, 1, 1)
    assert oracle["path_efficiency"].point == pytest.approx(1.0)
    assert oracle["steps_to_target"].point == pytest.approx(24.0)
    assert oracle["seeds"] == [0, 1, 2] and oracle["success"].runs == 3
    assert rand["success"].point == 0.0 and rand["steps_to_target"] is None
    assert ippo["kind"] == "ippo" and ippo["sample_cost"] == 128  # the checkpoint's budget
    report = (tmp_path / "cmp" / "REPORT.md").read_text()
    assert "| oracle | 3 | 36 | 1.00 [1.00, 1.00]" in report
    # The trained policy gets a sample cost from its held-out checkpoints: 128 frames never
    # reach 90%, so its cost is censored at the budget.
    (cost,) = costs
    assert cost["controller"] == "ippo" and cost["source"] == "trained"
    assert cost["reached"] == 0 and cost["sample_cost"].point == 128
    assert (train_dir / "heldout.csv").is_file()
    assert "Sample cost: learning steps to 90% success" in report
    # Its last section says what it does not show, from these runs: 6 evaluations, one world.
    limits = report.split("\n## ")[-1]
    assert limits.startswith("What this does not show\n")
    assert "All 6 evaluations ran in one world" in limits
    assert "trained policies: 128 frames a seed" in limits and "1 to 3 seeds a row" in limits
    for name in (
        "comparison.json",
        "comparison.csv",
        "sample_cost.csv",
        "intervals.png",
        "learning_curves.png",
    ):
        assert (tmp_path / "cmp" / name).is_file()


def test_an_evaluation_of_a_policy_retrained_at_the_same_path_is_another_run(tmp_path, capsys):
    # The evaluation's config holds its checkpoint's digest: the same command over a
    # retrained checkpoint is refused without --overwrite, and the old evaluation is kept.
    import hashlib

    train_dir, evaluated = tmp_path / "train", tmp_path / "eval"
    trained = "train --algo ippo --total-steps 64 --num-envs 2 --num-steps 32 --update-epochs 1"
    trained += f" --eval-episodes 0 --no-progress --out {train_dir} --overwrite --seed "
    evaluation = f"evaluate --controller ippo --checkpoint {train_dir} --episodes 2"
    evaluation += f" --out {evaluated}"
    assert cli.main((trained + "0").split()) == 0
    assert cli.main(evaluation.split()) == 0
    final = train_dir / "checkpoints" / "final.pt"
    config = json.loads((evaluated / "config.json").read_text())
    assert config["checkpoint_sha256"] == hashlib.sha256(final.read_bytes()).hexdigest()
    assert cli.main(evaluation.split()) == 0  # the same run again: replaced whole
    before = {p: p.read_bytes() for p in evaluated.rglob("*") if p.is_file()}
    assert cli.main((trained + "1").split()) == 0
    capsys.readouterr()
    assert cli.main(evaluation.split()) == 2
    err = capsys.readouterr().err
    assert f"--out {evaluated}" in err and "pass --overwrite" in err, err
    assert {p: p.read_bytes() for p in evaluated.rglob("*") if p.is_file()} == before


def test_compare_s_workers_evaluate_the_checkpoints_to_the_same_caches_and_report(
    tmp_path, monkeypatch
):
    from experiments import compare

    # Which runs the pool evaluated (workers > 1 only), and at how many workers.
    pooled: list[tuple[int, int]] = []
    evaluate_checkpoints = compare.evaluate_checkpoints

    def recording(trainings, episodes, workers, progress=False):
        pooled.append((len(trainings), workers))
        evaluate_checkpoints(trainings, episodes, workers, progress)
        assert all((t.path / "heldout.csv").is_file() for t in trainings)  # by the pool

    monkeypatch.setattr(compare, "evaluate_checkpoints", recording)
    runs = []
    for seed in (0, 1):
        run = tmp_path / f"ippo_s{seed}"
        argv = f"train --algo ippo --total-steps 128 --num-envs 2 --num-steps 16 --seed {seed}"
        argv += f" --checkpoint-every 2 --eval-episodes 0 --no-progress --out {run}"
        assert cli.main(argv.split()) == 0
        runs.append(run)
    written = {}
    for workers in (1, 2):
        for run in runs:
            (run / "heldout.csv").unlink(missing_ok=True)
        out = tmp_path / f"cmp{workers}"
        argv = ["compare", *map(str, runs), "--out", str(out), "--reps", "500"]
        assert cli.main([*argv, "--heldout-episodes", "3", "--workers", str(workers)]) == 0
        caches = [(run / "heldout.csv").read_text() for run in runs]
        assert all(len(cache.splitlines()) == 1 + 2 + 1 for cache in caches)  # 2 + final
        written[workers] = (caches, (out / "comparison.json").read_text())
    assert written[1] == written[2]
    assert pooled == [(2, 2)]  # both runs in the pool at 2 workers; none at 1


def test_compare_refuses_a_folder_that_is_not_a_run(tmp_path):
    from experiments.compare import load_runs

    with pytest.raises(FileNotFoundError, match="config.json"):
        load_runs([tmp_path])


def test_frozen_episodes_start_from_what_the_learning_left_and_carry_nothing(tmp_path):
    """``--frozen N``: N more episodes from the held-out starts of the same seed, each from a
    copy of the learned state that learns nothing (Q-learning: greedy, its table fixed),
    the learning episodes untouched."""
    from experiments.evaluate import evaluate_frozen, frozen_copy
    from experiments.learning import heldout_seeds

    argv = ["evaluate", "--controller", "q-learning", "--episodes", "12", "--seed", "2"]
    assert cli.main([*argv, "--out", str(tmp_path / "plain")]) == 0
    assert cli.main([*argv, "--frozen", "4", "--out", str(tmp_path / "frozen")]) == 0
    plain, frozen = tmp_path / "plain", tmp_path / "frozen"
    # The learning episodes are the same with or without the frozen ones after them.
    assert (plain / "episodes.csv").read_bytes() == (frozen / "episodes.csv").read_bytes()
    assert not (plain / "frozen.csv").exists()
    rows = read_episodes_csv(frozen / "frozen.csv", expected=4, phase="frozen")
    assert [r["episode_seed"] for r in rows] == heldout_seeds(2, 4)
    assert all(r["phase"] == "frozen" for r in rows)
    summary = json.loads((frozen / "summary.json").read_text())
    assert summary["frozen"]["success_rate"] == np.mean([r["success"] for r in rows])
    config = json.loads((frozen / "config.json").read_text())
    assert config["frozen"] == 4 and config["frozen_seeds"] == heldout_seeds(2, 4)
    report = (frozen / "REPORT.md").read_text()
    assert "Frozen (`frozen.csv`): 4 episodes" in report and "{" not in report
    assert f"| success_rate | {summary['frozen']['success_rate']:.3f} |" in report
    # The same starts, learning on: each from its own copy of the learned state.
    heldout = read_episodes_csv(
        frozen / "heldout_learning.csv", expected=4, phase="heldout_learning"
    )
    assert [r["episode_seed"] for r in heldout] == heldout_seeds(2, 4)
    learning_rate = np.mean([r["success"] for r in heldout])
    assert summary["heldout_learning"]["success_rate"] == learning_rate
    assert "Held-out, learning on (`heldout_learning.csv`): the same 4 starts" in report
    assert f"| success_rate | {learning_rate:.3f} |" in report
    # In process: a frozen episode plays the same alone as after the others (nothing is
    # carried), and the learner itself is left as it was.
    env = RodBearingEnv(config=DEFAULT)
    controller = make_controller("q-learning", env, seed=2)
    evaluate(controller, DEFAULT, episode_seeds(2, 12))
    table = {key: q.copy() for key, q in controller.table.items()}
    seeds = heldout_seeds(2, 4)
    together = evaluate_frozen(controller, DEFAULT, seeds)
    alone = evaluate_frozen(controller, DEFAULT, seeds[3:])
    assert {k: v for k, v in together[3].items() if k != "episode"} == {
        k: v for k, v in alone[0].items() if k != "episode"
    }
    assert [(r["steps"], r["success"]) for r in together] == [
        (r["steps"], r["success"]) for r in rows
    ]
    from experiments.evaluate import evaluate_learning_copies

    learning = evaluate_learning_copies(controller, DEFAULT, seeds)
    assert [(r["steps"], r["success"]) for r in learning] == [
        (r["steps"], r["success"]) for r in heldout
    ]
    alone = evaluate_learning_copies(controller, DEFAULT, seeds[3:])
    assert {k: v for k, v in learning[3].items() if k != "episode"} == {
        k: v for k, v in alone[0].items() if k != "episode"
    }
    assert controller.table.keys() == table.keys()
    assert all(np.array_equal(controller.table[k], table[k]) for k in table)
    assert frozen_copy(controller).config.epsilon == 0.0 and controller.config.epsilon == 0.05
    # A frozen Q-learner is a greedy policy: its table does not change within an episode.
    from controllers import observer
    from experiments.common import run_episode

    player = frozen_copy(controller)
    fixed = {key: q.copy() for key, q in player.table.items()}
    run_episode(RodBearingEnv(config=DEFAULT), player, seed=seeds[0], on_step=observer(player))
    assert all(np.array_equal(player.table[k], fixed[k]) for k in fixed)


@pytest.mark.parametrize("name", ["random", "oracle"])
def test_frozen_is_refused_for_a_controller_that_does_not_learn_online(capsys, tmp_path, name):
    out = tmp_path / "run"
    code = cli.main(["evaluate", "--controller", name, "--frozen", "2", "--out", str(out)])
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--frozen: controller" in err[0] and "online learners:" in err[0]


def test_compare_reports_frozen_success_where_every_seed_has_it(tmp_path):
    from experiments.compare import compare

    runs = []
    for seed in (0, 1):
        out = tmp_path / f"q_{seed}"
        argv = f"evaluate --controller q-learning --episodes 20 --seed {seed} --frozen 3"
        assert cli.main([*argv.split(), "--out", str(out)]) == 0
        runs.append(out)
    _, costs = compare(runs, tmp_path / "cmp", reps=500)
    (cost,) = costs
    expected = np.mean(
        [
            np.mean([r["success"] for r in read_episodes_csv(run / "frozen.csv", phase="frozen")])
            for run in runs
        ]
    )
    assert cost["frozen_success"].point == pytest.approx(expected)
    report = (tmp_path / "cmp" / "REPORT.md").read_text()
    assert "frozen success, held-out starts, mean [CI]" in report
    assert f"| {cost['frozen_success'].format(2)} |" in report
    # How the frozen episodes ended, each counted once, over both seeds.
    rows = [r for run in runs for r in read_episodes_csv(run / "frozen.csv", phase="frozen")]
    ended = cost["frozen_outcomes"]
    assert ended["episodes"] == 6 and ended["success"] == sum(r["success"] for r in rows)
    assert ended["rod_dropped"] == sum(r["rod_dropped"] and not r["success"] for r in rows)
    assert ended["success"] + ended["rod_dropped"] + ended["hazard"] + ended["timeout"] == 6
    assert (
        f"| q-learning | 2 | 6 | {ended['success']} | {ended['timeout']} | "
        f"{ended['rod_dropped']} | {ended['hazard']} |"
    ) in report
    # The held-out starts learning on, beside the frozen success and the last success.
    learning_on = np.mean(
        [
            np.mean(
                [
                    r["success"]
                    for r in read_episodes_csv(
                        run / "heldout_learning.csv", phase="heldout_learning"
                    )
                ]
            )
            for run in runs
        ]
    )
    assert cost["heldout_learning_success"].point == pytest.approx(learning_on)
    assert (
        f"| q-learning | 2 | {cost['final_success'].format(2)} | "
        f"{cost['heldout_learning_success'].format(2)} | {cost['frozen_success'].format(2)} |"
    ) in report
    saved = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    (written,) = [r for r in saved["sample_cost"] if r["controller"] == "q-learning"]
    assert written["heldout_learning_success"]["mean"] == pytest.approx(learning_on)
    # The episodes that never left their start, by phase, over both seeds' files.
    from experiments.evaluate import is_still

    files = {"own": "episodes.csv", "heldout_learning": "heldout_learning.csv"}
    files["frozen"] = "frozen.csv"
    still = {}
    for phase, name in files.items():
        kept = None if phase == "own" else phase
        rows = [r for run in runs for r in read_episodes_csv(run / name, phase=kept)]
        still[phase] = [sum(map(is_still, rows)), sum(not r["success"] for r in rows), len(rows)]
    assert cost["still_episodes"] == written["still_episodes"] == still
    assert [n for _, _, n in still.values()] == [40, 6, 6]
    cells = " | ".join(f"{k} of {f} failed ({n})" for k, f, n in still.values())
    assert f"| q-learning | 2 | {cells} |" in report
    # A heldout_learning.csv whose rows are another file's is refused by name.
    (runs[0] / "heldout_learning.csv").write_bytes((runs[0] / "frozen.csv").read_bytes())
    with pytest.raises(ValueError, match=r"heldout_learning.csv: line 2, column phase: 'frozen'"):
        compare(runs, tmp_path / "mixed", reps=500)
    assert not (tmp_path / "mixed").exists()
    (runs[0] / "heldout_learning.csv").unlink()
    # A run folder written before heldout_learning.csv existed: the column is n/a.
    _, costs = compare(runs, tmp_path / "older", reps=500)
    assert costs[0]["heldout_learning_success"] is None
    older = (tmp_path / "older" / "REPORT.md").read_text()
    assert f"| q-learning | 2 | {costs[0]['final_success'].format(2)} | n/a |" in older
    assert set(costs[0]["still_episodes"]) == {"own", "frozen"}
    own, frozen = (f"{k} of {f} failed ({n})" for k, f, n in costs[0]["still_episodes"].values())
    assert f"| q-learning | 2 | {own} | n/a | {frozen} |" in older


def test_a_still_episode_runs_out_of_time_with_the_rod_where_it_started():
    from experiments.evaluate import STILL_PATH, is_still, still_counts

    def row(path, success=False, dropped=False, hazard=False):
        return {"success": success, "rod_dropped": dropped, "hazard": hazard, "path_length": path}

    paths = [row(0.0), row(STILL_PATH / 2), row(STILL_PATH), row(3.0)]
    assert [is_still(r) for r in paths] == [True, True, False, False]
    # An episode that ends otherwise is not still, however short its path.
    ended = [row(0.0, success=True), row(0.0, dropped=True), row(0.0, hazard=True)]
    assert not any(map(is_still, ended))
    # [still, failed, episodes]: the successful episode alone is not failed.
    assert still_counts(paths + ended) == [2, 6, 7]


def test_frozen_outcomes_count_each_episode_once_by_how_it_ended():
    from experiments.compare import frozen_outcomes

    def row(success, dropped, hazard):
        return {"success": success, "rod_dropped": dropped, "hazard": hazard}

    rows = [row(True, False, False), row(False, True, True), row(False, False, True)]
    rows += [row(False, False, False)] * 2
    assert frozen_outcomes(rows) == {
        "episodes": 5,
        "success": 1,
        "rod_dropped": 1,
        "hazard": 1,
        "timeout": 2,
    }


@pytest.mark.parametrize("name", ["joint-immune", "per-robot-shared"])
def test_a_frozen_immune_controller_memorises_and_reinforces_nothing(name):
    from experiments.common import run_episode
    from experiments.evaluate import evaluate_frozen, frozen_copy
    from experiments.learning import heldout_seeds

    env = RodBearingEnv(config=DEFAULT)
    controller = make_controller(name, env, seed=1)
    rows, _ = evaluate(controller, DEFAULT, episode_seeds(1, 8))
    learned = rows[-1]["memory_size"]
    pairs = [(a.tobytes(), b) for memory in controller.memories for a, b in memory.pairs]
    frozen = evaluate_frozen(controller, DEFAULT, heldout_seeds(1, 4))
    assert [r["memory_size"] for r in frozen] == [learned] * 4  # nothing memorised
    assert [(a.tobytes(), b) for m in controller.memories for a, b in m.pairs] == pairs
    player = frozen_copy(controller)
    assert all(not cell.learning for cell in player.cells)
    reinforced = []
    for cell in player.cells:
        cell.network.reinforce = lambda *args: reinforced.append(args)
    run_episode(RodBearingEnv(config=DEFAULT), player, seed=0, on_step=player.observe)
    assert reinforced == [] and player.memory_size() == learned
    # With its memory emptied the frozen network decides every step, and its fulfilling
    # behaviours (which a learning one memorises) are written nowhere.
    from controllers.memory import HeteroAssociativeMemory

    player = frozen_copy(controller)
    for memory in player.memories:
        memory.clear()
    written = []
    real = HeteroAssociativeMemory.memorize
    HeteroAssociativeMemory.memorize = lambda self, *args: written.append(args)
    try:
        run_episode(RodBearingEnv(config=DEFAULT), player, seed=0, on_step=player.observe)
        frozen_writes = list(written)
        # The same, learning: the episode does reach the memory's writes.
        learner = copy.deepcopy(controller)
        for memory in learner.memories:
            memory.clear()
        run_episode(RodBearingEnv(config=DEFAULT), learner, seed=0, on_step=learner.observe)
    finally:
        HeteroAssociativeMemory.memorize = real
    assert frozen_writes == [] and player.memory_size() == 0
    assert sum(cell.counts["fulfilled"] for cell in player.cells) > 0
    assert len(written) > 0


def test_each_frozen_episode_is_played_by_its_own_copy():
    """Nothing one frozen episode does reaches the next: each starts from a new copy of what
    the learning left (a player that counts its episodes sees 0 in every one)."""
    from experiments.evaluate import evaluate_frozen

    class Player:
        seen: list[int] = []  # the class's, shared by every copy

        def __init__(self):
            self.played = 0

        def reset(self):
            Player.seen.append(self.played)
            self.played += 1

        def __call__(self, observations, infos):
            return {agent: 2 for agent in observations}

    class Learner:
        def frozen(self):
            return Player()

    rows = evaluate_frozen(Learner(), DEFAULT, episode_seeds(0, 3))
    assert len(rows) == 3 and Player.seen == [0, 0, 0]


def test_each_held_out_learning_episode_is_played_learning_by_its_own_copy():
    """The held-out starts played learning on: each by a new copy of the learner itself (not
    its frozen self), which learns through ``observe``; the learner is left as it was."""
    from experiments.evaluate import evaluate_learning_copies

    class Learner:
        seen: list[int] = []  # the class's, shared by every copy
        updates: list[int] = []

        def __init__(self):
            self.played = 0

        def frozen(self):
            raise AssertionError("learning on: the frozen copy is not the player")

        def reset(self):
            Learner.seen.append(self.played)
            self.played += 1

        def __call__(self, observations, infos):
            return {agent: 2 for agent in observations}

        def observe(self, actions, rewards, infos):
            Learner.updates.append(self.played)

    learner = Learner()
    rows = evaluate_learning_copies(learner, DEFAULT, episode_seeds(0, 3))
    assert len(rows) == 3 and Learner.seen == [0, 0, 0]
    assert all(r["phase"] == "heldout_learning" for r in rows)
    assert len(Learner.updates) == sum(r["steps"] for r in rows)
    assert learner.played == 0


def test_the_training_table_has_a_greedy_column_only_where_a_run_was_evaluated():
    from pathlib import Path

    from experiments.compare import Training, training_lines

    def run(seed, greedy):
        summary = {"env_steps": 100, "wall_time_s": 60.0, "frames_per_s": 5.0}
        summary["final_training"] = {"success_rate": 0.5}
        summary["greedy_evaluation"] = None if greedy is None else {"success_rate": greedy}
        return Training("mappo", "m", seed, [{"env_steps": 100}], Path("r"), summary)

    shown = training_lines([run(1, None), run(0, 0.75)])
    assert shown[2].endswith("| final training success | greedy success |")
    assert shown[4:6] == [
        "| m | 0 | 100 | 1.0 | 5 | 50.0% | 75.0% |",
        "| m | 1 | 100 | 1.0 | 5 | 50.0% | n/a |",
    ]
    unevaluated = training_lines([run(0, None)])
    assert unevaluated[2].endswith("| final training success |")
    assert unevaluated[4] == "| m | 0 | 100 | 1.0 | 5 | 50.0% |"
    assert "--eval-episodes 0" in " ".join(unevaluated)
