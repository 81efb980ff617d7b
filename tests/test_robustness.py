"""Each hostile-user reproduction ends in one clear error line (exit 2) or a correct result."""

from __future__ import annotations

import json
import math
import os
import shutil
import time
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import aimem_marl
from aimem_marl.config import MAX_SUBSTEPS, RodBearingConfig
from aimem_marl.rod_bearing import PhysicsInvariantError
from aimem_marl.vector import vector_env
from controllers.baselines.ppo import Args, load_checkpoint, train
from controllers.memory import MAX_FILE_ARRAY_BYTES, HeteroAssociativeMemory, MemoryConfig
from experiments import cli

FORWARD = 2
BOTH = ("robot_0", "robot_1")


def run_cli(capsys: pytest.CaptureFixture[str], argv: str | list[str]) -> tuple[int, list[str]]:
    """Exit code and the lines on stderr (progress bars aside) of ``aimem ...``."""
    capsys.readouterr()
    code = cli.main(argv.split() if isinstance(argv, str) else argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("aimem ")]
    return code, lines


def assert_one_line_error(capsys, argv, *needles: str) -> str:
    code, lines = run_cli(capsys, argv)
    assert code == 2, lines
    assert len(lines) == 1, lines
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------ 1. tunnelling, clipping
def test_a_physics_step_that_could_tunnel_is_refused_naming_the_bound():
    with pytest.raises(ValueError, match=r"substeps.*robot_radius \+ wall thickness.*>= 3"):
        aimem_marl.parallel_env(control_dt=0.5, substeps=1, start="N")
    with pytest.raises(ValueError, match="thinnest obstacle"):
        RodBearingConfig(substeps=2, obstacles=((0.0, 1.0, 0.01, 2.0),))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"robot_radius": 9.054181456960089e-299}, "robot_radius"),  # found by test_fuzz
        ({"rod_mass": 1e-200}, "rod_mass"),  # the rod's rotation went NaN
        ({"robot_mass": 1e-160}, "robot_mass"),
        ({"robot_mass": 1e-149}, "robot_radius"),  # its moment, with the default radius
        ({"robot_mass": 1e160}, "robot_mass"),  # the heading went NaN
        ({"rod_length": 1e200}, "rod_length"),  # its moment's square overflowed
        ({"robot_radius": 1e200}, "robot_radius"),
    ],
)
def test_a_body_too_light_or_heavy_for_the_physics_is_refused_naming_the_field(kwargs, field):
    with pytest.raises(
        ValueError, match=rf"^RodBearingConfig\.{field}: .*within \[1e-150, 1e\+150\]"
    ):
        RodBearingConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"arena_size": 10**400}, "arena_size"),  # no float holds it
        ({"max_wheel_speed": 1e308}, "substeps"),  # its step over a substep's limit: inf
        ({"control_dt": 1e308}, "substeps"),
    ],
)
def test_a_number_past_a_float_is_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"^RodBearingConfig\.{field}: expected"):
        RodBearingConfig(**kwargs)


@pytest.mark.parametrize("kwargs", [{"rod_mass": 1e-140}, {"robot_mass": 1e-140}])
def test_a_body_just_above_the_floor_stays_finite_and_inside_the_arena(kwargs):
    env = aimem_marl.parallel_env(**kwargs, start="N")
    env.reset(seed=1)
    space = env.action_space("robot_0")
    space.seed(1)
    for _ in range(40):  # debug mode (conftest) raises if a body leaves the arena
        if not env.agents:
            env.reset()
        observations, *_ = env.step({agent: space.sample() for agent in env.agents})
        assert all(np.isfinite(obs).all() for obs in observations.values())


def test_at_the_bound_driving_into_a_wall_stays_inside_the_arena():
    # control_dt 0.5 with 3 substeps is the coarsest step the bound allows.
    env = aimem_marl.parallel_env(control_dt=0.5, substeps=3, start="N", grip_time=1e9)
    env.reset(seed=0)
    for _ in range(60):  # debug mode (conftest) raises if a body leaves the arena
        observations, _, _, _, infos = env.step(dict.fromkeys(BOTH, FORWARD))
    half = env.config.arena_size / 2
    assert all(abs(v) <= half for body in env.world.robots for v in body.position)
    assert observations["robot_0"][13] == pytest.approx(infos["robot_0"]["distance"], abs=1e-5)


def test_a_robot_outside_the_arena_is_an_error_not_a_clipped_observation():
    env = aimem_marl.parallel_env(start="N")
    env.reset(seed=0)
    env.world.robots[0].position = (-11.9, 2.0)  # what a tunnelling step left behind
    with pytest.raises(PhysicsInvariantError, match=r"step 1: robot_0 at \(-.*outside the arena"):
        env.step(dict.fromkeys(BOTH, FORWARD))


def test_a_pose_outside_the_arena_is_refused_and_the_env_is_unchanged():
    env = aimem_marl.parallel_env(start="N")
    env.reset(seed=0)
    before = env.state().copy()
    with pytest.raises(ValueError, match=r"options\['pose'\].*robot_0.*outside the arena"):
        env.reset(options={"pose": (100, 100, 0)})
    np.testing.assert_array_equal(env.state(), before)
    for pose in ((0.0, 0.0), "123", b"123"):  # a string's characters are not three numbers
        with pytest.raises(ValueError, match=r"options\['pose'\]"):
            env.reset(options={"pose": pose})


def test_max_cycles_is_the_configs_and_setting_it_sets_the_episode_limit():
    env = aimem_marl.parallel_env(max_cycles=7, start="N")
    assert env.max_cycles == env.config.max_cycles == 7
    env.max_cycles = 3  # PettingZoo's API test sets it: truncation must follow
    assert env.config.max_cycles == 3
    env.reset(seed=0)
    for step in range(1, 4):
        _, _, terminations, truncations, _ = env.step(dict.fromkeys(env.agents, 0))
        assert not any(terminations.values()) and all(truncations.values()) == (step == 3)
    with pytest.raises(ValueError, match=r"RodBearingConfig\.max_cycles"):
        env.max_cycles = 0
    assert env.max_cycles == 3


# ------------------------------------------------------------------ 2. hangs, bad starts
def test_a_random_start_that_cannot_be_found_gives_up_naming_the_blocker():
    # It gives up after a bounded number of draws (the message counts them), not a time.
    env = aimem_marl.parallel_env(start="random", hazards=((0, 0, 10),))
    with pytest.raises(ValueError, match=r"start='random'.*1000 tries.*hazards\[0\]"):
        env.reset()


def test_a_hopeless_random_start_through_evaluate_is_one_line(capsys, tmp_path):
    assert_one_line_error(
        capsys,
        ["evaluate", "--controller", "random", "--episodes", "1", "--out", str(tmp_path / "e")]
        + ["--env", "start=random", "--env", "hazards=[[0, 0, 10]]"],
        "hazards[0]",
    )
    assert sorted(tmp_path.iterdir()) == []  # nothing written, no partial folder left


def test_substeps_are_capped():
    with pytest.raises(ValueError, match=rf"substeps: expected an integer <= {MAX_SUBSTEPS}"):
        aimem_marl.parallel_env(substeps=10**7)


@pytest.mark.parametrize(
    "kwargs, options, match",
    [
        ({"hazards": ((1.0, -1.0, 0.3),)}, {"pose": (1.0, -1.0, 0.0)}, r"hazards\[0\]"),
        ({"obstacles": ((1.0, -1.4, 0.3, 0.3),)}, {"pose": (1.0, -1.0, 0.0)}, r"obstacles\[0\]"),
        # the rod between the robots crosses a thin wall
        ({"obstacles": ((1.0, 0.0, 0.1, 0.2),)}, {"pose": (1.0, 0.0, 0.0)}, r"obstacles\[0\]"),
    ],
)
def test_a_start_inside_a_hazard_or_obstacle_is_refused(kwargs, options, match):
    env = aimem_marl.parallel_env(**kwargs)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


def test_a_configured_start_inside_a_hazard_is_refused_at_construction():
    with pytest.raises(ValueError, match=r"start='N'.*hazards\[0\]"):
        aimem_marl.parallel_env(start="N", hazards=((0.0, 2.2, 0.2),))
    with pytest.raises(ValueError, match=r"the E start.*obstacles\[0\]"):
        aimem_marl.parallel_env(obstacles=((2.2, 0.0, 0.5, 0.5),))


def test_random_starts_avoid_obstacles():
    box = (0.0, 0.0, 4.0, 4.0)
    env = aimem_marl.parallel_env(start="random", obstacles=(box,), max_cycles=5)
    for seed in range(30):
        env.reset(seed=seed)
        for x, y in (tuple(b.position) for b in env.world.robots):
            assert max(abs(x), abs(y)) > 2.0 + env.config.robot_radius - 1e-9


# ------------------------------------------------------------------ 3. output folders
@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A tiny training run folder made through the CLI."""
    out = tmp_path_factory.mktemp("train") / "run"
    code = cli.main(
        f"train --algo ippo --total-steps 128 --num-envs 2 --num-steps 32 --update-epochs 1 "
        f"--checkpoint-every 1 --curriculum-steps 0 --out {out} --eval-episodes 0 "
        f"--no-progress".split()
    )
    assert code == 0
    return out


def test_training_twice_into_one_folder_is_refused_unless_overwrite(capsys, trained, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    base = (
        f"train --algo ippo --num-envs 2 --num-steps 32 --update-epochs 1 --curriculum-steps 0 "
        f"--eval-episodes 0 --no-progress --out {out} --checkpoint-every 1"
    )
    assert_one_line_error(capsys, f"{base} --total-steps 128", "--resume", "--overwrite")
    assert_one_line_error(capsys, f"{base} --total-steps 64", "another configuration")
    assert sorted(p.name for p in (out / "checkpoints").glob("step_*.pt")) == [
        "step_000000064.pt",
        "step_000000128.pt",
    ]
    code, _ = run_cli(capsys, f"{base} --total-steps 64 --overwrite")
    assert code == 0
    # Replaced whole: the first run's later checkpoint is gone, and nothing is left beside it.
    assert sorted(p.name for p in (out / "checkpoints").glob("step_*.pt")) == ["step_000000064.pt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_overwrite_keeps_the_earlier_run_until_the_new_one_saves_its_state(
    capsys, trained, tmp_path, monkeypatch
):
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    before = _files(out)
    argv = (
        f"train --algo ippo --num-envs 2 --num-steps 32 --update-epochs 1 --curriculum-steps 0 "
        f"--eval-episodes 0 --no-progress --out {out} --checkpoint-every 1 --total-steps 64 "
        "--overwrite"
    )
    seen: list[list[str]] = []

    def crashed(*_args, **_kwargs):
        # What a run that fails before its first saved state leaves: a config.json, no state.
        seen.append(sorted(p.name for p in tmp_path.iterdir()))
        raise RuntimeError("out of memory")

    import controllers.baselines.ppo as ppo

    monkeypatch.setattr(ppo, "train", crashed)
    capsys.readouterr()
    with pytest.raises(RuntimeError, match="out of memory"):
        cli.main(argv.split())
    kept = [line for line in capsys.readouterr().err.splitlines() if "--overwrite" in line]
    assert len(kept) == 1 and ".run.old-" in kept[0], kept
    # While it trained, the earlier run lay beside it; now it is back as it was.
    assert len(seen) == 1 and seen[0][0].startswith(".run.old-") and seen[0][1:] == ["run"]
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_overwrite_puts_the_earlier_run_back_where_the_new_config_cannot_be_written(
    capsys, trained, tmp_path, monkeypatch
):
    import experiments.train as train_module

    out = tmp_path / "run"
    shutil.copytree(trained, out)
    before = _files(out)
    write_json = train_module.write_json

    def full_disk(path, data):
        if Path(path).name == "config.json":
            raise OSError(28, "No space left on device", str(path))
        return write_json(path, data)

    monkeypatch.setattr(train_module, "write_json", full_disk)
    argv = (
        f"train --algo ippo --num-envs 2 --num-steps 32 --update-epochs 1 --curriculum-steps 0 "
        f"--eval-episodes 0 --no-progress --out {out} --checkpoint-every 1 --total-steps 64 "
        "--overwrite"
    )
    code, lines = run_cli(capsys, argv)
    assert code == 2 and any("No space left on device" in line for line in lines), lines
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_an_out_that_is_a_link_stands_for_its_folder_and_stays_a_link(
    capsys, trained, tmp_path, monkeypatch
):
    real, link = tmp_path / "real", tmp_path / "link"
    shutil.copytree(trained, real)
    link.symlink_to(real)
    before = _files(real)
    argv = (
        f"train --algo ippo --num-envs 2 --num-steps 32 --update-epochs 1 --curriculum-steps 0 "
        f"--eval-episodes 0 --no-progress --out {link} --checkpoint-every 1 --total-steps 64 "
        "--overwrite"
    )
    import controllers.baselines.ppo as ppo

    def crashed(*_args, **_kwargs):
        raise RuntimeError("out of memory")

    with monkeypatch.context() as patched:
        patched.setattr(ppo, "train", crashed)
        with pytest.raises(RuntimeError, match="out of memory"):
            cli.main(argv.split())
    # The run the link points to was set aside, not emptied, and is back as it was.
    assert link.is_symlink() and link.resolve() == real.resolve()
    assert _files(real) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    code, _ = run_cli(capsys, argv)
    assert code == 0 and link.is_symlink()
    assert sorted(p.name for p in (real / "checkpoints").glob("step_*.pt")) == ["step_000000064.pt"]
    # A staged command (written beside the folder, renamed onto it) replaces the target too.
    evaluation, to_evaluation = tmp_path / "evaluation", tmp_path / "to-evaluation"
    evaluation.mkdir()
    to_evaluation.symlink_to(evaluation)
    code, _ = run_cli(capsys, f"evaluate --controller random --episodes 1 --out {to_evaluation}")
    assert code == 0 and to_evaluation.is_symlink() and (evaluation / "summary.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "evaluation", "link", "real", "to-evaluation"
    ]  # fmt: skip


def test_an_undefined_path_efficiency_is_printed_and_reported_as_na(capsys, tmp_path, monkeypatch):
    # None where no success started where the oracle succeeds (aggregate.run_scores);
    # train reads evaluate's summarise at its call, so one patch serves both commands.
    import experiments.evaluate as evaluate_module

    summarise = evaluate_module.summarise

    def undefined(rows):
        return {**summarise(rows), "path_efficiency": None}

    monkeypatch.setattr(evaluate_module, "summarise", undefined)
    capsys.readouterr()
    code = cli.main(f"evaluate --controller oracle --episodes 1 --out {tmp_path / 'e'}".split())
    out = capsys.readouterr().out
    assert code == 0 and "path efficiency n/a, rod drops" in out, out
    assert "| path_efficiency | n/a |" in (tmp_path / "e" / "REPORT.md").read_text()
    code = cli.main(
        f"train --algo ippo --total-steps 64 --num-envs 2 --num-steps 32 --update-epochs 1 "
        f"--checkpoint-every 1 --curriculum-steps 0 --out {tmp_path / 't'} --eval-episodes 1 "
        f"--no-progress".split()
    )
    out = capsys.readouterr().out
    assert code == 0 and "path efficiency n/a" in out, out
    assert "path efficiency n/a, rod drops" in (tmp_path / "t" / "REPORT.md").read_text()


def test_compare_names_the_way_on_for_an_unfinished_run(capsys, trained, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    (run / "summary.json").unlink()
    (run / "checkpoints" / "train_state.pt").unlink()  # killed before it saved a state
    assert_one_line_error(
        capsys,
        f"compare {run} --out {tmp_path / 'c'}",
        "unfinished training run",
        "saved no training state",
        "--overwrite",
    )


def test_evaluate_into_a_training_folder_is_refused_and_leaves_it(capsys, trained):
    before = (trained / "config.json").read_bytes()
    assert_one_line_error(
        capsys,
        f"evaluate --controller random --episodes 1 --out {trained}",
        "'training' run, not an 'evaluation' one",
        "--overwrite",
    )
    assert (trained / "config.json").read_bytes() == before


def test_evaluate_again_with_the_same_config_replaces_the_folder_whole(capsys, tmp_path):
    out = tmp_path / "eval"
    argv = f"evaluate --controller oracle --episodes 2 --out {out}"
    # Only the episode count changes (the temporary path may hold any digit).
    other = f"evaluate --controller oracle --episodes 3 --out {out}"
    assert run_cli(capsys, argv)[0] == 0
    (out / "stray.txt").write_text("from before")
    assert run_cli(capsys, argv)[0] == 0
    assert not (out / "stray.txt").exists()
    assert_one_line_error(capsys, other, "another configuration", "episodes")
    assert run_cli(capsys, other + " --overwrite")[0] == 0
    assert json.loads((out / "config.json").read_text())["episodes"] == 3


def test_reproduce_interrupted_while_writing_leaves_the_old_folder_whole(
    capsys, tmp_path, monkeypatch
):
    from experiments import reproduce

    out = tmp_path / "R"
    out.mkdir()
    (out / "config.json").write_text(
        json.dumps(
            {"kind": "reproduce", "seed": 0, "seeds": 2, "quick": True, "immune_overrides": {}}
        )
    )
    (out / "metrics.json").write_text('{"from": "the old run"}')

    def killed(*_args, **_kwargs):
        raise KeyboardInterrupt

    # metrics.json of the new run is written by then; REPORT.md would come next.
    monkeypatch.setattr(reproduce, "write_report", killed)
    code, lines = run_cli(capsys, ["reproduce", "--quick", "--out", str(out)])
    assert code == 130 and len(lines) == 1 and "stopped by Ctrl-C" in lines[0], lines
    assert (out / "metrics.json").read_text() == '{"from": "the old run"}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R"]  # no partial folder left


def _sigterm_caught() -> bool:
    """Whether this process has a handler for SIGTERM (Linux: /proc/self/status)."""
    import signal

    mask = next(line for line in open("/proc/self/status") if line.startswith("SigCgt"))
    return bool(int(mask.split()[1], 16) >> (signal.SIGTERM - 1) & 1)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc (Linux)")
def test_rendering_leaves_sigterm_to_the_process():
    """SDL (pygame.init) installs its own SIGTERM handler, which only queues a quit event:
    a process that had rendered a frame then ignored SIGTERM."""
    import subprocess
    import sys

    code = (
        "import aimem_marl, tests.test_robustness as t\n"
        "env = aimem_marl.parallel_env(render_mode='rgb_array'); env.reset(seed=0)\n"
        "before = t._sigterm_caught(); env.render(); print(before, t._sigterm_caught())\n"
    )
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    env.pop("SDL_NO_SIGNAL_HANDLERS", None)
    root = Path(__file__).resolve().parent.parent
    run = subprocess.run(
        [sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["False", "False"]


@pytest.mark.skipif(
    not Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists(),
    reason="finds the workers through /proc/PID/task/PID/children (Linux)",
)
def test_sigterm_stops_reproduce_at_once_and_leaves_no_folder(tmp_path):
    """SIGTERM in the middle of the sensitivity rows (its process pool running, after Fig. 7's
    GIFs were rendered): exit 128 + 15 within seconds, one line, nothing written, no worker
    left; the whole run takes ~30 s."""
    import signal
    import subprocess
    import sys

    out = tmp_path / "R"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    command = [sys.executable, "-m", "experiments.cli", "reproduce", "--out", str(out)]
    root = Path(__file__).resolve().parent.parent
    process = subprocess.Popen(command, cwd=root, env=env, stderr=subprocess.PIPE, text=True)
    children = Path(f"/proc/{process.pid}/task/{process.pid}/children")
    deadline = time.monotonic() + 120
    while not children.read_text().split():  # the pool's workers: the rows have begun
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    # Past the pool's start: a signal handled inside an at-fork hook (or a __del__) raises
    # where Python prints and ignores exceptions, as it does with Ctrl-C's.
    time.sleep(1.0)
    workers = [int(pid) for pid in children.read_text().split()]
    assert workers and process.poll() is None
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)  # bounds the stop; no timed assert
    assert process.returncode == 128 + signal.SIGTERM, stderr
    assert stderr.strip().splitlines()[-1] == "aimem reproduce: stopped by SIGTERM"
    assert list(tmp_path.iterdir()) == []  # neither R nor a .R.partial-* sibling
    for pid in workers:
        for _ in range(100):
            if not Path(f"/proc/{pid}").exists():
                break
            time.sleep(0.1)
        assert not Path(f"/proc/{pid}").exists(), f"worker {pid} outlived the run"


@pytest.mark.skipif(
    not Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists(),
    reason="finds the workers through /proc/PID/task/PID/children (Linux)",
)
def test_a_pool_whose_parent_is_killed_outright_leaves_no_worker(tmp_path):
    """SIGKILL of a process running ablations.run_study's pool (forked workers, which hold
    each other's pipe ends and would wait forever): its workers die with it."""
    import signal
    import subprocess
    import sys

    code = (
        "from experiments import ablations\n"
        "rows = ablations.ABLATIONS[:4]\n"
        "tasks = ablations.tasks_for('ablations', rows, ['cardinal'], 20, 0, 0)\n"
        "ablations.run_study(tasks, workers=2)\n"
    )
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    process = subprocess.Popen([sys.executable, "-c", code], cwd=root, env=env)
    children = Path(f"/proc/{process.pid}/task/{process.pid}/children")
    deadline = time.monotonic() + 120
    while len(children.read_text().split()) < 2:  # both workers started
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    workers = [int(pid) for pid in children.read_text().split()]
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=60)
    for pid in workers:
        for _ in range(300):  # bounds the wait; no timed assert
            if not Path(f"/proc/{pid}").exists():
                break
            time.sleep(0.1)
        assert not Path(f"/proc/{pid}").exists(), f"worker {pid} outlived its killed parent"


@pytest.mark.parametrize("command", ["reproduce", "sweep SPEC", "study"])
def test_more_workers_than_the_machine_can_use_are_refused_naming_the_bound(
    capsys, tmp_path, command
):
    from experiments.common import WORKERS_PER_CORE

    top = WORKERS_PER_CORE * (os.cpu_count() or 1)
    spec = tmp_path / "s.toml"
    spec.write_text('name = "s"\nseeds = 1\n[fixed]\ncontroller = "random"\nepisodes = 1\n')
    argv = command.replace("SPEC", str(spec))
    assert_one_line_error(
        capsys,
        f"{argv} --out {tmp_path / 'R'} --workers {top + 1}",
        f"--workers: expected an integer in [1, {top}]",
    )
    assert not (tmp_path / "R").exists()


# -------------------------------------------------------- 5./6. one line, exit 2
def test_an_unknown_env_field_is_one_line(capsys, tmp_path):
    assert_one_line_error(
        capsys,
        f"evaluate --controller random --episodes 1 --out {tmp_path / 'e'} --env max_cycle=3",
        "--env: RodBearingConfig: unknown argument(s) ['max_cycle']",
    )


def test_out_that_is_a_file_or_under_one_is_one_line(capsys, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for out in (afile, afile / "sub"):
        assert_one_line_error(
            capsys, f"evaluate --controller random --episodes 1 --out {out}", "--out", "a file"
        )
        assert_one_line_error(
            capsys, f"train --algo ippo --total-steps 64 --out {out} --no-progress", "a file"
        )


def test_an_unwritable_out_is_found_before_any_episode(capsys, monkeypatch):
    from experiments import evaluate

    out = Path("/proc/aimem-unwritable/eval")
    if out.parent.exists():
        pytest.skip("/proc is not the kernel's here")

    def must_not_run(*_args, **_kwargs):
        raise AssertionError("episodes ran before the output folder was checked")

    monkeypatch.setattr(evaluate, "evaluate", must_not_run)
    assert_one_line_error(
        capsys, f"evaluate --controller random --episodes 3 --out {out}", "cannot write"
    )


def test_bench_with_zero_steps_is_one_line(capsys):
    assert_one_line_error(capsys, "bench env --steps 0", "--steps")
    assert_one_line_error(capsys, "bench soak --steps 0", "--steps")


def test_bench_soak_counts_no_violations_on_a_short_run(capsys):
    from experiments.soak import soak

    result = soak(900, seed=3, progress=False)
    assert result.steps == 900 and result.violations == 0
    assert 0 < result.max_rod_error < 0.01


def test_bench_soak_writes_its_report_where_asked(capsys, tmp_path):
    out = tmp_path / "soak"
    code, _ = run_cli(capsys, f"bench soak --steps 300 --seed 3 --out {out}")
    assert code == 0
    record = json.loads((out / "soak.json").read_text())
    assert record["steps"] == 300 and record["violations"] == {
        "nan": 0,
        "outside": 0,
        "rod_length": 0,
    }
    text = (out / "REPORT.md").read_text()
    assert "`aimem bench soak --steps 300 --seed 3 --out DIR`" in text
    assert "violations: NaN 0" in text and "## What this does not show" in text
    assert "below 1.0e-02 per step" in text  # the rule of three at 300 steps
    # Another run's folder is refused before anything runs.
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert_one_line_error(capsys, f"bench soak --steps 300 --out {other}", "not a bench folder")


def test_bench_soak_interrupted_while_writing_leaves_its_earlier_report_whole(
    capsys, tmp_path, monkeypatch
):
    # soak.json and REPORT.md go in as one set: never a new soak.json beside an old report.
    from experiments import soak

    out = tmp_path / "soak"
    assert run_cli(capsys, f"bench soak --steps 200 --out {out}")[0] == 0
    before = _files(out)

    def killed(*_args, **_kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(soak, "report", killed)  # soak.json of the new run is written by then
    code, lines = run_cli(capsys, f"bench soak --steps 300 --seed 7 --out {out}")
    assert code == 130 and "stopped by Ctrl-C" in lines[0], lines
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["soak"]


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("eval") / "oracle"
    assert cli.main(f"evaluate --controller oracle --episodes 6 --out {out}".split()) == 0
    return out


def _copy(evaluation: Path, tmp_path: Path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(evaluation, run)
    return run


@pytest.mark.parametrize(
    "damage, needles",
    [
        (lambda run: (run / "config.json").write_text("[1, 2]"), ("config.json", "JSON object")),
        (lambda run: (run / "config.json").write_text('{"kind": "evaluation"}'), ("'controller'",)),
        (lambda run: (run / "config.json").write_text("{not json"), ("config.json", "not valid")),
        (
            lambda run: (run / "episodes.csv").write_text("a,b\n1,2\n"),
            ("episodes.csv", "columns"),
        ),
        (
            # truncated: 3 of the 6 episodes, the last one cut mid-row
            lambda run: (run / "episodes.csv").write_text(
                "".join((run / "episodes.csv").read_text().splitlines(True)[:4])
            ),
            ("episodes.csv", "3 episodes", "says 6"),
        ),
        (
            lambda run: (run / "episodes.csv").write_text((run / "episodes.csv").read_text()[:-40]),
            ("episodes.csv", "truncated"),
        ),
        (
            lambda run: (run / "episodes.csv").write_text(
                (run / "episodes.csv").read_text().splitlines(True)[0]
            ),
            ("episodes.csv", "header only"),
        ),
        (lambda run: _edit_config(run, label=5), ("config.json", "label is 5")),
        (lambda run: _edit_config(run, controller=[1]), ("config.json", "controller is [1]")),
        (lambda run: _edit_config(run, controller="bogus"), ("'bogus'", "registry")),
        (lambda run: _edit_episodes(run, "steps", "-3"), ("episodes.csv", "steps", "range")),
        (lambda run: _edit_episodes(run, "path_length", "nan"), ("path_length", "range")),
        # config.json fields of the wrong type
        (lambda run: _edit_config(run, env="x"), ("config.json", "env is 'x'", "JSON object")),
        (lambda run: _edit_env(run, max_cycles="x"), ("config.json", "max_cycles", "'x'")),
        (lambda run: _edit_env(run, start=5), ("config.json", "start", "got 5")),
        (lambda run: _edit_config(run, stochastic="yes"), ("config.json", "stochastic", "'yes'")),
        (lambda run: _edit_config(run, label="a|b"), ("config.json", "label is 'a|b'", "'|'")),
        (lambda run: _edit_config(run, immune_overrides=[1]), ("immune_overrides", "object")),
        (lambda run: _edit_config(run, episodes=0), ("config.json", "episodes is 0", ">= 1")),
        (lambda run: _edit_config(run, seed=-1), ("config.json", "seed is -1", "[0, 2**63)")),
        # episodes.csv rows that evaluate cannot have written
        (lambda run: _edit_episodes(run, "phase", "tertiary"), ("line 3", "phase", "'tertiary'")),
        (lambda run: _edit_episodes(run, "start", "Q"), ("line 3", "column start", "'Q'")),
        (lambda run: _edit_episodes(run, "episode", "0"), ("line 3", "episode", "each once")),
        (lambda run: _edit_episodes(run, "path_efficiency", "5.0"), ("line 3", "path_efficiency")),
        (
            lambda run: (run / "episodes.csv").write_bytes(b"\xff\xfe" + b"x" * 40),
            ("episodes.csv", "not UTF-8"),
        ),
    ],
)
def test_compare_on_damaged_runs_is_one_line(capsys, evaluation, tmp_path, damage, needles):
    run = _copy(evaluation, tmp_path)
    damage(run)
    assert_one_line_error(capsys, f"compare {run} --out {tmp_path / 'cmp'} --reps 100", *needles)
    assert not (tmp_path / "cmp").exists()


def test_compare_reads_the_nan_path_efficiency_that_evaluate_writes(capsys, tmp_path):
    """A success from a start the oracle cannot solve has no path efficiency: evaluate writes
    nan, and compare (so the study's report) reads it back."""
    run = tmp_path / "obstacle"
    argv = (
        "evaluate --controller joint-immune --episodes 12 --env start=random "
        f"--env obstacles=[[1.0,1.0,0.5,0.5]] --out {run}"
    )
    assert run_cli(capsys, argv)[0] == 0
    import csv

    with open(run / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert any(r["path_efficiency"] == "nan" and r["success"] == "True" for r in rows)
    assert run_cli(capsys, f"compare {run} --out {tmp_path / 'c'} --reps 100")[0] == 0


def test_compare_refuses_a_training_run_whose_seed_is_negative(capsys, trained, tmp_path):
    run = _copy(trained, tmp_path)
    config = json.loads((run / "config.json").read_text())
    config["args"]["seed"] = -5
    (run / "config.json").write_text(json.dumps(config))
    assert_one_line_error(
        capsys, f"compare {run} --out {tmp_path / 'c'}", "args.seed is -5", "[0, 2**63)"
    )
    assert not (tmp_path / "c").exists()


def test_compare_reports_a_training_run_with_null_timings_as_na(capsys, trained, tmp_path):
    # A BenchMARL run timed at 0 s writes frames_per_s NaN, which JSON holds as null.
    run = _copy(trained, tmp_path)
    summary = json.loads((run / "summary.json").read_text())
    summary.update(wall_time_s=None, frames_per_s=None, env_steps=None)
    (run / "summary.json").write_text(json.dumps(summary))
    assert run_cli(capsys, f"compare {run} --out {tmp_path / 'c'} --reps 100")[0] == 0
    report = (tmp_path / "c" / "REPORT.md").read_text()
    header = "| training | seed | env steps | wall time (min) | frames/s |"
    lines = report.splitlines()
    row = lines[next(i for i, line in enumerate(lines) if line.startswith(header)) + 2]
    assert row.split(" | ")[2:5] == ["128", "n/a", "n/a"], row  # env steps from the curve


@pytest.mark.parametrize("value", ["Infinity", "NaN", "-1"])
def test_compare_refuses_a_sample_cost_that_is_not_a_finite_count(
    capsys, evaluation, tmp_path, value
):
    run = _copy(evaluation, tmp_path)
    text = (run / "summary.json").read_text()
    summary = json.loads(text)
    summary["sample_cost"] = 0
    (run / "summary.json").write_text(
        json.dumps(summary).replace('"sample_cost": 0', f'"sample_cost": {value}')
    )
    assert_one_line_error(
        capsys, f"compare {run} --out {tmp_path / 'c'} --reps 100", "sample_cost", ">= 0"
    )


def _edit_config(run: Path, **changes) -> None:
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, **changes}))


def _edit_env(run: Path, **changes) -> None:
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "env": {**config["env"], **changes}}))


def _edit_episodes(run: Path, column: str, value: str) -> None:
    import csv

    with open(run / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    rows[1][column] = value
    with open(run / "episodes.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def test_compare_refuses_a_run_given_twice(capsys, evaluation, tmp_path, monkeypatch):
    assert_one_line_error(
        capsys, f"compare {evaluation} {evaluation} --out {tmp_path / 'c'}", "given twice"
    )
    # The same folder, once relative and once absolute, is the same run.
    monkeypatch.chdir(evaluation.parent)
    assert_one_line_error(
        capsys, f"compare {evaluation.name} {evaluation} --out {tmp_path / 'c'}", "given twice"
    )


def test_compare_on_a_training_run_with_a_damaged_curve_is_one_line(capsys, trained, tmp_path):
    run = tmp_path / "train"
    shutil.copytree(trained, run)
    (run / "curve.csv").write_text("iteration,env_steps\n1,64\n")
    assert_one_line_error(capsys, f"compare {run} --out {tmp_path / 'c'}", "curve.csv", "phase")


def _edit_curve(run: Path, column: str, value: str) -> None:
    import csv

    with open(run / "curve.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    rows[-1][column] = value
    with open(run / "curve.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


@pytest.mark.parametrize(
    "damage, needles",
    [
        (lambda run: _edit_curve(run, "success_rate", "7.0"), ("success_rate", "[0, 1]")),
        (lambda run: _edit_curve(run, "env_steps", "-64"), ("env_steps", "whole number >= 0")),
        (lambda run: _edit_curve(run, "episodes", "2.5"), ("episodes", "whole number")),
        (lambda run: _edit_curve(run, "phase", "warmup"), ("phase", "'warmup'")),
        (lambda run: _edit_curve(run, "env_steps", "1"), ("env_steps", "never fall")),
        (lambda run: (run / "curve.csv").write_bytes(b"\xff" * 10), ("curve.csv", "not UTF-8")),
        (lambda run: _edit_config(run, label="a|b"), ("config.json", "label is 'a|b'")),
        (lambda run: _edit_config(run, args={"seed": 0}), ("config.json", "'args.algo'")),
        (
            lambda run: (run / "summary.json").write_text('{"wall_time_s": "long"}'),
            ("summary.json", "wall_time_s", "number"),
        ),
    ],
)
def test_compare_on_a_training_run_with_damaged_files_is_one_line_naming_them(
    capsys, trained, tmp_path, monkeypatch, damage, needles
):
    run = tmp_path / "train"
    shutil.copytree(trained, run)
    damage(run)
    before = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()}

    def must_not_run(*_args, **_kwargs):
        raise AssertionError("the held-out evaluation started before the refusal")

    monkeypatch.setattr("experiments.learning.heldout_curve", must_not_run)
    out = tmp_path / "p" / "q" / "c"
    assert_one_line_error(capsys, f"compare {run} --out {out}", *needles)
    assert not (tmp_path / "p").exists()  # no parent folders left behind
    assert {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


def test_compare_bounds_heldout_episodes_before_any_evaluation(
    capsys, trained, tmp_path, monkeypatch
):
    from experiments.compare import MAX_HELDOUT_EPISODES

    def must_not_run(*_args, **_kwargs):
        raise AssertionError("the held-out evaluation started")

    monkeypatch.setattr("experiments.learning.heldout_curve", must_not_run)
    for count in (MAX_HELDOUT_EPISODES + 1, 1_000_000_000):
        assert_one_line_error(
            capsys,
            f"compare {trained} --out {tmp_path / 'c'} --heldout-episodes {count}",
            "--heldout-episodes",
            str(MAX_HELDOUT_EPISODES),
        )
    assert sorted(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "rows, needle",
    [
        ("10240,step_1.pt,2,5,2.5,0\n", "0 <= successes <= episodes"),
        ("10240,step_1.pt,100,0,5.0,0\n", "success_rate = successes / episodes"),
        ("10240,step_1.pt,100,2.5,0.025,0\n", "whole counts"),
        ("10240,step_1.pt,2,1\n", "line 2 is cut short"),
        ("10240,step_1.pt,x,1,0.5,0\n", "line 2: not a number"),
    ],
)
def test_compare_on_a_damaged_heldout_cache_is_one_line(capsys, trained, tmp_path, rows, needle):
    run = tmp_path / "train"
    shutil.copytree(trained, run)
    shutil.rmtree(run / "checkpoints")  # the cache is all there is
    header = "env_steps,checkpoint,episodes,successes,success_rate,seed\n"
    (run / "heldout.csv").write_text(header + rows)
    assert_one_line_error(capsys, f"compare {run} --out {tmp_path / 'c'}", "heldout.csv", needle)


def _bad_checkpoints(trained: Path, folder: Path) -> dict[str, tuple[Path, str]]:
    good = trained / "checkpoints" / "final.pt"
    payload = torch.load(good, weights_only=True)
    digest = payload.pop("tensor_digest")  # the variants below are files without one
    made = {}

    def write(name: str, data: object, needle: str) -> None:
        path = folder / f"{name}.pt"
        torch.save(data, path)
        made[name] = (path, needle)

    empty = folder / "empty.pt"
    empty.write_bytes(b"")
    made["empty"] = (empty, "empty")
    truncated = folder / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:300])
    made["truncated"] = (truncated, "not a readable checkpoint (a damaged or truncated torch")
    text = folder / "text.pt"
    text.write_text("# not a checkpoint\n")
    made["text"] = (text, "not a checkpoint: not a torch file")
    write("missing", {k: v for k, v in payload.items() if k != "critic"}, "'critic'")
    shape = {**payload, "actor": {**payload["actor"], "head.bias": torch.zeros(7)}}
    write("shape", shape, "actor.head.bias has shape (7,)")
    nan = dict(payload["actor"])
    nan["head.weight"] = torch.full_like(nan["head.weight"], math.nan)
    write("nan", {**payload, "actor": nan}, "NaN")
    write("list", [1, 2, 3], "holds a list")
    # A weight changed under the digest saved with it, and bytes flipped inside a tensor of
    # the file itself (the zip stores them unchecked): both refused as damaged.
    rotted = dict(payload["actor"])
    rotted["head.bias"] = rotted["head.bias"] + 1e-3
    write("rotted", {**payload, "actor": rotted, "tensor_digest": digest}, "damaged")
    data = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as archive:
        member = max(
            (i for i in archive.infolist() if "/data/" in i.filename), key=lambda i: i.file_size
        )
    # The member's data follows its local header: 30 bytes, then its name and extra field.
    header = member.header_offset
    name_length = int.from_bytes(data[header + 26 : header + 28], "little")
    extra_length = int.from_bytes(data[header + 28 : header + 30], "little")
    start = header + 30 + name_length + extra_length
    for k in range(8):
        data[start + member.file_size // 2 + k] ^= 0xFF
    flipped = folder / "flipped.pt"
    flipped.write_bytes(bytes(data))
    made["flipped"] = (flipped, "damaged")
    return made


def test_malformed_checkpoints_are_one_line(capsys, trained, tmp_path):
    for name, (path, needle) in _bad_checkpoints(trained, tmp_path).items():
        with pytest.raises(ValueError) as caught:
            load_checkpoint(path)
        assert needle in str(caught.value) and "\n" not in str(caught.value), name
        assert_one_line_error(
            capsys,
            f"evaluate --controller ippo --checkpoint {path} --episodes 1 --out {tmp_path / 'e'}",
            str(path),
            needle,
        )


def test_a_checkpoint_for_a_controller_that_ignores_it_is_refused(capsys, trained, tmp_path):
    assert_one_line_error(
        capsys,
        f"evaluate --controller random --checkpoint {trained} --episodes 1 --out {tmp_path}/e",
        "--checkpoint",
        "takes no checkpoint",
    )


# ------------------------------------------------------------ 7. partial batched steps
@pytest.mark.parametrize(
    "kwargs, bad, needle",
    [
        ({}, 7, r"actions\[2, 1\] \(robot_1 of world 2\).*0..3"),
        ({}, -1, r"actions\[2, 1\]"),
        ({"action_type": "continuous"}, math.nan, r"actions\[2, 1\].*finite"),
        ({"action_type": "continuous"}, 0.9, r"actions\[2, 1\].*\[-0.5, 0.5\]"),
    ],
)
@pytest.mark.parametrize("vector", ["batched", "loop"])
def test_a_bad_action_for_one_world_steps_no_world(kwargs, bad, needle, vector):
    vec = vector_env(3, vector=vector, **kwargs)
    vec.reset(seed=0)
    continuous = bool(kwargs)
    actions = np.full((3, 2, 2), 0.1) if continuous else np.full((3, 2), FORWARD)
    *_, infos = vec.step(actions)
    before = vec.state().copy()
    good = actions.copy()
    actions[2, 1] = bad
    with pytest.raises(ValueError, match=needle):
        vec.step(actions)
    np.testing.assert_array_equal(vec.state(), before)
    *_, after = vec.step(good)  # the next step is each world's second
    assert (after["step"] == infos["step"] + 1).all()


# ------------------------------------------------------------------ 8. memory loader
def _memory_file(tmp_path: Path) -> Path:
    memory = HeteroAssociativeMemory(MemoryConfig())
    memory.memorize(np.array([1, -1, -1, -1, 1, -1, -1, -1], dtype=np.int8), 2)
    path = tmp_path / "memory.npz"
    memory.save(path)
    return path


def test_the_memory_loader_never_decompresses_arrays_it_does_not_need(tmp_path):
    path = _memory_file(tmp_path)
    padded = tmp_path / "padded.npz"
    with zipfile.ZipFile(path) as source, zipfile.ZipFile(padded, "w") as target:
        for info in source.infolist():
            target.writestr(info, source.read(info))
        buffer = __import__("io").BytesIO()
        np.save(buffer, np.zeros(25_000_000))  # 200 MB of zeros, a few hundred KB compressed
        target.writestr("junk.npy", buffer.getvalue(), compress_type=zipfile.ZIP_DEFLATED)
    del buffer
    assert padded.stat().st_size < 2_000_000
    tracemalloc.start()
    try:
        loaded = HeteroAssociativeMemory.load(padded)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 5_000_000, peak
    assert loaded.recall(np.array([1, -1, -1, -1, 1, -1, -1, -1], dtype=np.int8)) == 2


def test_the_memory_loader_refuses_a_declared_size_above_the_bound_before_allocating(tmp_path):
    path = _memory_file(tmp_path)
    bomb = tmp_path / "bomb.npz"
    header = np.lib.format.header_data_from_array_1_0(np.zeros((8, 4)))
    header["shape"] = (10**6, 10**6)  # 8 TB declared
    stream = __import__("io").BytesIO()
    np.lib.format.write_array_header_1_0(stream, header)
    with zipfile.ZipFile(path) as source, zipfile.ZipFile(bomb, "w") as target:
        for info in source.infolist():
            if info.filename != "W.npy":
                target.writestr(info, source.read(info))
        target.writestr("W.npy", stream.getvalue() + b"\0" * 64)
    tracemalloc.start()
    try:
        with pytest.raises(
            ValueError, match=rf"bomb.npz.*'W'.*more than the {MAX_FILE_ARRAY_BYTES}"
        ):
            HeteroAssociativeMemory.load(bomb)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 5_000_000


# -------------------------------------------------------------- 4. training interrupts
def test_a_stopped_training_run_saves_its_state_and_says_how_to_resume(tmp_path):
    args = Args(algo="ippo", total_steps=256, num_envs=2, num_steps=32, update_epochs=1)
    result = train(args, out_dir=tmp_path, progress=False, stop=lambda: True)
    assert result.interrupted and len(result.curve) == 1 and result.checkpoint is None
    assert result.state_path is not None and result.state_path.is_file()


def test_an_out_that_is_the_current_folder_or_above_is_refused_and_nothing_goes(
    capsys, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    keep = tmp_path / "keep.txt"
    keep.write_text("mine")
    for out in ("", ".", ".."):
        for argv in (
            "train --algo ippo --total-steps 64 --no-progress --overwrite --out",
            "evaluate --controller random --episodes 1 --overwrite --out",
            "demo --controller random --max-cycles 2 --overwrite --out",
        ):
            assert_one_line_error(capsys, [*argv.split(), out], "--out", "current folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]
    assert keep.read_text() == "mine"


def test_demo_refuses_another_run_s_folder_and_writes_whole_or_not_at_all(capsys, tmp_path):
    run = tmp_path / "eval"
    assert run_cli(capsys, f"evaluate --controller random --episodes 1 --out {run}")[0] == 0
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    assert_one_line_error(
        capsys, f"demo --controller random --max-cycles 2 --out {run}", "--overwrite"
    )
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before
    demo = tmp_path / "demo"
    assert run_cli(capsys, f"demo --controller random --max-cycles 2 --out {demo}")[0] == 0
    assert json.loads((demo / "config.json").read_text())["kind"] == "demo"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_bench_refuses_a_folder_it_did_not_write_before_measuring(capsys, tmp_path):
    run = tmp_path / "eval"
    assert run_cli(capsys, f"evaluate --controller random --episodes 1 --out {run}")[0] == 0
    report = (run / "REPORT.md").read_bytes()
    assert_one_line_error(
        capsys, f"bench env --steps 10 --repeats 1 --out {run}", "not a bench folder"
    )
    assert (run / "REPORT.md").read_bytes() == report


def test_bench_soak_refuses_another_run_s_report_and_the_benches_share_a_folder(capsys, tmp_path):
    run = tmp_path / "eval"
    assert run_cli(capsys, f"evaluate --controller random --episodes 1 --out {run}")[0] == 0
    report = (run / "REPORT.md").read_bytes()
    assert_one_line_error(capsys, f"bench soak --steps 10 --out {run}", "not a bench folder")
    assert (run / "REPORT.md").read_bytes() == report
    # A folder `bench learning` or `bench ranges` wrote takes `bench env`'s files (and the
    # reverse), but not `bench soak`'s REPORT.md, which would replace `bench env`'s.
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / "learning.json").write_text("{}")
    bench_soak = assert_one_line_error(capsys, f"bench soak --steps 10 --out {bench}", "soak.json")
    assert "not a bench folder" in bench_soak
    from experiments.bench import BENCH_MARKERS, check_bench_out

    check_bench_out(bench, BENCH_MARKERS)  # bench env, learning and ranges: accepted
    assert_one_line_error(capsys, f"bench env {bench} --steps 10", "takes no folders")
    assert_one_line_error(capsys, f"bench ranges {bench} {bench}/.", "given twice")


def test_compare_refuses_an_out_that_is_or_holds_a_run_it_reads(capsys, evaluation, tmp_path):
    runs = tmp_path / "runs"
    run = runs / "a"
    shutil.copytree(evaluation, run)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    for out in (run, runs):
        assert_one_line_error(
            capsys, f"compare {run} --out {out} --overwrite", f"--out {out}", "holds the run"
        )
    # Nor a folder inside a run, however deep (with or without --overwrite).
    for out in (run / "cmp", run / "deep" / "er"):
        for extra in ("", " --overwrite"):
            assert_one_line_error(
                capsys,
                f"compare {run} --out {out}{extra}",
                f"--out {out}",
                "lies inside the run",
                "outside every run",
            )
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before


def test_compare_refuses_an_unfinished_training_run(capsys, trained, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    (run / "summary.json").unlink()  # as a run stopped before its end leaves it
    assert_one_line_error(
        capsys, f"compare {run} --out {tmp_path / 'c'}", "unfinished training run", "--resume"
    )


def test_a_label_that_would_break_a_table_is_refused(capsys, tmp_path):
    for argv in (
        "evaluate --controller random --episodes 1",
        "train --algo ippo --total-steps 64 --no-progress",
    ):
        assert_one_line_error(
            capsys, [*argv.split(), "--label", "a|b", "--out", str(tmp_path / "x")], "--label"
        )
    assert not (tmp_path / "x").exists()


def test_a_sweep_dry_run_checks_what_the_run_would(capsys, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('seeds = 1\n[fixed]\nepisodes = 1\ncontroller = "random"\n')
    afile = tmp_path / "afile"
    afile.write_text("mine")
    for command in (f"sweep {spec}", "study"):  # study: the shipped spec
        assert_one_line_error(capsys, f"{command} --out {afile} --dry-run", "--out")
        assert_one_line_error(
            capsys, f"{command} --out {tmp_path / 'o'} --workers 0 --dry-run", "--workers"
        )
    assert afile.read_text() == "mine" and not (tmp_path / "o").exists()
    assert_one_line_error(capsys, f"sweep {tmp_path} --out {tmp_path / 'o'}", "a folder")
    spec.write_text('seeds = 1\n[fixed]\ncontroller = "random"\nenv.nofield = 1\n')
    assert_one_line_error(capsys, f"sweep {spec} --out {tmp_path / 'o'}", "episodes: required")


def test_an_unknown_command_is_one_line(capsys):
    capsys.readouterr()
    assert cli.main(["foo"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "invalid choice: 'foo'" in lines[0] and "aimem --help" in lines[0]
    assert captured.out == ""


def test_a_sweep_trial_whose_folder_is_gone_runs_again(capsys, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('seeds = 2\n[fixed]\nepisodes = 1\ncontroller = "random"\n')
    out = tmp_path / "sweep"
    assert run_cli(capsys, f"sweep {spec} --out {out} --no-progress")[0] == 0
    lines = (out / "results.jsonl").read_text().splitlines()
    lost = json.loads(lines[0])["key"]
    shutil.rmtree(out / "trials" / lost)
    code, err = run_cli(capsys, f"sweep {spec} --out {out} --no-progress")
    assert code == 0 and any("run again" in line for line in err)
    again = (out / "results.jsonl").read_text().splitlines()
    assert sorted(again) == sorted(lines) and (out / "trials" / lost).is_dir()


def test_a_file_the_system_refuses_is_one_line(capsys, tmp_path, monkeypatch):
    from experiments import evaluate

    def refused(*_args, **_kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / "locked"))

    monkeypatch.setattr(evaluate, "evaluate", refused)
    out = tmp_path / "e"
    assert_one_line_error(
        capsys, f"evaluate --controller random --episodes 1 --out {out}", "Permission denied"
    )
    assert sorted(tmp_path.iterdir()) == []  # the staged folder went with the error


@pytest.mark.parametrize(
    "argv, needle",
    [
        ("demo --seed -1", "--seed: expected an integer in [0, 2**63)"),
        ("demo --controller per-robot-shared --memory private", "--memory private: only with"),
        (
            "evaluate --controller joint-immune --episodes 1 --out e --immune coupling=1",
            "ImmuneConfig.coupling: acts between per-robot B-cells only",
        ),
        ("bench env --steps 10 --repeats 1 --train-envs 0", "--train-envs"),
        ("bench env --steps 10 --repeats 1 --train-frames -5", "--train-frames"),
        ("bench soak --seed -1", "--seed"),
        ("study --out s --seeds 100000000000000 --dry-run", "--seeds: expected an integer in"),
        ("compare . --out c --reps 0", "--reps"),
        ("evaluate --controller random --out e --episodes 1000000000000", "--episodes"),
        ("evaluate --controller random --out e --seed 99999999999999999999999", "--seed: "),
        ("train --algo mappo --out t --eval-episodes -1", "--eval-episodes"),
        ("train --algo mappo --out t --seed 99999999999999999999999", "Args.seed"),
        ("train --algo mappo --out t --vector loop --workers 2", "Args.workers"),
        ("train --algo mappo --out t --curriculum-env bogus", "--curriculum-env 'bogus'"),
        ("train --algo mappo --out t --curriculum-env grip_time=-1", "--curriculum-env: "),
        ("bench learning --out b /nonexistent-run", "/nonexistent-run: no config.json"),
    ],
)
def test_sizes_and_seeds_out_of_range_are_one_line_before_any_work(
    capsys, tmp_path, monkeypatch, argv, needle
):
    monkeypatch.chdir(tmp_path)
    assert_one_line_error(capsys, argv, needle)
    assert sorted(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "text, needle",
    [
        ("report = 5\n", "expected a [report] table"),  # placed first: a top-level key
        ("[report]\npairs = 5\n", "expected a list of [A, B]"),
        ("[report]\npears = []\n", "unknown key(s) ['pears']"),
        ('[report]\npairs = [["joint", "joint"]]\n', "compares a cell with itself"),
    ],
)
def test_a_study_spec_with_a_malformed_report_table_is_one_line(capsys, tmp_path, text, needle):
    from experiments.study import shipped_spec_text

    spec = tmp_path / "study.toml"
    base = shipped_spec_text().split("\n[report]")[0] + "\n"
    spec.write_text(text + base if text.startswith("report") else base + text)
    assert_one_line_error(capsys, f"study --spec {spec} --out {tmp_path / 's'} --dry-run", needle)


def test_a_sweep_or_resume_record_that_is_not_an_object_is_one_line(capsys, trained, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('seeds = 1\n[fixed]\nepisodes = 1\ncontroller = "random"\n')
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "sweep.json").write_text("[1]")
    assert_one_line_error(capsys, f"sweep {spec} --out {out}", "sweep.json", "JSON object")
    run = tmp_path / "train"
    shutil.copytree(trained, run)
    assert (run / "checkpoints" / "train_state.pt").is_file()  # a real state: config.json is read
    (run / "config.json").write_text("[1, 2]")
    assert_one_line_error(capsys, f"train --resume {run}", "config.json", "JSON object")


def test_train_resume_from_inside_its_own_folder_is_not_refused(
    capsys, trained, tmp_path, monkeypatch
):
    run = tmp_path / "train"
    shutil.copytree(trained, run)
    before = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()}
    monkeypatch.chdir(run)
    code, lines = run_cli(capsys, "train --resume . --no-progress")
    assert code == 0, lines
    assert {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


def test_compare_refuses_to_pool_runs_of_other_worlds_under_one_label(capsys, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_cli(capsys, f"evaluate --controller random --episodes 1 --out {a}")[0] == 0
    argv = f"evaluate --controller random --episodes 1 --seed 1 --env max_cycles=50 --out {b}"
    assert run_cli(capsys, argv)[0] == 0
    assert_one_line_error(capsys, f"compare {a} {b} --out {tmp_path / 'c'}", "env differs")
    argv = argv.replace("--out", "--label random-50 --overwrite --out")
    assert run_cli(capsys, argv)[0] == 0
    assert run_cli(capsys, f"compare {a} {b} --out {tmp_path / 'c'}")[0] == 0


def test_compare_refuses_to_pool_runs_of_other_settings_under_one_label(capsys, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    base = "evaluate --controller joint-immune --episodes 1"
    assert run_cli(capsys, f"{base} --out {a}")[0] == 0
    assert run_cli(capsys, f"{base} --seed 1 --immune memory.theta=0.5 --out {b}")[0] == 0
    assert_one_line_error(
        capsys, f"compare {a} {b} --out {tmp_path / 'c'}", "immune_overrides differs", "--label"
    )


@pytest.mark.parametrize(
    "command", ["sweep {spec} --out {out} --dry-run", "study --spec {spec} --out {out} --dry-run"]
)
def test_a_spec_that_is_not_utf8_is_one_line_naming_it(capsys, tmp_path, command):
    spec = tmp_path / "spec.toml"
    spec.write_bytes(b"seeds = 1\n# \xff\xfe\n")
    argv = command.format(spec=spec, out=tmp_path / "o")
    assert_one_line_error(capsys, argv, str(spec), "not UTF-8")


def test_a_refused_command_leaves_no_parent_folders_of_its_out(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert_one_line_error(capsys, "reproduce --quick --out a/b/c --immune bogus=1", "--immune")
    assert_one_line_error(capsys, "reproduce --seeds 0", "--seeds")  # default --out runs/...
    assert sorted(tmp_path.iterdir()) == []


def test_staged_run_folder_removes_only_the_parents_it_created(tmp_path):
    from experiments.common import staged_run_folder

    (tmp_path / "kept").mkdir()
    out = tmp_path / "kept" / "new" / "deeper" / "run"
    with (
        pytest.raises(RuntimeError, match="refused inside the run"),
        staged_run_folder(out, "evaluation", {}) as folder,
    ):
        (folder / "x.txt").write_text("partial")
        raise RuntimeError("refused inside the run")
    assert sorted(tmp_path.iterdir()) == [tmp_path / "kept"]
    assert list((tmp_path / "kept").iterdir()) == []
    # A parent that something else wrote into meanwhile stays, with what it holds.
    with (
        pytest.raises(RuntimeError, match="refused by the test"),
        staged_run_folder(out, "evaluation", {}) as folder,
    ):
        (tmp_path / "kept" / "new" / "theirs.txt").write_text("theirs")
        raise RuntimeError("refused by the test")
    assert sorted(p.name for p in (tmp_path / "kept" / "new").iterdir()) == ["theirs.txt"]
    # On success the parents stay, holding the run.
    with staged_run_folder(out, "evaluation", {}) as folder:
        (folder / "config.json").write_text("{}")
    assert (out / "config.json").is_file()


def test_an_interrupt_between_the_two_renames_puts_the_old_folder_back(tmp_path, monkeypatch):
    from experiments import common

    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text("{}")
    (out / "old.txt").write_text("the old run")
    real, calls = os.replace, []

    def interrupted(source, target):
        calls.append((Path(source).name, Path(target).name))
        if len(calls) == 2:  # the old folder is set aside; the new one not yet in place
            raise KeyboardInterrupt
        real(source, target)

    monkeypatch.setattr(common.os, "replace", interrupted)
    staged = common.staged_run_folder(out, "evaluation", {}, overwrite=True)
    with pytest.raises(KeyboardInterrupt), staged as f:
        (f / "config.json").write_text("{}")
        (f / "new.txt").write_text("the new run")
    assert calls[0][0] == "run" and calls[1][1] == "run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert (out / "old.txt").read_text() == "the old run" and not (out / "new.txt").exists()


def test_updated_folder_writes_its_files_as_one_set_and_keeps_the_rest(tmp_path):
    from experiments.common import updated_folder

    out = tmp_path / "bench"
    (out / "sub").mkdir(parents=True)
    (out / "a.json").write_text("old a")
    (out / "b.md").write_text("old b")
    (out / "kept.json").write_text("kept")
    (out / "sub" / "deep.txt").write_text("deep")
    os.symlink("kept.json", out / "link")
    out.chmod(0o750)
    with pytest.raises(RuntimeError, match="stopped before b.md"), updated_folder(out) as folder:
        (folder / "a.json").unlink()
        (folder / "a.json").write_text("new a")
        raise RuntimeError("stopped before b.md")
    assert (out / "a.json").read_text() == "old a" and (out / "b.md").read_text() == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bench"]
    with updated_folder(out) as folder:
        for name in ("a.json", "b.md"):
            (folder / name).unlink()
            (folder / name).write_text(f"new {name[0]}")
    assert (out / "a.json").read_text() == "new a" and (out / "b.md").read_text() == "new b"
    assert (out / "kept.json").read_text() == "kept"
    assert (out / "sub" / "deep.txt").read_text() == "deep"
    assert os.readlink(out / "link") == "kept.json"
    assert (out.stat().st_mode & 0o777) == 0o750
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bench"]
    # An absent folder is made, with its parents.
    with updated_folder(tmp_path / "new" / "bench") as folder:
        (folder / "a.json").write_text("a")
    assert (tmp_path / "new" / "bench" / "a.json").read_text() == "a"


def test_siblings_a_killed_command_left_are_named_and_kept(tmp_path, capsys):
    # A SIGKILL leaves a hidden .NAME.partial-* (a write cut short) or .NAME.old-* (what the
    # folder held, set aside); the next command into that folder names each, removes none.
    from experiments.common import claim_run_folder, updated_folder

    out = tmp_path / "run"
    left = [tmp_path / ".run.partial-k1", tmp_path / ".run.old-k2"]
    for path in left:
        path.mkdir()
    (tmp_path / ".other.partial-k3").mkdir()  # another folder's: not named
    with updated_folder(out) as folder:
        (folder / "a.json").write_text("a")
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2, err
    assert err[0].startswith(f"note: {left[0]} beside {out} was left by a command that stopped")
    assert "write cut short" in err[0] and "set aside" in err[1] and str(left[1]) in err[1]
    claim_run_folder(tmp_path / "train", "train", {})
    assert capsys.readouterr().err == ""
    assert all(path.is_dir() for path in left)


def test_a_sweep_killed_between_its_two_first_files_runs_when_given_again(tmp_path, capsys):
    # sweep.json is written first: a folder with it alone is this sweep's, and its spec.toml
    # comes when the sweep is given again.
    from experiments import sweep

    spec = tmp_path / "spec.toml"
    spec.write_text('seeds = 1\n[fixed]\nepisodes = 1\ncontroller = "random"\n')
    out = tmp_path / "out"
    real = sweep.atomic_write_text

    def killed(path, text):
        if Path(path).name == "spec.toml":
            raise KeyboardInterrupt
        return real(path, text)

    sweep.atomic_write_text = killed
    try:
        code, _ = run_cli(capsys, f"sweep {spec} --out {out}")
    finally:
        sweep.atomic_write_text = real
    assert code == 130 and sorted(p.name for p in out.iterdir()) == ["sweep.json"]
    assert run_cli(capsys, f"sweep {spec} --out {out}")[0] == 0
    assert (out / "spec.toml").read_text() == spec.read_text()
    assert len((out / "results.jsonl").read_text().splitlines()) == 1


def test_json_lines_and_a_heldout_cache_that_are_not_utf8_are_refused_naming_them(tmp_path):
    from experiments.common import read_json, read_jsonl
    from experiments.learning import heldout_curve, read_heldout

    lines = tmp_path / "results.jsonl"
    lines.write_bytes(b'{"key": "a"}\n{"key": "caf\xe9"}\n')
    with pytest.raises(ValueError, match=r"results.jsonl: line 2: not UTF-8 \(byte 0xe9\)"):
        read_jsonl(lines)
    cache = tmp_path / "heldout.csv"
    cache.write_bytes("env_steps,checkpoint\n0,caf\u00e9.pt\n".encode("latin-1"))
    with pytest.raises(ValueError, match=r"heldout.csv: not UTF-8 \(byte 0xe9\)"):
        read_heldout(cache)
    (tmp_path / "summary.json").mkdir()
    with pytest.raises(ValueError, match=r"summary.json: not a file"):
        read_json(tmp_path / "summary.json")
    # A folder where the cache goes is refused before any checkpoint is evaluated.
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text('{"args": {"seed": 0}}')
    (run / "checkpoints" / "step_000000064.pt").write_bytes(b"not read")
    (run / "heldout.csv").mkdir()
    with pytest.raises(ValueError, match=r"heldout.csv: not a file"):
        heldout_curve(run)


def test_an_appended_line_is_whole_after_a_short_write_and_absent_after_a_failed_one(
    tmp_path, monkeypatch
):
    from experiments import common

    path = tmp_path / "results.jsonl"
    common.append_jsonl(path, {"key": "a"})
    real = os.write

    def short(fd, data):  # the kernel may write less than it is given
        return real(fd, bytes(data[:3]))

    monkeypatch.setattr(common.os, "write", short)
    common.append_jsonl(path, {"key": "b", "value": 1})
    assert common.read_jsonl(path) == [{"key": "a"}, {"key": "b", "value": 1}]
    calls = []

    def full(fd, data):  # a disk that fills up after the first bytes of the line
        calls.append(len(data))
        if len(calls) > 1:
            raise OSError(28, "No space left on device")
        return real(fd, bytes(data[:5]))

    monkeypatch.setattr(common.os, "write", full)
    with pytest.raises(OSError, match="No space"):
        common.append_jsonl(path, {"key": "c"})
    monkeypatch.setattr(common.os, "write", real)
    common.append_jsonl(path, {"key": "d"})
    assert [r["key"] for r in common.read_jsonl(path)] == ["a", "b", "d"]


def test_a_csv_that_is_not_utf8_is_refused_naming_it(tmp_path):
    from experiments.common import read_csv_rows

    path = tmp_path / "episodes.csv"
    path.write_bytes(b"a,b\n1,\xff\n")
    with pytest.raises(ValueError, match=r"episodes\.csv: not UTF-8 \(byte 0xff\)"):
        read_csv_rows(path, ("a", "b"))


@pytest.mark.parametrize(
    "argv, flag",
    [
        ("train --algo mappo --total-steps -5 --out OUT", "--total-steps: "),
        ("train --algo mappo --total-steps 100 --env nosuch=1 --out OUT", "--env: "),
        ("evaluate --controller oracle --env nosuch=1 --out OUT", "--env: "),
        ("demo --start Q --out OUT", "--start: "),
        ("compare MISSING --out OUT", "MISSING: does not exist"),
    ],
)
def test_a_bad_flag_value_is_named_by_its_flag(capsys, tmp_path, argv, flag):
    """The error starts from the flag the user typed, not from the config class it feeds."""
    argv = argv.replace("OUT", str(tmp_path / "out")).replace("MISSING", str(tmp_path / "no"))
    line = assert_one_line_error(capsys, argv, flag.replace("MISSING", str(tmp_path / "no")))
    assert line.split("error: ", 1)[1].startswith(flag.replace("MISSING", str(tmp_path / "no")))
    assert not (tmp_path / "out").exists()


def test_compare_refuses_two_runs_of_one_seed_under_one_label(capsys, tmp_path):
    """Two folders of seed 0 would count as two seeds of the row."""
    for name in ("a", "b"):
        argv = f"evaluate --controller oracle --episodes 2 --seed 0 --out {tmp_path / name}"
        assert cli.main(argv.split()) == 0
    capsys.readouterr()
    assert_one_line_error(
        capsys,
        f"compare {tmp_path / 'a'} {tmp_path / 'b'} --out {tmp_path / 'cmp'}",
        "seed 0 of 'oracle' again",
        "give each seed of a label once",
    )
    assert not (tmp_path / "cmp").exists()


# ------------------------------------------------ a bad argument is named before the folder
def test_reproduce_names_a_bad_argument_not_the_out_folder_of_another_run(capsys, tmp_path):
    out = tmp_path / "R"
    out.mkdir()
    (out / "config.json").write_text('{"kind": "reproduce", "seed": 5}')
    before = sorted(p.name for p in out.iterdir())
    assert_one_line_error(
        capsys, f"reproduce --quick --out {out} --immune zzz=1", "--immune", "zzz"
    )
    assert_one_line_error(capsys, f"reproduce --quick --out {out} --workers 0", "--workers")
    assert sorted(p.name for p in out.iterdir()) == before


@pytest.mark.parametrize(
    "argv",
    [
        "reproduce --quick --seed {big} --out {out}",
        "demo --seed {big} --out {out}",
        "compare {out} --seed {big} --out {out}2",
        "evaluate --controller random --seed {big} --out {out}",
    ],
)
def test_every_command_takes_seeds_in_the_same_range(capsys, tmp_path, argv):
    out = tmp_path / "o"
    line = assert_one_line_error(
        capsys, argv.format(big=2**63, out=out), "--seed: expected an integer in [0, 2**63)"
    )
    assert str(2**63) in line
    assert not out.exists() and not (tmp_path / "o2").exists()


def test_a_sweep_seed_outside_the_range_is_refused(capsys, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(f'seeds = [{2**63}]\n[fixed]\nepisodes = 1\ncontroller = "random"')
    assert_one_line_error(
        capsys, f"sweep {spec} --out {tmp_path / 'o'}", "seeds: expected", "[0, 2**63)"
    )
    assert not (tmp_path / "o").exists()


def test_a_run_folder_whose_config_is_not_json_is_named_as_a_checkpoint(capsys, tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text("{not json")
    (run / "checkpoints" / "policy.pt").write_bytes(b"")
    for checkpoint in (run, run / "checkpoints" / "policy.pt"):
        assert_one_line_error(
            capsys,
            f"evaluate --controller benchmarl --checkpoint {checkpoint} --out {tmp_path / 'e'}",
            f"{run / 'config.json'}: not JSON",
        )
    # A folder with no run of either trainer: what was looked for, and why there.
    (run / "config.json").write_text("{}")
    argv = f"evaluate --controller mappo --checkpoint {run} --out {tmp_path / 'e'}"
    found = f"checkpoint not found: {run / 'checkpoints' / 'final.pt'}"
    assert_one_line_error(capsys, argv, found, "does not name the benchmarl trainer")
    (run / "config.json").unlink()
    line = assert_one_line_error(capsys, argv, found, "has no config.json")
    assert "benchmarl" not in line
    assert not (tmp_path / "e").exists()


def test_study_names_a_spec_that_is_a_folder(capsys, tmp_path):
    assert_one_line_error(
        capsys, f"study --spec {tmp_path} --out {tmp_path / 'o'}", "a folder; expected a TOML"
    )


def test_train_into_the_current_folder_is_refused_without_a_hint_to_overwrite(
    capsys, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.txt").write_text("kept")
    line = assert_one_line_error(
        capsys, "train --algo mappo --total-steps 64 --out .", "the current folder"
    )
    assert "--overwrite" not in line
    assert (tmp_path / "mine.txt").read_text() == "kept"


def test_a_run_in_the_current_folder_is_pointed_to_resume_not_overwrite(
    capsys, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    argv = "train --algo mappo --total-steps 64 --num-steps 32 --eval-episodes 0 --out ."
    assert cli.main(argv.split()) == 0
    line = assert_one_line_error(capsys, argv, "holds this training run already", "--resume .")
    assert "--overwrite" not in line


def test_a_refused_training_leaves_its_out_folder_untouched_to_the_timestamp(capsys, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "theirs.txt").write_text("theirs")
    os.utime(out, ns=(1_000_000_000_000_000_000, 1_000_000_000_000_000_000))
    assert_one_line_error(capsys, f"train --algo mappo --total-steps 64 --out {out}", "--out")
    assert out.stat().st_mtime_ns == 1_000_000_000_000_000_000  # (reading it sets atime)
    assert [p.name for p in out.iterdir()] == ["theirs.txt"]


def test_bench_with_nothing_given_names_what_it_takes(capsys):
    with pytest.raises(SystemExit) as stopped:
        cli.main(["bench"])
    assert stopped.value.code == 2
    [line] = capsys.readouterr().err.splitlines()
    from experiments.bench import BENCHES

    assert f"the following arguments are required: {{{','.join(BENCHES)}}}" in line
    assert "FOLDER" not in line and "runs" not in line
