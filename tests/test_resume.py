"""Training stops cleanly on a signal and a resumed run ends exactly where an uninterrupted
one does."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from controllers.baselines.ppo import (
    TRAIN_STATE_FILE,
    Args,
    load_checkpoint,
    load_training_state,
    train,
)
from experiments import cli

ROOT = Path(__file__).resolve().parent.parent


def same_weights(a: Path, b: Path) -> bool:
    _, first, steps_a = load_checkpoint(a)
    _, second, steps_b = load_checkpoint(b)
    pairs = [
        (first.actor, second.actor),
        (first.critic, second.critic),
        (first.value_norm, second.value_norm),
    ]
    return steps_a == steps_b and all(
        torch.equal(x, y)
        for one, two in pairs
        for x, y in zip(one.state_dict().values(), two.state_dict().values(), strict=True)
    )


def without_timing(curve: list[dict]) -> str:
    """The curve but its timings, as text (NaN, for iterations without episodes, compares)."""
    return repr(
        [{k: v for k, v in r.items() if k not in ("wall_time_s", "frames_per_s")} for r in curve]
    )


@pytest.mark.parametrize(
    "algo, action_type, stop_after",
    [
        ("mappo", "discrete", 1),  # stopped in the curriculum
        ("mappo", "discrete", 3),  # stopped after the curriculum ended
        ("ippo", "continuous", 4),
        ("joint-ppo", "discrete", 3),  # one policy input per world
        ("ippo-antigen", "discrete", 2),  # inputs with the antigen appended
    ],
)
def test_a_stopped_and_resumed_run_ends_with_the_uninterrupted_weights(
    tmp_path, algo, action_type, stop_after
):
    antigen = algo.endswith("-antigen")
    args = Args(
        algo=algo.removesuffix("-antigen"),
        antigen=antigen,
        total_steps=2 * 16 * 6,
        num_envs=2,
        num_steps=16,
        curriculum_steps=64,
        update_epochs=2,
        env={"max_cycles": 20, "action_type": action_type, "obs_noise": 0.01},
    )
    whole = train(args, out_dir=tmp_path / "whole", progress=False)
    asked = iter(range(100))
    stopped = train(
        args, out_dir=tmp_path / "cut", progress=False, stop=lambda: next(asked) + 1 == stop_after
    )
    assert stopped.interrupted and len(stopped.curve) == stop_after
    state = load_training_state(tmp_path / "cut" / TRAIN_STATE_FILE)
    assert state.iteration == stop_after and state.env_steps == stop_after * 32
    resumed = train(args, out_dir=tmp_path / "cut", progress=False, resume=state)
    assert not resumed.interrupted
    assert same_weights(whole.checkpoint, resumed.checkpoint)
    assert without_timing(resumed.curve) == without_timing(whole.curve)


def test_resume_refuses_a_state_of_other_arguments(tmp_path):
    args = Args(algo="ippo", total_steps=64, num_envs=2, num_steps=16, curriculum_steps=0)
    train(args, out_dir=tmp_path, progress=False, stop=lambda: True)
    state = load_training_state(tmp_path / TRAIN_STATE_FILE)
    other = Args(algo="ippo", total_steps=64, num_envs=2, num_steps=16, curriculum_steps=0, lr=1e-3)
    with pytest.raises(ValueError, match="other arguments"):
        train(other, out_dir=tmp_path, progress=False, resume=state)


def test_a_damaged_training_state_is_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    cli.main(
        f"train --algo ippo --total-steps 64 --num-envs 2 --num-steps 16 --curriculum-steps 0 "
        f"--eval-episodes 0 --no-progress --out {run}".split()
    )
    whole = (run / TRAIN_STATE_FILE).read_bytes()
    for damaged in (b"PK\x03\x04 not a zip", whole[: len(whole) // 2]):
        (run / TRAIN_STATE_FILE).write_bytes(damaged)
        capsys.readouterr()
        assert cli.main(["train", "--resume", str(run)]) == 2
        err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("aimem")]
        assert len(err) == 1 and TRAIN_STATE_FILE.split("/")[-1] in err[0], err
        assert "a damaged or truncated torch archive" in err[0], err


def _drop_actor(payload):
    del payload["networks"]["actor"]


def _halve_actor(payload):
    actor = payload["networks"]["actor"]
    key = next(iter(actor))
    actor[key] = actor[key][: len(actor[key]) // 2]


def _complex_actor(payload):
    actor = payload["networks"]["actor"]
    key = next(iter(actor))
    actor[key] = actor[key].to(torch.complex64)


def _short_rng(payload):
    payload["torch_rng"] = torch.zeros(3, dtype=torch.uint8)


def _string_row(payload):
    payload["curve"][0] = "a row"


def _bad_optimizer(payload):
    payload["optimizers"]["critic"] = {"state": {}, "param_groups": []}


def _nan_moment(payload):
    moments = payload["optimizers"]["actor"]["state"][0]
    moments["exp_avg"] = torch.full_like(moments["exp_avg"], float("nan"))


def _earlier_format(payload):
    # A state of the version whose rollouts began from the value before the last update.
    payload["format"] = "aimem-ppo-train-state-v1"
    payload["value"] = torch.zeros(2, 2)


@pytest.mark.parametrize(
    "damage, named",
    [
        (_drop_actor, "networks lacks 'actor'"),
        (_halve_actor, "networks.actor."),
        (_complex_actor, "torch.complex64, expected torch.float32"),
        (_short_rng, "torch_rng"),
        (_string_row, "curve row 1 is a str"),
        (_bad_optimizer, "optimizers.critic does not fit"),
        (_nan_moment, "optimizers.actor: exp_avg holds NaN"),
        (_earlier_format, "in format aimem-ppo-train-state-v1, this version resumes"),
    ],
)
def test_a_training_state_with_damaged_contents_is_one_line_naming_it(
    tmp_path, capsys, damage, named
):
    # Written without pickle and with a matching digest, but not this run's state: refused
    # in one line naming the file, before any training, and nothing in the folder changes.
    from controllers.baselines.ppo import _atomic_torch_save, _torch_load

    run = tmp_path / "run"
    assert (
        cli.main(
            f"train --algo ippo --total-steps 64 --num-envs 2 --num-steps 16 --curriculum-steps 0 "
            f"--eval-episodes 0 --no-progress --out {run}".split()
        )
        == 0
    )
    (run / "summary.json").unlink()  # as if it had stopped before its summary
    path = run / TRAIN_STATE_FILE
    payload = _torch_load(path, "training state")
    damage(payload)
    _atomic_torch_save(payload, path)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("aimem")]
    assert len(err) == 1 and str(path) in err[0] and named in err[0], err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize(
    "field, value, named",
    [
        ("eval_episodes", "2", "eval_episodes: expected an integer"),
        ("eval_episodes", -5, "eval_episodes: expected an integer"),
        ("label", ["a"], "label: expected a non-empty name"),
    ],
)
def test_a_resumed_run_checks_the_config_fields_it_reads(tmp_path, capsys, field, value, named):
    run = tmp_path / "run"
    base = "--total-steps 64 --num-envs 2 --num-steps 16 --curriculum-steps 0 --eval-episodes 0"
    assert cli.main(f"train --algo ippo {base} --no-progress --out {run}".split()) == 0
    (run / "summary.json").unlink()
    config = json.loads((run / "config.json").read_text())
    config[field] = value
    (run / "config.json").write_text(json.dumps(config))
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("aimem")]
    assert len(err) == 1 and "config.json" in err[0] and named in err[0], err
    assert not (run / "summary.json").exists()


def test_resume_with_a_contradicting_flag_is_refused(tmp_path, capsys):
    run = tmp_path / "run"
    base = "--total-steps 64 --num-envs 2 --num-steps 16 --curriculum-steps 0 --eval-episodes 0"
    cli.main(f"train --algo ippo {base} --no-progress --out {run}".split())
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(run), "--lr", "0.1"]) == 2
    assert "--lr 0.1" in capsys.readouterr().err
    assert cli.main(["train", "--resume", str(run), "--algo", "mappo"]) == 2
    # The same flags as the run's are fine; a finished run has nothing to resume, and its
    # summary and report are left as they were (not evaluated again with other flags).
    kept = {name: (run / name).read_bytes() for name in ("summary.json", "REPORT.md")}
    assert cli.main(["train", "--resume", str(run), "--algo", "ippo", "--no-progress"]) == 0
    assert "nothing to resume" in capsys.readouterr().out
    assert {name: (run / name).read_bytes() for name in kept} == kept


def _start_training(flags: list[str], out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "experiments.cli", "train", *flags, "--out", str(out)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _signal_once_saved(process: subprocess.Popen, state: Path, signum: int) -> tuple[int, str]:
    """Send ``signum`` once the run has saved a state (its handlers are in place by then)."""
    deadline = time.monotonic() + 300
    while not state.is_file() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert state.is_file(), process.communicate()
    process.send_signal(signum)
    _, err = process.communicate(timeout=300)
    return process.returncode, err


FLAGS = (
    "--algo mappo --total-steps 1024 --num-envs 2 --num-steps 16 --update-epochs 1 "
    "--curriculum-steps 128 --eval-episodes 0 --no-progress --checkpoint-minutes 0"
).split()


def test_sigint_saves_the_state_and_exits_130_with_one_line(tmp_path):
    cut = tmp_path / "cut"
    code, err = _signal_once_saved(
        _start_training(FLAGS, cut), cut / TRAIN_STATE_FILE, signal.SIGINT
    )
    assert code == 130, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "SIGINT" in lines[0] and f"--resume {cut}" in lines[0], lines
    assert 1 <= load_training_state(cut / TRAIN_STATE_FILE).iteration < 32


@pytest.mark.slow
def test_a_run_killed_by_sigterm_and_resumed_matches_the_uninterrupted_one(tmp_path):
    cut = tmp_path / "cut"
    code, err = _signal_once_saved(
        _start_training(FLAGS, cut), cut / TRAIN_STATE_FILE, signal.SIGTERM
    )
    assert code == 143, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "SIGTERM" in lines[0], lines
    assert cli.main(["train", "--resume", str(cut), "--no-progress"]) == 0
    whole = tmp_path / "whole"
    assert cli.main(["train", *FLAGS, "--out", str(whole)]) == 0
    assert same_weights(whole / "checkpoints" / "final.pt", cut / "checkpoints" / "final.pt")
    curve = json.loads(json.dumps(load_training_state(cut / TRAIN_STATE_FILE).curve))
    assert [r["iteration"] for r in curve] == list(range(1, 33))
    assert (cut / "curve.csv").read_text().count("\n") == 33


def test_a_resumed_run_keeps_its_greedy_evaluation_size(tmp_path, capsys):
    run = tmp_path / "run"
    base = "--total-steps 64 --num-envs 2 --num-steps 16 --curriculum-steps 0 --eval-episodes 2"
    assert cli.main(f"train --algo ippo {base} --no-progress --out {run}".split()) == 0
    first = json.loads((run / "summary.json").read_text())["greedy_evaluation"]
    (run / "summary.json").unlink()  # as if it had stopped before writing its summary
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(run), "--eval-episodes", "3"]) == 2
    assert "--eval-episodes 3" in capsys.readouterr().err
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert json.loads((run / "summary.json").read_text())["greedy_evaluation"] == first


def test_resume_refuses_a_curriculum_env_or_an_explicit_default_the_run_did_not_use(
    tmp_path, capsys
):
    run = tmp_path / "run"
    base = "--total-steps 64 --num-envs 2 --num-steps 16 --curriculum-steps 32 --eval-episodes 0"
    assert cli.main(f"train --algo ippo {base} --lr 0.001 --no-progress --out {run}".split()) == 0
    (run / "summary.json").unlink()  # as if it had stopped before writing its summary
    capsys.readouterr()
    kept = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    for flags, named in [
        (["--curriculum-env", "grip_time=5"], "--curriculum-env grip_time=5"),
        (["--lr", "0.0005"], "--lr 0.0005"),  # Args' default, not the run's 0.001
        (["--eval-episodes", "100"], "--eval-episodes 100"),  # the default, not the run's 0
    ]:
        assert cli.main(["train", "--resume", str(run), *flags]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and named in err[0] and "the run in --resume" in err[0], err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == kept
    # The run's own values are fine.
    flags = ["--curriculum-env", "grip_time=1e9", "--lr", "0.001", "--no-progress"]
    assert cli.main(["train", "--resume", str(run), *flags]) == 0
