"""TorchRL and BenchMARL take the env unmodified (the ``benchmarl`` extra; skipped without it)."""

import json
import math

import numpy as np
import pytest

torchrl = pytest.importorskip(
    "torchrl",
    reason="TorchRL is not installed: pip install -c constraints.txt '.[benchmarl]'",
)
pytest.importorskip(
    "benchmarl", reason="BenchMARL is not installed: pip install -c constraints.txt '.[benchmarl]'"
)

import torch  # noqa: E402
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402

import aimem_marl  # noqa: E402
from aimem_marl.integrations.benchmarl import (  # noqa: E402
    CurriculumRodBearingEnv,
    RodBearingTask,
    episode_stats,
    torchrl_env,
)
from aimem_marl.rod_bearing import INFO_FIELDS, START_NAMES, STATE_DIM  # noqa: E402


def _wrapper(**kwargs):
    return PettingZooWrapper(
        aimem_marl.parallel_env(**kwargs),
        return_state=True,
        categorical_actions=True,
        use_mask=False,
        seed=0,
    )


def test_torchrl_wrapper_rollout_with_state():
    env = _wrapper(max_cycles=30)
    assert env.group_map == {"robot": ["robot_0", "robot_1"]}
    # Forward on both robots until the episode ends; then on into the next episode.
    actions = torch.full((2,), 2, dtype=torch.int64)

    def policy(td):
        td.set(("robot", "action"), actions.clone())
        return td

    td = env.rollout(120, policy=policy, break_when_any_done=False)
    assert td["next", "state"].shape == (120, STATE_DIM)
    info = td["next", "robot", "info"]
    assert set(info.keys()) == set(INFO_FIELDS)
    assert info["antigen_bipolar"].shape == (120, 2, 8)
    assert set(info["antigen_bipolar"].unique().tolist()) <= {-1.0, 1.0}
    assert info["start"].min() >= 0 and info["start"].max() < len(START_NAMES)
    # Steps count up within an episode and restart after a reset.
    steps = info["step"][:, 0]
    done = td["next", "done"].reshape(-1)
    assert done.any(), "max_cycles=30 must end an episode in 120 steps"
    first_end = int(done.nonzero()[0])
    assert steps[: first_end + 1].tolist() == list(range(1, first_end + 2))
    assert steps[first_end + 1] == 1


def test_torchrl_wrapper_continuous_and_deterministic():
    rollouts = []
    for _ in range(2):
        env = _wrapper(action_type="continuous")
        torch.manual_seed(0)
        rollouts.append(env.rollout(30, break_when_any_done=False))
    a, b = rollouts
    assert a["robot", "action"].shape == (30, 2, 2)
    assert torch.equal(a["next", "state"], b["next", "state"])


def test_task_seeds_each_env_copy_differently_and_validates_config():
    task = RodBearingTask.RODBEARING.get_task({"max_cycles": 50})
    make = task.get_env_fun(num_envs=3, continuous_actions=False, seed=7, device="cpu")
    starts = []
    for _ in range(3):
        env = make()
        starts.append([int(env.reset()["robot", "info", "start"][0].item()) for _ in range(12)])
    assert len({tuple(s) for s in starts}) == 3, starts
    assert task.max_steps(env) == 50
    assert "state" in task.state_spec(env).keys()
    with pytest.raises(ValueError, match="max_cycles"):
        RodBearingTask.RODBEARING.get_task({"max_cycles": -1})
    with pytest.raises(ValueError, match="curriculum_steps"):
        RodBearingTask.RODBEARING.get_task({"curriculum_steps": -5})


def test_curriculum_env_switches_world_at_a_reset():
    main = aimem_marl.RodBearingConfig()
    forgiving = aimem_marl.RodBearingConfig.from_kwargs(grip_time=1e9)
    env = CurriculumRodBearingEnv(main, forgiving, steps=3)
    env.reset(seed=0)
    assert env.in_curriculum
    for _ in range(5):  # the switch waits for the episode's end
        env.step({"robot_0": 0, "robot_1": 1})
    assert env.in_curriculum
    env.reset()
    assert not env.in_curriculum and env.config is main
    with pytest.raises(ValueError, match="action_type"):
        CurriculumRodBearingEnv(
            main,
            aimem_marl.RodBearingConfig.from_kwargs(grip_time=1e9, action_type="continuous"),
            steps=3,
        )


def test_episode_stats_of_a_rollout():
    env = torchrl_env({"max_cycles": 20}, seed=0)
    td = env.rollout(60, break_when_any_done=False)
    stats = episode_stats(td)
    ends = int(td["next", "done"].sum())
    assert stats["episodes"] == ends >= 1
    assert 1 <= stats["episode_length"] <= 20
    assert math.isnan(stats["episode_return"])  # no RewardSum outside BenchMARL


def test_benchmarl_ippo_continuous_one_iteration(tmp_path):
    from benchmarl.algorithms import IppoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from aimem_marl.integrations.benchmarl import CurveLogger

    config = ExperimentConfig.get_from_yaml()
    for key, value in {
        "loggers": [],
        "create_json": False,
        "evaluation": False,
        "render": False,
        "max_n_iters": 1,
        "max_n_frames": 200,
        "on_policy_collected_frames_per_batch": 200,
        "on_policy_n_envs_per_worker": 2,
        "on_policy_n_minibatch_iters": 1,
        "on_policy_minibatch_size": 100,
        "prefer_continuous_actions": True,
        "save_folder": str(tmp_path),
    }.items():
        setattr(config, key, value)
    logger = CurveLogger()
    experiment = Experiment(
        task=RodBearingTask.RODBEARING.get_task({"max_cycles": 40}),
        algorithm_config=IppoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=config,
        callbacks=[logger],
    )
    assert experiment.continuous_actions
    experiment.run()
    assert experiment.total_frames == 200
    assert len(logger.rows) == 1 and logger.rows[0]["env_steps"] == 200
    assert np.isfinite(logger.rows[0]["policy_loss"])


def test_a_benchmarl_mappo_run_writes_our_curve_and_compare_refuses_its_folder(tmp_path, capsys):
    from experiments.cli import main
    from experiments.compare import load_runs

    out = tmp_path / "mappo"
    argv = ["train", "--trainer", "benchmarl", "--algo", "mappo", "--out", str(out)]
    argv += ["--total-steps", "256", "--num-envs", "2", "--num-steps", "128"]
    argv += ["--update-epochs", "1", "--eval-episodes", "2", "--curriculum-steps", "1000"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "inside the curriculum" in printed
    config = json.loads((out / "config.json").read_text())
    assert config["trainer"] == "benchmarl" and config["label"] == "BenchMARL MAPPO"
    assert config["benchmarl"]["experiment"]["on_policy_n_envs_per_worker"] == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] == 256 and summary["greedy_evaluation"]["episodes"] == 2
    assert "curriculum" in (out / "REPORT.md").read_text()
    assert (out / "curve.png").is_file() and (out / "checkpoints" / "policy.pt").is_file()
    state = torch.load(out / "checkpoints" / "policy.pt", weights_only=True)
    assert state
    _, trainings = load_runs([out])
    (training,) = trainings
    assert training.label == "BenchMARL MAPPO"
    assert [row["phase"] for row in training.curve] == ["curriculum"]
    assert training.curve[-1]["env_steps"] == 256
    # compare itself evaluates a run's checkpoints along it, which this run does not keep:
    # refused in one line that says what to do, before any work.
    capsys.readouterr()
    assert main(["compare", str(out), "--out", str(tmp_path / "c")]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "a BenchMARL training run" in error, error
    assert "aimem evaluate --controller benchmarl" in error and not (tmp_path / "c").exists()


def test_aimem_evaluate_loads_a_benchmarl_run_and_acts_as_its_training_evaluation(tmp_path, capsys):
    # The policy rebuilt from config.json and checkpoints/policy.pt must be the trained one:
    # its evaluation on the training run's evaluation seeds gives the training's figures.
    from experiments.cli import main

    run = tmp_path / "ippo"
    argv = ["train", "--trainer", "benchmarl", "--algo", "ippo", "--out", str(run), "--seed", "3"]
    argv += ["--total-steps", "256", "--num-envs", "2", "--num-steps", "128"]
    argv += ["--update-epochs", "1", "--eval-episodes", "3", "--curriculum-steps", "0"]
    assert main(argv) == 0
    trained = json.loads((run / "summary.json").read_text())["greedy_evaluation"]
    out = tmp_path / "eval"
    argv = ["evaluate", "--controller", "benchmarl", "--checkpoint", str(run)]
    assert main([*argv, "--episodes", "3", "--seed", "3", "--out", str(out)]) == 0
    evaluated = json.loads((out / "summary.json").read_text())
    assert evaluated["sample_cost"] == 256
    assert {k: evaluated[k] for k in trained} == trained
    config = json.loads((out / "config.json").read_text())
    assert config["checkpoint"] == str(run / "checkpoints" / "policy.pt")
    capsys.readouterr()
    # The wrong controller for the run, a mode it lacks, and a damaged policy: one line each.
    wrong = [
        (["--controller", "mappo", "--checkpoint", str(run)], "use --controller benchmarl"),
        ([*argv[1:], "--stochastic"], "--stochastic: controller 'benchmarl' has no stochastic"),
        (
            ["--controller", "benchmarl", "--checkpoint", str(tmp_path)],
            "checkpoint not found",
        ),
    ]
    for args, message in wrong:
        assert main(["evaluate", *args, "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    (run / "checkpoints" / "policy.pt").write_bytes(b"not a torch file")
    assert main([*argv, "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip()
    assert "policy.pt: not a BenchMARL policy: not a torch file" in err, err
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("existed", [False, True])
def test_aimem_train_benchmarl_refused_by_benchmarl_leaves_no_config(
    tmp_path, monkeypatch, capsys, existed
):
    # A run that BenchMARL refuses before its first iteration leaves the folder as it found
    # it, so the same command with sane values is not refused as another configuration's.
    from experiments import benchmarl_train
    from experiments.cli import main

    real = benchmarl_train.build_experiment

    def refused(args, save_folder, callbacks):
        real(args, save_folder, callbacks)  # BenchMARL writes its folder, then refuses
        raise ValueError("on_policy_collected_frames_per_batch: refused by BenchMARL")

    out = tmp_path / "mappo"
    if existed:
        out.mkdir()
    argv = ["train", "--trainer", "benchmarl", "--algo", "mappo", "--out", str(out)]
    argv += ["--total-steps", "256", "--num-envs", "2", "--num-steps", "128"]
    monkeypatch.setattr(benchmarl_train, "build_experiment", refused)
    assert main(argv) == 2
    assert "refused by BenchMARL" in capsys.readouterr().err
    assert out.is_dir() == existed and (not existed or not any(out.iterdir()))
    monkeypatch.setattr(benchmarl_train, "build_experiment", real)
    argv += ["--update-epochs", "1", "--eval-episodes", "0", "--curriculum-steps", "0"]
    assert main(argv) == 0 and (out / "summary.json").is_file()
