"""Annotated GIF frames, a failed demo that says why, a run that ends inside its curriculum."""

import json

import imageio.v3 as iio
import numpy as np

import aimem_marl
from aimem_marl.render import annotate, behaviour_text, frame_caption
from controllers.reference import OracleController
from experiments.common import run_episode


def test_frame_caption_names_controller_step_distance_and_behaviours():
    lines = frame_caption("joint controller, primary response", 4, 1.23456, {"a": 2, "b": 2})
    assert lines == [
        "joint controller, primary response",
        "step 4   D = 1.235 m",
        "both robots: A3 forward",
    ]
    lines = frame_caption("t", 5, 0.3, {"robot_0": 0, "robot_1": 1}, outcome="rod dropped")
    assert lines[1].endswith("rod dropped")
    assert lines[2] == "robot_0: A1 turn left, robot_1: A2 turn right"
    assert frame_caption("t", 0, 2.2, None)[2] == "start"
    assert behaviour_text(np.array([0.1, -0.2])) == "wheels (+0.10, -0.20) m/s"


def test_annotate_adds_a_band_above_the_whole_frame():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, size=(480, 400, 3), dtype=np.uint8)
    out = annotate(frame, ["title", "step 1"])
    band = out.shape[0] - frame.shape[0]
    assert out.dtype == np.uint8 and out.shape[1:] == frame.shape[1:] and 0 < band < 60
    assert np.array_equal(out[band:], frame)  # the arena, every pixel, below the band
    assert (out[:band] != 255).any()  # the text


def test_run_episode_captions_every_frame():
    env = aimem_marl.parallel_env(render_mode="rgb_array", start="N", max_cycles=40)
    plain, frames = run_episode(env, OracleController(env), seed=0, record=True)
    captioned, annotated = run_episode(
        env, OracleController(env), seed=0, record=True, title="oracle controller"
    )
    assert plain.summary() == captioned.summary()
    assert len(frames) == len(annotated) == plain.steps + 1
    for a, b in zip(frames, annotated, strict=True):
        band = b.shape[0] - a.shape[0]
        assert band > 0 and np.array_equal(a, b[band:])


def test_demo_says_why_its_episode_failed(tmp_path, capsys):
    from experiments.cli import main

    argv = ["demo", "--controller", "per-robot", "--memory", "shared", "--out", str(tmp_path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "failed: rod dropped at step 3: the robots disagreed" in out
    assert "--seeding common" in out
    metrics = json.loads((tmp_path / "per-robot-shared_metrics.json").read_text())
    assert metrics["primary"]["failure"].startswith("rod dropped at step 3")
    assert metrics["primary"]["disagreement_steps"]
    gif = iio.imread(tmp_path / "per-robot-shared_primary.gif", index=None)
    assert len(gif) == metrics["primary"]["steps"] + 1


def test_training_that_ends_inside_the_curriculum_says_so(tmp_path, capsys):
    from experiments.cli import main

    out = tmp_path / "run"
    argv = ["train", "--algo", "mappo", "--out", str(out), "--total-steps", "256"]
    argv += ["--num-envs", "2", "--num-steps", "128", "--update-epochs", "1"]
    argv += ["--eval-episodes", "1", "--no-progress", "--label", "tiny"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "every training step (256 frames) was inside the curriculum" in printed
    report = (out / "REPORT.md").read_text()
    assert report.startswith("# tiny training")
    assert "inside the curriculum" in report and "shaded on the curve" in report
    assert json.loads((out / "config.json").read_text())["label"] == "tiny"
