"""experiments.comparison_runs: the comparison's commands are the README's and make the
shipped runs' configurations."""

import argparse
import importlib
import json
import re
import shlex
from pathlib import Path

import pytest

from experiments import comparison_runs

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "docs" / "comparison-runs"


def _planned(out: Path = Path("runs/cmp")) -> dict[str, list[str]]:
    first, second, compare = comparison_runs.plan(out)
    return {str(run.out): list(run.argv) for run in (*first, *second, compare)}


def _flags(argv: list[str]) -> dict[str, str | bool]:
    flags: dict[str, str | bool] = {}
    for i, word in enumerate(argv):
        if word.startswith("--"):
            following = argv[i + 1] if i + 1 < len(argv) else "--"
            flags[word] = True if following.startswith("--") else following
    return flags


def test_the_plan_makes_every_shipped_run_and_no_other():
    runs = [Path(out) for out, argv in _planned().items() if argv[0] != "compare"]
    names = {f"{out.parent.name}/{out.name}" for out in runs}
    shipped = {f"{p.parent.name}/{p.name}" for p in SHIPPED.glob("*/*") if p.is_dir()}
    assert names == shipped and len(shipped) == 351 + 45


def test_every_planned_evaluation_has_its_shipped_run_s_configuration():
    for out, argv in _planned().items():
        if argv[0] != "evaluate":
            continue
        flags = _flags(argv)
        config = json.loads((SHIPPED / "eval" / Path(out).name / "config.json").read_text())
        assert flags["--controller"] == config["controller"], out
        assert flags.get("--label", flags["--controller"]) == config["label"], out
        assert int(flags["--episodes"]) == config["episodes"], out
        assert int(flags["--seed"]) == config["seed"], out
        assert int(flags.get("--frozen", 0)) == (config.get("frozen") or 0), out
        immune = flags.get("--immune")
        overrides = config.get("immune_overrides") or {}
        assert ([f"{k}={v}" for k, v in overrides.items()] or [None]) == [immune], out
        assert ("--checkpoint" in flags) == (config["checkpoint"] is not None), out


def test_every_planned_training_has_its_shipped_run_s_arguments():
    trainings = {out: argv for out, argv in _planned().items() if argv[0] == "train"}
    assert len(trainings) == 45
    for out, argv in trainings.items():
        flags = _flags(argv)
        config = json.loads((SHIPPED / "train" / Path(out).name / "config.json").read_text())
        args = config["args"]
        assert config["label"] == flags["--label"], out
        for flag, key in (
            ("--algo", "algo"),
            ("--seed", "seed"),
            ("--total-steps", "total_steps"),
            ("--curriculum-steps", "curriculum_steps"),
            ("--checkpoint-every", "checkpoint_every"),
            ("--workers", "workers"),
            ("--update-threads", "update_threads"),
            ("--reward", "reward"),
        ):
            assert str(flags.get(flag, args[key])) == str(args[key]), (out, flag)
        assert args["antigen"] == ("--antigen" in flags), out


def test_the_readme_s_comparison_commands_are_the_plan_s():
    # Each command the README lists for runs/cmp, its S filled in with every seed of its
    # kind, is one the plan runs, word for word.
    readme = (ROOT / "README.md").read_text()
    lines = [
        line.split("   #")[0].strip()
        for line in readme.splitlines()
        if line.startswith(".venv/bin/aimem ") and " runs/cmp/" in line
    ]
    planned = {shlex.join(argv) for argv in _planned().values()}
    checked = 0
    for line in lines:
        words = shlex.split(line)[1:]
        if words[0] == "compare":
            (compare,) = [a for a in _planned().values() if a[0] == "compare"]
            assert words[-2:] == compare[-2:] and "runs/cmp/compare" in words
            continue
        seeds = comparison_runs.TRAINED_SEEDS
        if words[0] == "evaluate" and "--checkpoint" not in words:
            seeds = comparison_runs.ONLINE_SEEDS
        for seed in seeds:
            filled = [re.sub(r"(?<=_s)S$", str(seed), w) if w != "S" else str(seed) for w in words]
            assert shlex.join(filled) in planned, line
            checked += 1
    assert checked == 9 * 20 + 9 * 5 + 5  # online, trainings, one policy's evaluations


def test_the_dry_run_prints_every_command_and_runs_none(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert comparison_runs.main(["--out", str(out), "--dry-run"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == 351 + 45 + 1 and all(line.startswith("aimem ") for line in printed)
    assert not out.exists()
    # Every printed command parses with its aimem command's own flags.
    for line in printed:
        words = shlex.split(line)[1:]
        parser = argparse.ArgumentParser(exit_on_error=False)
        importlib.import_module(f"experiments.{words[0]}").add_arguments(parser)
        parser.parse_args(words[1:])


@pytest.mark.parametrize("jobs", ["0", "99"])
def test_bad_jobs_is_one_line_and_exit_2(tmp_path, capsys, jobs):
    assert comparison_runs.main(["--out", str(tmp_path / "cmp"), "--jobs", jobs]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "--jobs" in err[0]
    assert not (tmp_path / "cmp").exists()


def test_a_small_plan_runs_end_to_end_and_a_rerun_runs_only_what_is_missing(
    tmp_path, monkeypatch, capsys
):
    # The same machinery over a plan of one run of each kind, tiny budgets.
    monkeypatch.setattr(comparison_runs, "ONLINE", {"q-learning": ("q-learning", None, 3)})
    monkeypatch.setattr(comparison_runs, "ONLINE_SEEDS", range(1))
    monkeypatch.setattr(comparison_runs, "FROZEN", 2)
    monkeypatch.setattr(comparison_runs, "REFERENCES", {"oracle": 2})
    monkeypatch.setattr(comparison_runs, "REFERENCE_SEEDS", range(1))
    tiny = "--total-steps 64 --curriculum-steps 0 --checkpoint-every 5 --num-envs 2 --num-steps 16"
    monkeypatch.setattr(comparison_runs, "TRAINED", {"ippo": ("ippo", "", tiny)})
    monkeypatch.setattr(comparison_runs, "TRAINED_SEEDS", range(1))
    monkeypatch.setattr(comparison_runs, "POLICY_EPISODES", 2)
    out = tmp_path / "cmp"
    assert comparison_runs.main(["--out", str(out), "--jobs", "2"]) == 0
    for run in ("eval/q-learning_s0", "eval/oracle_s0", "train/ippo_s0", "eval/ippo_s0"):
        assert (out / run / "summary.json").is_file(), run
    report = (out / "compare" / "REPORT.md").read_text()
    assert "| q-learning |" in report and "| oracle |" in report and "| ippo |" in report
    assert sorted(p.name for p in (out / "logs").iterdir()) == sorted(
        ["eval-q-learning_s0.log", "eval-oracle_s0.log", "train-ippo_s0.log"]
        + ["eval-ippo_s0.log", "compare.log"]
    )
    # A rerun runs what is missing (the oracle's, its summary removed) and the comparison,
    # to the same report; the finished training is not run again.
    (out / "eval" / "oracle_s0" / "summary.json").unlink()
    before = (out / "train" / "ippo_s0" / "summary.json").stat().st_mtime_ns
    assert comparison_runs.main(["--out", str(out), "--jobs", "1"]) == 0
    assert (out / "eval" / "oracle_s0" / "summary.json").is_file()
    assert (out / "train" / "ippo_s0" / "summary.json").stat().st_mtime_ns == before
    assert (out / "compare" / "REPORT.md").read_text() == report
