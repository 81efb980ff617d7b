"""`aimem evaluate --trace`: every B-cell decision, recorded without changing an episode."""

import csv
import json

import pytest

from aimem_marl.behaviours import BACKWARD, FORWARD, TURN_LEFT, TURN_RIGHT
from experiments import cli
from experiments.decisions import TRACE_FIELDS
from experiments.evaluate import read_episodes_csv


def _trace_rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.mark.parametrize("name, cells", [("joint-immune-nomemory", 1), ("per-robot-shared", 2)])
def test_a_traced_run_plays_the_untraced_episodes_and_records_each_decision(tmp_path, name, cells):
    base = ["evaluate", "--controller", name, "--episodes", "4", "--frozen", "2", "--seed", "3"]
    assert cli.main([*base, "--out", str(tmp_path / "plain")]) == 0
    assert cli.main([*base, "--trace", "--out", str(tmp_path / "traced")]) == 0
    plain, traced = tmp_path / "plain", tmp_path / "traced"
    for name_ in ("episodes.csv", "frozen.csv", "heldout_learning.csv"):
        assert (plain / name_).read_bytes() == (traced / name_).read_bytes(), name_
    assert not (plain / "trace.csv").exists() and (traced / "trace.png").stat().st_size > 0
    rows = _trace_rows(traced / "trace.csv")
    assert tuple(rows[0]) == TRACE_FIELDS
    # One decision per B-cell per step, steps 0, 1, ... of each episode of each file.
    for file, phases in (
        ("episodes.csv", None),
        ("frozen.csv", "frozen"),
        ("heldout_learning.csv", "heldout_learning"),
    ):
        for episode in read_episodes_csv(traced / file, phase=phases):
            for cell in range(cells):
                steps = [
                    int(r["step"])
                    for r in rows
                    if r["phase"] == episode["phase"]
                    and int(r["episode"]) == episode["episode"]
                    and int(r["cell"]) == cell
                ]
                assert steps == list(range(episode["steps"])), (file, episode["episode"], cell)
    assert len(rows) == cells * sum(
        e["steps"]
        for f in ("episodes.csv", "frozen.csv", "heldout_learning.csv")
        for e in read_episodes_csv(traced / f, phase=None if f == "episodes.csv" else f[:-4])
    )
    # A row's most stimulated behaviour is the argmax of its stimulations; the network
    # selects the highest concentration (eq. 8), so a network decision's recorded
    # concentrations are the ones it chose by.
    for r in rows:
        stimulation = [float(r[f"stimulation_{i}"]) for i in range(4)]
        assert int(r["most_stimulated"]) == stimulation.index(max(stimulation))
        assert r["source"] in ("memory", "network")
        if r["source"] == "network":
            concentration = [float(r[f"concentration_{i}"]) for i in range(4)]
            assert concentration[int(r["behaviour"])] == max(concentration)
    assert any(r["source"] == "network" for r in rows)
    summary = json.loads((traced / "summary.json").read_text())
    assert sum(group["decisions"] for group in summary["trace"]) == len(rows)
    assert "## Decisions (`trace.csv`, `--trace`)" in (traced / "REPORT.md").read_text()


def test_trace_is_refused_for_a_controller_without_b_cells(capsys, tmp_path):
    out = tmp_path / "run"
    argv = ["evaluate", "--controller", "q-learning", "--trace", "--out", str(out)]
    assert cli.main(argv) == 2 and not out.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--trace: controller 'q-learning' has no B-cells" in err[0]


def test_the_trace_summary_counts_decisions_by_how_their_episode_ended(tmp_path):
    from types import SimpleNamespace

    import numpy as np

    from controllers.teams import Decision
    from experiments.decisions import DecisionTrace, trace_report

    def episode(index, success, path):
        return {
            "phase": "secondary",
            "episode": index,
            "success": success,
            "rod_dropped": False,
            "hazard": False,
            "path_length": path,
        }

    forward_best = [0.1, 0.0, 0.5, -0.2]
    even = [0.5] * 4
    behind = [0.8, 0.5, 0.3, 0.5]  # forward 0.5 below the highest
    decisions = {  # per episode: (behaviour, its antigen's stimulations, source, concentrations)
        1: [
            (TURN_LEFT, forward_best, "network", behind),  # a pass opens 0.5 behind
            (FORWARD, forward_best, "network", even),  # forward at the pass's 2nd decision
            (TURN_LEFT, [0.5, 0.5, 0.0, 0.0], "network", even),  # tied highest: the most
        ],
        2: [
            (TURN_LEFT, forward_best, "network", even),  # a turn where forward is the highest
            (TURN_LEFT, forward_best, "network", behind),
            (BACKWARD, forward_best, "network", even),  # not the most stimulated, not a turn
            (TURN_LEFT, forward_best, "memory", even),  # the memory's: not counted
            (TURN_LEFT, [0.9, 0.0, 0.5, 0.0], "network", even),  # the pass of 4 has ended
            (TURN_LEFT, forward_best, "network", behind),  # a second pass, of 1
        ],
        3: [
            (BACKWARD, [0.0, 0.0, 0.0, 1.0], "network", even),
            (TURN_RIGHT, [0.0, -0.5, 0.3, 0.3], "network", even),  # forward ties backward
        ],
    }
    episodes = [episode(1, True, 3.0), episode(2, False, 0.0), episode(3, False, 2.0)]
    network = SimpleNamespace(concentration=np.full(4, 0.5))
    cell = SimpleNamespace(network=network, tracer=None)
    controller = SimpleNamespace(cells=[cell])
    antigen = np.array([1, -1, 1, -1, 1, -1, 1, -1])
    with DecisionTrace(tmp_path / "trace.csv") as trace:
        for row in episodes:
            trace.attach(controller, row["phase"], row["episode"])
            for behaviour, stimulation, source, concentration in decisions[row["episode"]]:
                network.stimulation = lambda _, m=stimulation: np.array(m)
                network.concentration = np.array(concentration)
                cell.tracer(cell, Decision(antigen, behaviour, source, 0.0, 2.2), 0.3)
            trace.finish(controller, row)
            assert cell.tracer is None
    assert len(_trace_rows(tmp_path / "trace.csv")) == 11
    assert {(d["episode"], d["step"]) for d in trace.drawn} == {(2, k) for k in range(6)}
    summary = trace.summary()
    passes = {"openings": 1, "forward_passes": 0, "forward_passes_taken": 0}
    none = {"forward_taken_at": {}, "forward_missed": {}, "forward_gap_bins": {}}
    gaps = {"forward_gap_taken": 0.0, "forward_gap_missed": 0.0}
    assert summary == [
        {
            "episodes": "episodes",
            "outcome": "success",
            "count": 1,
            "decisions": 3,
            "by_network": 3,
            "turns": 2,
            "not_most_stimulated": 1,
            "turns_forward_most_stimulated": 1,
            "turns_forward_tied": 0,
            **passes,
            "opening_turns": 1,
            "forward_passes": 1,
            "forward_passes_taken": 1,
            "forward_taken_at": {"2": 1},
            "forward_missed": {},
            "forward_gap_taken": pytest.approx(0.5),
            "forward_gap_missed": 0.0,
            # 0.5 // 0.05 is 9: the float 0.05 lies just above 0.05.
            "forward_gap_bins": {"9": [0, 1]},
        },
        {
            "episodes": "episodes",
            "outcome": "still",
            "count": 1,
            "decisions": 6,
            "by_network": 5,
            "turns": 5,
            "not_most_stimulated": 4,
            "turns_forward_most_stimulated": 3,
            "turns_forward_tied": 0,
            **passes,
            "opening_turns": 1,
            "forward_passes": 2,
            "forward_taken_at": {},
            "forward_missed": {"1": 1, "4": 1},
            "forward_gap_taken": 0.0,
            "forward_gap_missed": pytest.approx(0.5),
            "forward_gap_bins": {"0": [1, 0], "9": [1, 0]},
        },
        {
            "episodes": "episodes",
            "outcome": "other failure",
            "count": 1,
            "decisions": 2,
            "by_network": 2,
            "turns": 1,
            "not_most_stimulated": 1,
            "turns_forward_most_stimulated": 0,
            "turns_forward_tied": 1,
            **passes,
            "opening_turns": 0,
            **none,
            **gaps,
        },
    ]
    report = "\n".join(trace_report(summary))
    assert "| episodes | success | 1 | 1 | 1 | 1 | 2 | - | 0.500 / - |" in report
    assert "| episodes | still | 1 | 1 | 2 | 0 | - | 2.5 | - / 0.250 |" in report
    assert "| episodes | other failure | 1 | 0 | 0 | 0 | - | - | - / - |" in report
    assert "| episodes | other failure | 1 | 2 | 2 | 1 | 1 (50.0%) | 0 | 1 |" in report


def test_median_of_a_histogram():
    from experiments.decisions import median_of

    assert median_of({}) is None
    assert median_of({"4": 3, "9": 1}) == 4.0
    assert median_of({"1": 1, "4": 1}) == 2.5


def test_a_trace_holds_two_episodes_at_most_and_draws_the_first_still_one(tmp_path):
    from aimem_marl.config import RodBearingConfig
    from aimem_marl.rod_bearing import RodBearingEnv
    from experiments.decisions import DecisionTrace
    from experiments.evaluate import episode_seeds, evaluate, is_still, make_controller

    config = RodBearingConfig()
    controller = make_controller("joint-immune-nomemory", RodBearingEnv(config=config), seed=11)
    with DecisionTrace(tmp_path / "trace.csv") as trace:
        rows, _ = evaluate(controller, config, episode_seeds(11, 14), trace=trace)
    assert trace._episode == []  # nothing held past its episode
    still = [row for row in rows if is_still(row)]
    assert still  # seed 11 stands still from its 12th episode on
    drawn = {(d["phase"], d["episode"]) for d in trace.drawn}
    assert drawn == {(still[0]["phase"], still[0]["episode"])}
    assert len(trace.drawn) == still[0]["steps"]
    assert all(cell.tracer is None for cell in controller.cells)
    assert len(_trace_rows(tmp_path / "trace.csv")) == sum(row["steps"] for row in rows)
