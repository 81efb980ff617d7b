"""``aimem bench env`` runs end to end and writes its figures (no timing is asserted)."""

import json
import re
from pathlib import Path

import pytest

from experiments.cli import main


@pytest.mark.slow
def test_bench_env_writes_every_figure(tmp_path, capsys):
    out = tmp_path / "bench"
    args = ["bench", "env", "--steps", "200", "--repeats", "1", "--train-frames", "1"]
    assert main([*args, "--train-envs", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "env step time / floor" in printed and "MAPPO training" in printed
    results = json.loads((out / "bench.json").read_text())
    assert set(results["batched"]) == {str(n) for n in (1, 2, 4, 8, 16, 32, 64, 128, 256)}
    assert results["training"]["loop"] > 0 and results["training"]["batched"] > 0
    assert results["training"]["batched_one_process"] > 0
    shares = results["training"]["env_share"]
    assert set(shares) == {"loop", "batched_one_process", "batched"}
    assert all(0.0 < share < 1.0 for share in shares.values()), shares
    assert results["training"]["ratio_bound"] > 0
    assert results["training"]["batched_torch_threads"]["rate"] > 0
    assert results["training"]["batched_serial_update"] > 0
    if results["cores"] > 1:  # N = 32 and up fill more than one space: sharded too
        assert set(results["batched_sharded"]) == {str(n) for n in (32, 64, 128, 256)}
        assert re.search(
            r"\| batched env, N = 64, \d+ processes \|", (out / "REPORT.md").read_text()
        )
        concurrent = results["concurrent_physics"]
        assert len(concurrent["together"]) == concurrent["processes"] == results["cores"]
        assert concurrent["alone"] > 0 and min(concurrent["together"]) > 0
        assert "processes at once |" in (out / "REPORT.md").read_text()
        budget = results["target_budget"]
        assert budget["ratio"] == 4.5 and budget["step_ms"] > 0 and budget["physics_ms"] > 0
        assert "| a step of N = 64 at 4.5x the single env |" in (out / "REPORT.md").read_text()
        assert results["batched_physics"]["with_io"] > 0
        # The least step is the physics of all processes times what the commands and the
        # bulk read add in one (exactly as computed from the run's own rates; a bound on the
        # rates themselves would depend on how busy the machine was).
        physics = results["batched_physics"]
        least = budget["physics_ms"] * physics["rate"] / physics["with_io"]
        assert results["least_step"]["least_ms"] == pytest.approx(least, rel=1e-12)
        row = r"\| the same physics with its commands and bulk read, \d+ processes at once \|"
        assert re.search(row, (out / "REPORT.md").read_text())
    assert results["floor_end"] > 0
    assert results["env_physics"] > 0
    assert (
        "| the env's own physics alone (its run's `cpSpaceStep` calls"
        in (out / "REPORT.md").read_text()
    )
    assert "| the single env in the rounds of those rows |" in (out / "REPORT.md").read_text()
    assert "| floor again, at the end of the run |" in (out / "REPORT.md").read_text()
    assert (
        "| the machine's load, by the rules for a reported run | |"
        in (out / "REPORT.md").read_text()
    )
    assert "the machine's load           : " in printed
    assert results["recall"]["probes"] == 1_000_000
    from aimem_marl import libm

    assert results["cpu"]["numpy_trig_is_libm"] == libm.NUMPY_TRIG_IS_LIBM
    assert results["cpu"]["torch_capability"] in (out / "REPORT.md").read_text()
    assert (out / "batched.png").stat().st_size > 0
    assert "| batched env, N = 64 |" in (out / "REPORT.md").read_text()
    assert "| the batched env's own work, N = 64, one process |" in (out / "REPORT.md").read_text()


def test_the_timed_physics_counts_every_substep_and_changes_no_result():
    """The env's run inside ``timed_physics`` plays as outside it, bit for bit, with each of
    its 10 substeps a step through the timed call; the library is the real one afterwards,
    after an error inside too."""
    import numpy as np

    import aimem_marl
    from aimem_marl import physics
    from experiments import bench

    def play():
        env = aimem_marl.parallel_env(start="random", max_cycles=40)
        env.reset(seed=3)
        states = []
        for a in np.random.default_rng(3).integers(0, 4, 120):
            env.step({"robot_0": int(a), "robot_1": int(a)})
            states.append(env.state())
            if not env.agents:
                env.reset()
        return np.array(states)

    real = physics._lib
    untimed = play()
    with bench.timed_physics() as timed:
        assert physics._lib is timed
        inside = play()
    assert physics._lib is real
    np.testing.assert_array_equal(inside, untimed)
    assert timed.calls == 120 * 10 and timed.seconds > 0.0
    with pytest.raises(RuntimeError, match="inside"), bench.timed_physics():
        raise RuntimeError("inside")
    assert physics._lib is real


def test_the_env_physics_rate_is_its_steps_over_the_timed_seconds_less_the_clock(monkeypatch):
    """With a fake clock that moves 1 us a reading and a step that costs it 5 us, the
    physics of 30 env steps (300 substeps) takes 300 x 6 us on the clock, 300 x 1 us of it
    the clock's own (an empty interval): 30 / 1.5 ms."""
    import types

    from experiments import bench

    now = [0.0]

    def clock():
        now[0] += 1e-6
        return now[0]

    class SlowLib:
        def __init__(self, lib):
            self._lib = lib

        def cpSpaceStep(self, handle, dt):
            now[0] += 5e-6
            self._lib.cpSpaceStep(handle, dt)

        def __getattr__(self, name):
            return getattr(self._lib, name)

    real_init = bench._TimedChipmunk.__init__

    def init(self, lib):
        real_init(self, SlowLib(lib))

    monkeypatch.setattr(bench, "time", types.SimpleNamespace(perf_counter=clock))
    monkeypatch.setattr(bench._TimedChipmunk, "__init__", init)
    monkeypatch.setattr(bench, "env_rate", lambda steps, seed: _play_env(steps, seed))
    assert bench.env_physics_rate(30, 0) == pytest.approx(30 / (300 * 5e-6))


def _play_env(steps, seed):
    import aimem_marl

    env = aimem_marl.parallel_env(start="random", max_cycles=10**9)
    env.reset(seed=seed)
    for _ in range(steps):
        env.step({"robot_0": 2, "robot_1": 2})
        if not env.agents:
            env.reset()
    return 0.0


def test_the_batched_envs_own_work_is_its_step_less_its_physics():
    from experiments.bench import own_work

    # 64 worlds at 32,000 env-steps/s: 2 ms a step; their physics alone at 48,000: 1.333 ms.
    ms, share = own_work(32_000.0, 48_000.0, 64)
    assert ms == pytest.approx(2.0 - 4.0 / 3.0) and share == pytest.approx(1.0 / 3.0)


def test_the_targets_budget_is_its_step_less_the_physics_of_all_processes():
    from experiments.bench import budget_at, ceiling

    # Two processes at once sum to 1.95x one alone, and one alone is 2.5x the single env:
    # the ceiling is 4.875x, whatever the rates in between rounds.
    physics = {"rate": 50_000.0, "single": 20_000.0}
    assert ceiling(physics, {"alone": 40_000.0, "together": [39_000.0, 39_000.0]}) == (
        pytest.approx(1.95 * 2.5)
    )
    # 4.5x a single env at 20,000 steps/s is 90,000 env-steps/s: 64 worlds in 0.7111 ms. Their
    # physics at 4.8x (96,000 env-steps/s) takes 0.6667 ms, and the batched env at 48,000
    # takes 1.3333 ms a step, 0.6667 ms of it beside the physics.
    budget = budget_at(4.5, 20_000.0, 4.8, 48_000.0, 64)
    assert budget["step_ms"] == pytest.approx(64_000.0 / 90_000.0)
    assert budget["physics_ms"] == pytest.approx(64_000.0 / 96_000.0)
    assert budget["left_ms"] == pytest.approx(64_000.0 / 90_000.0 - 64_000.0 / 96_000.0)
    assert budget["now_ms"] == pytest.approx(64_000.0 / 48_000.0 - 64_000.0 / 96_000.0)
    assert budget["ratio"] == 4.5


def test_the_least_step_is_the_physics_of_all_processes_with_its_commands_and_reads():
    from experiments.bench import budget_at, least_step

    # The physics alone at 50,000 env-steps/s, with its commands and bulk read at 44,000: those
    # make its time 50/44 = 1.136x. The 0.6667 ms of 64 worlds' physics at 4.8x a single env
    # of 20,000 steps/s becomes 0.7576 ms, 0.0465 ms over the 0.7111 ms that 4.5x allows.
    budget = budget_at(4.5, 20_000.0, 4.8, 48_000.0, 64)
    least = least_step(budget, {"rate": 50_000.0, "with_io": 44_000.0})
    assert least["io_factor"] == pytest.approx(50.0 / 44.0)
    assert least["least_ms"] == pytest.approx(64_000.0 / 96_000.0 * 50.0 / 44.0)
    assert least["over_ms"] == pytest.approx(
        64_000.0 / 96_000.0 * 50.0 / 44.0 - 64_000.0 / 90_000.0
    )
    # 64 worlds in 0.7576 ms are 84,480 env-steps/s: 4.224x the single env.
    assert least["ratio"] == pytest.approx(4.8 * 44.0 / 50.0)


@pytest.mark.parametrize("part", ["_command", "read"])
def test_the_physics_with_io_times_the_commands_and_read_and_the_physics_alone_does_not(
    monkeypatch, part
):
    """The command or the bulk read made to take 10 ms of the bench's clock: on the clock
    with ``with_io`` (64 worlds per 10 ms and a tick), off it without (the ticks alone).

    The clock is a fake that moves 1 us a reading and 10 ms in the slowed part, so the test
    reads no real time."""
    import types

    from aimem_marl.physics import WorldBatch
    from experiments import bench

    now = [0.0]

    def clock():
        now[0] += 1e-6
        return now[0]

    original = getattr(WorldBatch, part)

    def slow(self, *args):
        now[0] += 0.01
        return original(self, *args)

    monkeypatch.setattr(bench, "time", types.SimpleNamespace(perf_counter=clock))
    monkeypatch.setattr(WorldBatch, part, slow)
    # 10 steps of 64 worlds: 10 x (10 ms + 1 us) with the I/O on the clock, 10 x 1 us without.
    assert bench.batched_physics_rate(640, 0, 64, with_io=True) == pytest.approx(640 / 0.10001)
    assert bench.batched_physics_rate(640, 0, 64) == pytest.approx(640 / 1e-5)


def test_a_run_is_kept_only_where_the_cores_were_free_and_the_load_held_still():
    from experiments.bench import KEEP_SLOWEST, KEEP_SPREAD, load_checks

    def run(slowest, spread):
        return {
            "batched_single": {"1": 20_000.0, "64": 20_000.0 * spread},
            "concurrent_physics": {"alone": 50_000.0, "together": [50_000.0, 50_000.0 * slowest]},
        }

    assert load_checks(run(0.95, 1.05))["failed"] == []
    assert load_checks(run(KEEP_SLOWEST, KEEP_SPREAD))["failed"] == []  # the bounds are kept
    (busy,) = load_checks(run(0.72, 1.02))["failed"]
    assert "slowest process at once ran at 0.72x" in busy
    (moving,) = load_checks(run(0.98, 1.14))["failed"]
    assert "spread 1.14x" in moving
    assert len(load_checks(run(0.5, 1.5))["failed"]) == 2
    one_core = run(1.0, 1.02)
    del one_core["concurrent_physics"]
    assert load_checks(one_core) == {"slowest": None, "spread": 1.02, "failed": []}


def test_the_shipped_bench_run_is_one_its_rules_keep():
    from pathlib import Path

    from experiments.bench import load_checks

    docs = Path(__file__).resolve().parents[1] / "docs" / "bench"
    checks = load_checks(json.loads((docs / "bench.json").read_text()))
    assert checks["failed"] == []
    assert (
        "| the machine's load, by the rules for a reported run | | kept: "
        in (docs / "REPORT.md").read_text()
    )


def _tiny_training(out, vector):
    argv = ["train", "--algo", "mappo", "--out", str(out), "--vector", vector]
    argv += ["--total-steps", "512", "--num-envs", "2", "--num-steps", "8"]
    argv += ["--update-epochs", "1", "--curriculum-steps", "0", "--checkpoint-every", "0"]
    argv += ["--eval-episodes", "0", "--no-progress", "--workers", "1"]
    assert main(argv) == 0


def test_bench_learning_pools_each_paths_episodes_by_frame_count(tmp_path, capsys):
    from experiments.train import read_curve_csv

    runs = {vector: tmp_path / vector for vector in ("loop", "batched")}
    for vector, run in runs.items():
        _tiny_training(run, vector)
    out = tmp_path / "bench"
    assert main(["bench", "learning", *map(str, runs.values()), "--out", str(out)]) == 0
    table = json.loads((out / "learning.json").read_text())
    assert len(table["frames"]) == 8 and table["frames"][-1] == 512
    for vector, run in runs.items():
        assert table[vector]["seeds"] == [0]
        summary = json.loads((run / "summary.json").read_text())
        assert table[vector]["frames_per_s"] == summary["frames_per_s"]
        # At each frame count, the episodes that ended in the window before it.
        curve = read_curve_csv(run / "curve.csv")
        for frames, cell in zip(table["frames"], table[vector]["success"], strict=True):
            rows = [r for r in curve if frames - table["window"] < r["env_steps"] <= frames]
            rows = [r for r in rows if r["episodes"] > 0]
            assert cell["episodes"] == round(sum(r["episodes"] for r in rows))
            if rows:
                wins = round(sum(r["episodes"] * r["success_rate"] for r in rows))
                assert cell["rate"] == wins / cell["episodes"]
                assert cell["low"] <= cell["rate"] <= cell["high"]
    assert sum(cell["episodes"] for cell in table["loop"]["success"]) > 0
    assert "| frames/s (mean over seeds) |" in (out / "LEARNING.md").read_text()
    # Its text is learning.json's alone: `aimem bench report` can write it again.
    from experiments.bench import learning_report

    assert learning_report(table) == (out / "LEARNING.md").read_text()
    capsys.readouterr()

    # Not a run folder, or one path only: one line each, exit 2, nothing written.
    (tmp_path / "empty").mkdir()
    elsewhere = tmp_path / "none"
    for argv, line in [
        ([str(tmp_path / "empty")], "no config.json (not an aimem train run folder)"),
        ([str(runs["loop"])], "expected runs of both --vector loop and batched, got ['loop']"),
    ]:
        assert main(["bench", "learning", *argv, "--out", str(elsewhere)]) == 2
        error = capsys.readouterr().err
        assert line in error and len(error.strip().splitlines()) == 1
        assert not elsewhere.exists()


def test_docs_bench_report_is_what_its_bench_json_renders():
    from pathlib import Path

    from experiments.bench import report

    docs = Path(__file__).resolve().parents[1] / "docs" / "bench"
    results = json.loads((docs / "bench.json").read_text())
    assert report(results) == (docs / "REPORT.md").read_text()


def test_docs_bench_learning_is_what_its_learning_json_renders():
    from pathlib import Path

    from experiments.bench import learning_report

    docs = Path(__file__).resolve().parents[1] / "docs" / "bench"
    table = json.loads((docs / "learning.json").read_text())
    assert learning_report(table) == (docs / "LEARNING.md").read_text()


def test_bench_report_writes_both_reports_again_from_the_json_alone(tmp_path, capsys):
    import shutil
    from pathlib import Path

    docs = Path(__file__).resolve().parents[1] / "docs" / "bench"
    folder = tmp_path / "bench"
    folder.mkdir()
    for name in ("bench.json", "learning.json"):
        shutil.copy(docs / name, folder / name)
    (folder / "REPORT.md").write_text("stale\n")
    assert main(["bench", "report", str(folder)]) == 0
    for name in ("REPORT.md", "LEARNING.md"):
        assert (folder / name).read_text() == (docs / name).read_text(), name
    assert "wrote " in capsys.readouterr().out

    # Without learning.json, REPORT.md alone.
    (folder / "learning.json").unlink()
    (folder / "LEARNING.md").unlink()
    assert main(["bench", "report", str(folder)]) == 0
    assert not (folder / "LEARNING.md").exists()
    capsys.readouterr()

    # No bench.json, two folders, or a bench.json the bench did not write: one line, exit 2,
    # nothing written.
    (tmp_path / "empty").mkdir()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "bench.json").write_text('{"env": 1.0}\n')
    for argv, line in [
        ([str(tmp_path / "empty")], "no bench.json (not an `aimem bench env` folder)"),
        ([str(folder), str(folder)], "bench report: expected one folder (DIR), got 2"),
        ([str(broken)], "bench.json: not what the bench writes (KeyError"),
    ]:
        assert main(["bench", "report", *argv]) == 2
        error = capsys.readouterr().err
        assert line in error and len(error.strip().splitlines()) == 1
    assert sorted(p.name for p in (tmp_path / "empty").iterdir()) == []
    assert sorted(p.name for p in broken.iterdir()) == ["bench.json"]


def test_bench_ranges_span_the_runs_and_leave_out_the_ones_the_load_rules_reject(tmp_path, capsys):
    import copy
    from pathlib import Path

    from experiments.bench import ranges_report, run_figures

    docs = Path(__file__).resolve().parents[1] / "docs" / "bench"
    one = json.loads((docs / "bench.json").read_text())
    one.pop("env_physics", None)  # as a run from before that figure existed
    two = copy.deepcopy(one)
    two["env"] = one["env"] * 0.9  # a slower single env: its floor ratio rises
    busy = copy.deepcopy(one)
    busy["concurrent_physics"]["together"] = [1.0, 1.0]  # a busy core: not to be reported
    text = ranges_report([("a", one), ("b", two), ("busy", busy)])
    low, high = sorted([one["floor"] / one["env"], two["floor"] / two["env"]])
    assert f"| single env against its floor | {low:.2f}x | {high:.2f}x |" in text
    assert "Left out by the load rules: `busy`." in text and "over 2 runs" in text
    assert len(run_figures(one)) == text.count("\n| ") - 2  # every figure, one row each
    # A figure that only a later run has (bench.json gained it later) gets its row, saying
    # over how many runs, wherever the run that has it comes in the list.
    later = copy.deepcopy(one)
    later["env_physics"] = one["env"] * 2.1
    assert "env_physics" not in one
    for runs in ([("a", one), ("later", later)], [("later", later), ("a", one)]):
        text = ranges_report(runs)
        row = "| single env against its own physics alone (1 of 2 runs) | 2.10x | 2.10x |"
        assert row in text, text
    # The command: two folders or more, each with a bench.json; RANGES.md in --out.
    folders = []
    for name, results in (("a", one), ("b", two)):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "bench.json").write_text(json.dumps(results))
        folders.append(str(folder))
    out = tmp_path / "out"
    assert main(["bench", "ranges", *folders, "--out", str(out)]) == 0
    assert (out / "RANGES.md").read_text() == ranges_report(
        [(f, r) for f, r in zip(folders, (one, two), strict=True)]
    )
    capsys.readouterr()
    assert main(["bench", "ranges", folders[0]]) == 2
    assert "expected two or more bench folders" in capsys.readouterr().err
    assert main(["bench", "ranges", folders[0], str(tmp_path)]) == 2
    assert "no bench.json" in capsys.readouterr().err


def test_the_readme_speed_table_quotes_docs_bench():
    """Every figure of the README's speed table is docs/bench/bench.json's, as it prints."""
    from pathlib import Path

    from experiments.bench import BATCHED_TARGET, budget_at, ceiling, least_step, own_work

    root = Path(__file__).resolve().parents[1]
    r = json.loads((root / "docs" / "bench" / "bench.json").read_text())
    readme = (root / "README.md").read_text()
    table = readme[readme.index("## Speed") : readme.index("![env-steps/s against N]")]

    def rate(value):
        return f"{value:,.0f}"

    env, floor, t = r["env"], r["floor"], r["training"]
    one, two, single = r["batched"], r["batched_sharded"], r["batched_single"]
    big = ("64", "128", "256")
    physics, concurrent = r["batched_physics"], r["concurrent_physics"]
    together = concurrent["together"]
    top = ceiling(physics, concurrent)
    budget = budget_at(BATCHED_TARGET, single["64"], top, two["64"], 64)
    least = least_step(budget, physics)
    own_ms, own_share = own_work(one["64"], physics["rate"], 64)
    recall = r["recall"]
    vmas = r["vmas_balance"]
    expected = [
        f"| {rate(env)} steps/s | {floor / env:.2f}x its floor",
        f"| {rate(floor)} steps/s |",
        f"| {rate(r['floor_space_step'])} steps/s | env = {r['floor_space_step'] / env:.2f}x",
        f"| {rate(r['env_physics'])} steps/s | env = {r['env_physics'] / env:.2f}x this one",
        " / ".join(rate(one[n]) for n in big)
        + " env-steps/s | "
        + " / ".join(f"{one[n] / single[n]:.2f}x" for n in big),
        " / ".join(rate(two[n]) for n in big)
        + " env-steps/s | "
        + " / ".join(f"{two[n] / single[n]:.2f}x" for n in big),
        f"| {rate(physics['rate'])} env-steps/s | {physics['rate'] / physics['single']:.2f}x",
        f"| {own_ms:.2f} ms a step | {own_share:.0%} of its step |",
        " / ".join(rate(x) for x in together) + " env-steps/s | the slowest "
        f"{min(together) / concurrent['alone']:.2f}x one alone ({rate(concurrent['alone'])})",
        f"together {sum(together) / concurrent['alone']:.2f}x one alone, {top:.2f}x the single env",
        f"| {budget['step_ms']:.3f} ms | the physics alone in 2 processes at once takes "
        f"{budget['physics_ms']:.3f} ms of it: {budget['left_ms']:.3f} ms left for everything "
        f"else, which takes {budget['now_ms']:.3f} ms now |",
        f"| {least['least_ms']:.3f} ms | {least['io_factor']:.2f}x the physics alone's time: "
        f"{least['over_ms']:+.3f} ms against the target's step, at most {least['ratio']:.2f}x",
        f"| {rate(t['loop'])} / {rate(t['batched_one_process'])} / {rate(t['batched'])} "
        f"frames/s | {t['batched_one_process'] / t['loop']:.2f}x / "
        f"{t['batched'] / t['loop']:.2f}x the loop",
        " / ".join(f"{t['env_share'][k]:.0%}" for k in ("loop", "batched_one_process", "batched"))
        + f" of the time | with an env that cost nothing: at most {t['ratio_bound']:.2f}x",
        f"| {rate(t['batched_serial_update'])} frames/s | "
        f"{t['batched_serial_update'] / t['loop']:.2f}x the loop",
        f"| {rate(t['batched_torch_threads']['rate'])} frames/s | "
        f"{t['batched_torch_threads']['rate'] / t['loop']:.2f}x the 1-thread loop",
        f"| {rate(r['immune_decisions'])} team decisions/s |",
        f"| {recall['recall_batch'] / 1e6:.1f}M / {recall['bare_matmul'] / 1e6:.1f}M probes/s | "
        f"{recall['bare_matmul'] / recall['recall_batch']:.2f}x the matmul's time",
        f"| {rate(r['mpe2_simple_spread'])} steps/s | ours {env / r['mpe2_simple_spread']:.2f}x",
        " / ".join(rate(vmas[n]) for n in ("1", "64", "256")) + " env-steps/s | batched ours "
        f"(one process) {one['1'] / vmas['1']:.0f}x / {one['64'] / vmas['64']:.2f}x / "
        f"{one['256'] / vmas['256']:.2f}x",
    ]
    missing = [figure for figure in expected if figure not in table]
    assert not missing, missing


def test_the_readme_speed_prose_quotes_docs_bench():
    """The figures the README's speed bullets quote are docs/bench/bench.json's, as
    experiments.bench.run_figures formats them."""
    from pathlib import Path

    from experiments.bench import run_figures

    root = Path(__file__).resolve().parents[1]
    figures = run_figures(json.loads((root / "docs" / "bench" / "bench.json").read_text()))
    readme = " ".join((root / "README.md").read_text().split())
    prose = readme[
        readme.index(
            "What these figures do not show, and what they say about the targets"
        ) : readme.index("Training on the two paths learns alike")
    ]
    quoted = [
        "single env against its floor",
        "batched env, N = 64, one process",
        "batched env, N = 64, 2 processes",
        "the same, against the single env",
        "physics alone, N = 64, against the single env",
        "the slowest process at once against one alone",
        "the processes together against one alone",
        "their physics together against the single env",
        "its share of the step, N = 64",
        "the batched env's own work, N = 64",
        "the physics with its commands and bulk read, against it alone",
        "that step, all processes at once",
        "over the target's step",
        "at most, against the single env",
        "2 processes against one, N = 64",
        "2 processes against one, N = 256",
        "MAPPO training, batched against loop",
        "two update threads against one",
        "the same, --update-threads 1, against loop",
        "the env's share of the batched run",
        "at most, with an env that cost nothing",
        "--torch-threads 2 in one process against loop",
        "memory recall against the bare matmul (time)",
        "the single env's spread over the batched rows' rounds",
        "the floor at the end against the first",
    ]
    for label in quoted:
        value, shape = figures[label]
        assert shape.format(value) in prose, label


def _refused(capsys, argv, named):
    capsys.readouterr()
    assert main(argv) == 2, argv
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("aimem bench: error: "), err
    assert named in lines[0], (named, lines[0])


@pytest.fixture
def nothing_runs(monkeypatch):
    """Every bench target fails the test if it starts: the flags are refused before."""
    from experiments import bench

    def must_not_run(_args):
        raise AssertionError("the bench started before its flags were checked")

    for target in bench.BENCHES:
        monkeypatch.setitem(bench.BENCHES, target, must_not_run)


HUGE = str(10**26)


@pytest.mark.parametrize(
    "argv, named",
    [
        (["env", "--train-envs", HUGE], "--train-envs: expected an integer in [1, 65536]"),
        (["env", "--steps", HUGE], "--steps: expected an integer in [1, 10000000]"),
        (["env", "--seed", HUGE], "--seed: expected an integer in [0, 9223372036854775807]"),
        (["env", "--repeats", HUGE], "--repeats: expected an integer in [1, 100]"),
        (["env", "--train-frames", HUGE], "--train-frames: expected an integer in [1, "),
        (["soak", "--steps", str(10**30)], "--steps: expected an integer in [1, 1000000000]"),
        (["soak", "--seed", HUGE], "--seed: expected an integer in [0, "),
    ],
)
def test_bench_counts_beyond_their_bounds_are_refused_before_any_measurement(
    tmp_path, capsys, nothing_runs, argv, named
):
    out = tmp_path / "out"
    _refused(capsys, ["bench", *argv, "--out", str(out)], named)
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, named",
    [
        (["report", "DIR", "--out", "X"], "/X: not used by bench report"),
        (["report", "DIR", "--steps", "5"], "--steps 5: not used by bench report"),
        (["learning", "A", "B", "--seed", "3"], "--seed 3: not used by bench learning"),
        (["ranges", "A", "B", "--repeats", "5"], "--repeats 5: not used by bench ranges"),
        (["soak", "--train-envs", "8"], "--train-envs 8: not used by bench soak"),
        # Typed at its default, a flag the target ignores is refused all the same.
        (["report", "DIR", "--seed", "0"], "--seed 0: not used by bench report"),
        (["learning", "A", "B", "--steps", "10000"], "--steps 10000: not used by bench learning"),
        (["soak", "--train-envs", "64"], "--train-envs 64: not used by bench soak"),
    ],
)
def test_a_flag_the_bench_target_does_not_use_is_refused_naming_it(
    tmp_path, capsys, nothing_runs, argv, named
):
    _refused(capsys, ["bench", *(str(tmp_path / a) if a.isupper() else a for a in argv)], named)
    assert list(tmp_path.iterdir()) == []


def test_bench_report_names_the_file_and_field_of_a_string_where_a_number_goes(tmp_path, capsys):
    import shutil
    from pathlib import Path

    docs = Path(__file__).resolve().parents[1] / "docs" / "bench"
    for name, change, field in [
        ("bench.json", lambda d: d["batched"].update({"1": "fast"}), "batched.1"),
        ("learning.json", lambda d: d.update(frames=["many"] + d["frames"][1:]), "frames.0"),
    ]:
        folder = tmp_path / name.split(".")[0]
        folder.mkdir()
        for copied in ("bench.json", "learning.json"):
            shutil.copy(docs / copied, folder / copied)
        data = json.loads((folder / name).read_text())
        change(data)
        (folder / name).write_text(json.dumps(data))
        _refused(capsys, ["bench", "report", str(folder)], f"{folder / name}: {field}: expected a")
        assert sorted(p.name for p in folder.iterdir()) == ["bench.json", "learning.json"]


def test_bench_learning_refuses_a_run_folder_given_twice(tmp_path, capsys):
    runs = []
    for vector in ("loop", "batched"):
        run = tmp_path / vector
        run.mkdir()
        config = {"kind": "training", "args": {"seed": 0, "vector": vector}}
        (run / "config.json").write_text(json.dumps(config))
        (run / "summary.json").write_text(json.dumps({"frames_per_s": 100.0}))
        header = "iteration,phase,env_steps,episodes,episode_return,success_rate,episode_length"
        rows = [f"{i},main,{64 * i},2,-1.0,0.5,20" for i in range(1, 9)]
        (run / "curve.csv").write_text("\n".join([header, *rows]) + "\n")
        runs.append(str(run))
    out = tmp_path / "out"
    again = f"{tmp_path}/./batched/"
    _refused(capsys, ["bench", "learning", *runs, again, "--out", str(out)], "given twice")
    assert not out.exists()
    assert main(["bench", "learning", *runs]) == 0  # once each: the table


def test_bench_equivalence_writes_its_counts_and_refuses_what_it_does_not_use(tmp_path, capsys):
    out = tmp_path / "eq"
    assert main(["bench", "equivalence", "--seed", "1000", "--out", str(out)]) == 0
    result = json.loads((out / "equivalence.json").read_text())
    printed = capsys.readouterr().out
    assert f"agree: outcome in {result['same_outcome']} of 200" in printed
    report = (out / "REPORT.md").read_text()
    assert "`aimem bench equivalence --seed 1000 --out DIR`" in report
    # The committed copy is this run's, but for the wall time.
    shipped = Path(__file__).resolve().parents[1] / "docs" / "equivalence" / "equivalence.json"
    committed = json.loads(shipped.read_text())
    assert {k: v for k, v in result.items() if k != "wall_time_s"} == {
        k: v for k, v in committed.items() if k != "wall_time_s"
    }
    for argv, named in (
        (["--steps", "5"], "--steps 5: not used by bench equivalence"),
        (["--seed", "-1"], "--seed: expected an integer in [0, "),
    ):
        assert main(["bench", "equivalence", *argv]) == 2
        assert named in capsys.readouterr().err
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "theirs.txt").write_text("theirs")
    assert main(["bench", "equivalence", "--out", str(tmp_path / "other")]) == 2
    assert "not a bench folder" in capsys.readouterr().err
