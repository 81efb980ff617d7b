"""``aimem sweep``: specs refused before running, trials pure and keyed, resume after SIGKILL,
the local pool and Ray giving the same lines."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from experiments import cli
from experiments.common import read_jsonl
from experiments.sweep import (
    check_fields,
    load_spec,
    parse_spec,
    run_sweep,
    run_trial,
    trial_key,
)

# A spec that lives only here, not in the package: two controllers, an immune override on
# one of them, two scenarios, explicit seeds.
HELD_OUT = """
name = "held-out"
seeds = [3, 11]
[fixed]
episodes = 3
env.max_cycles = 120
[grid]
env.start = ["random", "E"]
[[grid.team]]
name = "joint, binary memory"
controller = "joint-immune"
immune.memory.representation = "binary"
[[grid.team]]
name = "common-seed per-robot"
controller = "per-robot-common"
[[grid.team]]
name = "random"
controller = "random"
"""


def write_spec(tmp_path: Path, text: str = HELD_OUT, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def lines(out: Path) -> list[str]:
    return sorted((out / "results.jsonl").read_text().splitlines())


def test_a_spec_is_the_product_of_its_axes_times_its_seeds(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    trials = spec.trials()
    assert len(trials) == 2 * 3 * 2
    assert {t.fields["seed"] for t in trials} == {3, 11}
    joint = [t for t in trials if t.labels["team"] == "joint, binary memory"]
    assert all(t.fields["immune.memory.representation"] == "binary" for t in joint)
    assert len({t.key for t in trials}) == len(trials)
    assert trials[0].key == trial_key(trials[0].fields)


@pytest.mark.parametrize(
    ("text", "named"),
    [
        (
            'seeds = 2\n[fixed]\nepisodes = 2\n[grid]\ncontroller = ["oracle"]\nenv.strat = ["N"]',
            "strat",
        ),
        (
            'seeds = 2\n[fixed]\nepisodes = 2\ncontroller = "joint-immune"\nimmune.network.k9 = 1',
            "k9",
        ),
        ('seeds = 2\n[fixed]\nepisodes = 2\n[grid]\ncontroler = ["oracle"]', "controler"),
        ('seeds = 2\n[fixed]\nepisodes = 2\ncontroller = "orcale"', "orcale"),
        ('seeds = 2\n[fixed]\nepisodes = 0\ncontroller = "oracle"', "episodes"),
        (
            'seeds = 2\n[fixed]\nepisodes = 2\ncontroller = "oracle"\nimmune.coupling = 1.0',
            "immune",
        ),
        (
            'seeds = 2\n[fixed]\nepisodes = 2\ncontroller = "oracle"\nenv.max_cycles = -3',
            "max_cycles",
        ),
        (
            'seeds = 2\nseed = 1\n[fixed]\nepisodes = 2\ncontroller = "oracle"',
            "spec.toml: unknown top-level key(s) ['seed']",
        ),
        ('seeds = 0\n[fixed]\nepisodes = 2\ncontroller = "oracle"', "spec.toml: seeds: expected"),
        ('seeds = 2\n[fixed]\nepisodes = 2\ncontroller = "mappo"\ntrain.lr = -1.0', "lr"),
        # Values of the wrong type, refused where they are (they used to crash: unhashable).
        (
            'seeds = 2\n[fixed]\nepisodes = 2\n[[grid.cell]]\nname = "a"\ncontroller = ["random"]',
            "spec.toml: grid.cell[0].controller: expected a registry name (a string), "
            "got ['random']",
        ),
        (
            'seeds = 2\n[fixed]\nepisodes = 2\n[grid]\ncontroller = [["random"]]',
            "grid.controller[0]",
        ),
        ("seeds = 2\n[fixed]\nepisodes = 2\ncontroller = {a = 1}", "fixed.controller"),
        ('seeds = 2\n[fixed]\nepisodes = "2"\ncontroller = "random"', "fixed.episodes"),
        (
            'seeds = 2\n[fixed]\nepisodes = 2\ncontroller = "random"\nenv.max_cycles = 1979-05-27',
            "fixed.env.max_cycles",
        ),
        # An option's value, which the registry checks only as it builds the controller.
        (
            'seeds = 2\n[fixed]\nepisodes = 2\ncontroller = "per-robot-shared"\n'
            'options.seeding = "foo"',
            "seeding",
        ),
        # Counts that would not fit in memory: refused with their bound.
        (
            'seeds = 2\n[fixed]\nepisodes = 1000000000000\ncontroller = "random"',
            "fixed.episodes: expected an integer in [1, 1000000], got 1000000000000",
        ),
        (
            "seeds = 100000\n[fixed]\nepisodes = 1\n[grid]\n"
            'controller = ["random", "oracle", "per-robot-shared"]\n'
            'env.start = ["N", "E", "S", "W", "random"]',
            "expected at most 1,000,000",
        ),
        # The spec's name and description are strings.
        (
            'name = {a = 1}\nseeds = 2\n[fixed]\nepisodes = 2\ncontroller = "random"',
            "spec.toml: name: expected a non-empty string",
        ),
        (
            'name = 5\nseeds = 2\n[fixed]\nepisodes = 2\ncontroller = "random"',
            "spec.toml: name: expected a non-empty string",
        ),
        (
            'description = [1, 2]\nseeds = 2\n[fixed]\nepisodes = 2\ncontroller = "random"',
            "description: expected a string",
        ),
        # A cell's labels label its trials' runs, which compare reads back as table rows.
        (
            'seeds = 2\n[fixed]\nepisodes = 2\n[[grid.cell]]\nname = "a|b"\ncontroller = "random"',
            "spec.toml: a cell's grid labels: expected a non-empty name without '|'",
        ),
        (
            'seeds = 2\n[fixed]\nepisodes = 2\n[[grid.cell]]\nname = "a\\nb"\n'
            'controller = "random"',
            "or line breaks, got 'cell=a\\nb'",
        ),
    ],
)
def test_a_bad_field_is_refused_before_anything_runs(tmp_path, capsys, text, named):
    out = tmp_path / "out"
    code = cli.main(["sweep", str(write_spec(tmp_path, text)), "--out", str(out)])
    error = capsys.readouterr().err
    assert code == 2 and named in error and error.count("\n") == 1
    assert not out.exists()


def test_a_bad_field_is_refused_by_a_dry_run_too(tmp_path, capsys):
    text = 'seeds = 2\n[fixed]\nepisodes = 1000000000000\ncontroller = "random"'
    out = tmp_path / "out"
    code = cli.main(["sweep", str(write_spec(tmp_path, text)), "--out", str(out), "--dry-run"])
    error = capsys.readouterr().err
    assert code == 2 and "episodes" in error and error.count("\n") == 1
    assert not out.exists()


SMALL = 'seeds = 2\n[fixed]\nepisodes = 1\ncontroller = "random"\n'


def test_a_second_sweep_into_a_folder_being_run_is_refused_and_touches_nothing(tmp_path, capsys):
    import subprocess
    import sys

    out = tmp_path / "out"
    spec = write_spec(tmp_path, SMALL)
    argv = ["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]
    assert cli.main(argv) == 0
    (out / "trials" / ".staging").mkdir()  # a stand-in for a running sweep's staging folder
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    holder = subprocess.Popen(  # another process holding the folder, as a running sweep does
        [
            sys.executable,
            "-c",
            "import fcntl, os, sys, time\n"
            f"fd = os.open({str(out)!r}, os.O_RDONLY)\n"
            "fcntl.flock(fd, fcntl.LOCK_EX)\n"
            "print('held', flush=True)\n"
            "time.sleep(120)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        capsys.readouterr()
        code = cli.main(argv)
        error = capsys.readouterr().err
        assert code == 2 and error.count("\n") == 1, error
        assert f"--out {out}: another sweep or study is running into it" in error
        assert (out / "trials" / ".staging").is_dir()  # a second run would clear it
        assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    finally:
        holder.kill()
        holder.wait()
    assert cli.main(argv) == 0 and len(lines(out)) == 2
    assert not (out / "trials" / ".staging").exists()


def test_the_lock_of_a_sweep_into_an_absent_folder_leaves_none_where_it_is_refused(tmp_path):
    from experiments.sweep import run_folder_lock

    out = tmp_path / "a" / "b"
    with pytest.raises(RuntimeError, match="refused"), run_folder_lock(out):
        assert out.is_dir()
        with run_folder_lock(out):  # held on within one process
            raise RuntimeError("refused")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_trial_that_fails_as_it_runs_is_named_and_the_finished_ones_are_kept(
    tmp_path, capsys, workers
):
    # A random start that finds no room passes the spec's checks (no env is reset there)
    # and fails in its trial; the cell before it has finished by then (one worker: in order).
    text = (
        'seeds = 1\n[fixed]\nepisodes = 1\ncontroller = "random"\n'
        '[[grid.world]]\nname = "open"\nenv.start = "N"\n'
        '[[grid.world]]\nname = "flooded"\nenv.start = "random"\n'
        "env.hazards = [[0.0, 0.0, 20.0]]\n"
    )
    out = tmp_path / "out"
    argv = ["sweep", str(write_spec(tmp_path, text)), "--out", str(out), "--no-progress"]
    code = cli.main([*argv, "--workers", workers])
    error = capsys.readouterr().err
    assert code == 2 and error.count("\n") == 1, error
    assert "trial 'world=flooded', seed 0 (key " in error and "no clear start" in error
    assert "the trials finished before it are kept" in error
    if workers == "1":
        assert [json.loads(line)["cell"] for line in lines(out)] == ["world=open"]


def finished_sweep(tmp_path: Path, capsys) -> tuple[Path, Path]:
    """A small finished sweep's spec and folder."""
    spec, out = write_spec(tmp_path, SMALL), tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    capsys.readouterr()
    return spec, out


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder``, by relative path (a file in a folder's place included)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def refused(argv: list[str], capsys, named: str) -> None:
    """``argv`` is refused: exit 2, one line on stderr naming ``named``."""
    code = cli.main(argv)
    error = capsys.readouterr().err
    assert code == 2, error
    assert error.count("\n") == 1 and named in error and "Traceback" not in error, error


@pytest.mark.parametrize(
    ("field", "value"),
    [("digest", 5), ("spec", [1, 2]), ("spec", "x"), ("spec", {"seeds": [[0]]})],
)
def test_a_damaged_sweep_json_is_refused_naming_it(tmp_path, capsys, field, value):
    spec, out = finished_sweep(tmp_path, capsys)
    meta = out / "sweep.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), field: value}))
    before = snapshot(out)
    for extra in (["--dry-run"], ["--workers", "1"]):
        refused(["sweep", str(spec), "--out", str(out), *extra], capsys, f"sweep.json: {field}")
    assert snapshot(out) == before


@pytest.mark.parametrize("key", [["a"], {"a": 1}, 7, None])
def test_a_results_line_whose_key_is_not_a_string_is_refused_naming_its_line(tmp_path, capsys, key):
    spec, out = finished_sweep(tmp_path, capsys)
    results = out / "results.jsonl"
    records = results.read_text().splitlines()
    records[1] = json.dumps({**json.loads(records[1]), "key": key})
    results.write_text("\n".join(records) + "\n")
    before = snapshot(out)
    for extra in (["--dry-run"], ["--workers", "1"]):
        refused(["sweep", str(spec), "--out", str(out), *extra], capsys, "results.jsonl: line 2")
    assert snapshot(out) == before


def test_a_file_in_the_place_of_the_trials_folder_is_refused_and_nothing_is_lost(tmp_path, capsys):
    spec, out = finished_sweep(tmp_path, capsys)
    assert (out / "results.jsonl").stat().st_size > 0
    shutil.rmtree(out / "trials")
    (out / "trials").write_text("x\n")
    before = snapshot(out)
    for extra in (["--dry-run"], ["--workers", "1", "--no-progress"]):
        refused(["sweep", str(spec), "--out", str(out), *extra], capsys, f"{out}/trials")
    assert snapshot(out) == before  # results.jsonl kept whole
    # A file in the place of one trial's folder, or of a file the sweep writes, likewise.
    (out / "trials").unlink()
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    capsys.readouterr()
    key = sorted(p.name for p in (out / "trials").iterdir())[0]
    shutil.rmtree(out / "trials" / key)
    (out / "trials" / key).write_text("x\n")
    before = snapshot(out)
    refused(["sweep", str(spec), "--out", str(out), "--workers", "1"], capsys, key)
    assert snapshot(out) == before
    (out / "trials" / key).unlink()
    (out / "cells.csv").unlink()
    (out / "cells.csv").mkdir()
    before = snapshot(out)
    refused(["sweep", str(spec), "--out", str(out), "--workers", "1"], capsys, "cells.csv")
    assert snapshot(out) == before


def test_a_trial_whose_folder_is_gone_is_reported_once_and_runs_again(tmp_path, capsys):
    spec, out = finished_sweep(tmp_path, capsys)
    key = sorted(p.name for p in (out / "trials").iterdir())[0]
    shutil.rmtree(out / "trials" / key)
    argv = ["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]
    assert cli.main(argv) == 0
    assert capsys.readouterr().err.count("have no folder") == 1
    assert len(read_jsonl(out / "results.jsonl")) == 2 and (out / "trials" / key).is_dir()


def test_a_field_set_twice_is_refused():
    data = {
        "seeds": 1,
        "fixed": {"episodes": 1, "controller": "oracle"},
        "grid": {"controller": ["random"]},
    }
    with pytest.raises(ValueError, match="controller"):
        parse_spec(data)


def test_a_trial_is_a_pure_function_of_its_fields():
    fields = {"controller": "per-robot-shared", "episodes": 3, "seed": 4, "env.start": "random"}
    first, second = run_trial(dict(fields)), run_trial(dict(fields))
    assert first == second
    assert first["line"]["key"] == trial_key(fields)
    assert [r["episode"] for r in first["rows"]] == [0, 1, 2]
    assert first["line"]["scores"]["success"] == first["line"]["summary"]["success_rate"]
    # The seed is one of those fields: another seed plays other episodes.
    other = run_trial({**fields, "seed": 5})
    assert [r["steps"] for r in other["rows"]] != [r["steps"] for r in first["rows"]]


def test_dry_run_lists_every_trial_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["sweep", str(write_spec(tmp_path)), "--out", str(out), "--dry-run"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 13 and printed[-1].startswith("12 trials (6 cells x 2 seeds; 0 done")
    assert not out.exists()


def test_a_different_spec_in_a_non_empty_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    small = 'seeds = 1\n[fixed]\nepisodes = 1\ncontroller = "random"\n'
    assert cli.main(["sweep", str(write_spec(tmp_path, small)), "--out", str(out)]) == 0
    before = (out / "results.jsonl").read_text()
    other = write_spec(tmp_path, small.replace("episodes = 1", "episodes = 2"), "other.toml")
    assert cli.main(["sweep", str(other), "--out", str(out)]) == 2
    assert "different sweep" in capsys.readouterr().err
    assert (out / "results.jsonl").read_text() == before
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "file").write_text("x")
    capsys.readouterr()
    assert cli.main(["sweep", str(other), "--out", str(tmp_path / "junk")]) == 2
    assert "not empty and holds no sweep.json" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "junk").iterdir()] == ["file"]
    assert (tmp_path / "junk" / "file").read_text() == "x"


def test_rerunning_a_finished_sweep_runs_nothing_and_keeps_its_lines(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    out = tmp_path / "out"
    run_sweep(spec, out, workers=1, progress=False)
    first = lines(out)
    state = run_sweep(spec, out, workers=1, progress=False)
    assert lines(out) == first and len(state.done) == 12
    cells = json.loads((out / "cells.json").read_text())["cells"]
    assert len(cells) == 6 and all(c["seeds"] == 2 for c in cells)


@pytest.mark.slow
def test_a_sweep_killed_with_sigkill_and_rerun_has_every_trial_exactly_once(tmp_path):
    spec_path = write_spec(
        tmp_path,
        'seeds = 10\n[fixed]\nepisodes = 3\n[grid]\ncontroller = ["oracle", "joint-immune"]\n',
    )
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "experiments.cli",
        "sweep",
        str(spec_path),
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-progress",
    ]
    # The killed trial's scratch folder stays behind: in this test's folder, not in /tmp.
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "TMPDIR": str(scratch)}
    process = subprocess.Popen(command, env=env)
    results = out / "results.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if results.is_file() and len(results.read_bytes().splitlines()) >= 3:
            break
        time.sleep(0.05)
    assert process.poll() is None, "the sweep ended before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    done_before = len(read_jsonl(results))
    assert 3 <= done_before < 20
    # A torn last line, as a kill in the middle of a write would leave.
    with open(results, "ab") as handle:
        handle.write(b'{"key": "0123')
    assert subprocess.run(command, env=env).returncode == 0
    records = read_jsonl(results)
    keys = [r["key"] for r in records]
    expected = {t.key for t in load_spec(spec_path).trials()}
    assert len(keys) == 20 and set(keys) == expected
    assert {p.name for p in (out / "trials").iterdir()} == expected  # no staging folder left


@pytest.mark.slow
def test_trials_that_finish_out_of_order_leave_their_lines_in_the_spec_order(tmp_path, monkeypatch):
    # A pool that finishes the last trial first: the file ends in the spec's order all the
    # same, byte for byte what one process writes.
    from experiments import sweep

    spec = load_spec(write_spec(tmp_path))
    run_sweep(spec, tmp_path / "one", workers=1, progress=False)

    def backwards(trials, record, workers):
        for trial in reversed(trials):
            record(trial, sweep.run_trial(trial.fields))

    monkeypatch.setattr(sweep, "run_local", backwards)
    run_sweep(spec, tmp_path / "backwards", workers=2, progress=False)
    one, back = ((tmp_path / name / "results.jsonl").read_bytes() for name in ("one", "backwards"))
    assert back == one
    assert [json.loads(line)["key"] for line in one.splitlines()] == [t.key for t in spec.trials()]


def test_the_local_pool_and_ray_write_the_same_lines(tmp_path):
    # The same bytes, in the spec's order, whichever trial of the pool finished first.
    spec = load_spec(write_spec(tmp_path))
    run_sweep(spec, tmp_path / "one", workers=1, progress=False)
    run_sweep(spec, tmp_path / "pool", workers=2, progress=False)

    def written(name: str) -> bytes:
        return (tmp_path / name / "results.jsonl").read_bytes()

    assert written("one") == written("pool")
    keys = [json.loads(line)["key"] for line in written("pool").splitlines()]
    assert keys == [t.key for t in spec.trials()]
    try:
        import ray  # noqa: F401
    except ImportError:
        pytest.skip("ray is not installed (pip install -c constraints.txt -e '.[ray]')")
    run_sweep(spec, tmp_path / "ray", backend="ray", workers=2, progress=False)
    assert written("one") == written("ray")


@pytest.mark.slow
def test_a_sweep_joins_the_ray_cluster_in_ray_address_and_runs_on_its_other_node(tmp_path):
    """A cluster of two nodes (two raylets on this machine): the head, where the driver
    joins, has no CPU, so every trial runs on the other node; `aimem sweep --backend ray`
    with RAY_ADDRESS set, as on a real cluster, writes the local pool's lines."""
    try:
        from ray.cluster_utils import Cluster
    except ImportError:
        pytest.skip("ray is not installed (pip install -c constraints.txt -e '.[ray]')")
    spec_path = write_spec(tmp_path)
    run_sweep(load_spec(spec_path), tmp_path / "one", workers=1, progress=False)
    cluster = Cluster(
        initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False}
    )
    try:
        cluster.add_node(num_cpus=2)
        cluster.wait_for_nodes()
        out = tmp_path / "cluster"
        command = [sys.executable, "-m", "experiments.cli", "sweep", str(spec_path)]
        command += ["--out", str(out), "--backend", "ray", "--no-progress"]
        env = {**os.environ, "RAY_ADDRESS": cluster.address, "SDL_VIDEODRIVER": "dummy"}
        sweep = subprocess.Popen(command, env=env, stderr=subprocess.PIPE, text=True)
        _, errors = sweep.communicate(timeout=300)
        assert sweep.returncode == 0, errors[-2000:]
        assert lines(out) == lines(tmp_path / "one")
        # The sweep was a driver of this cluster (its job table; ray is pinned in
        # constraints.txt), not of a Ray of its own.
        import ray

        ray.init(address=cluster.address, log_to_driver=False)
        try:
            drivers = [job["DriverPid"] for job in ray._private.state.jobs()]
        finally:
            ray.shutdown()
        assert sweep.pid in drivers
    finally:
        cluster.shutdown()


def test_more_seeds_grow_a_sweep_in_place_and_fewer_are_refused(tmp_path):
    text = 'seeds = 2\n[fixed]\nepisodes = 2\ncontroller = "per-robot-shared"\n'
    out = tmp_path / "out"
    run_sweep(parse_spec(tomllib.loads(text)), out, workers=1, progress=False)
    first = lines(out)
    grown = parse_spec(tomllib.loads(text.replace("seeds = 2", "seeds = 4")))
    run_sweep(grown, out, workers=1, progress=False)
    after = lines(out)
    assert len(after) == 4 and set(first) <= set(after)
    with pytest.raises(ValueError, match="different sweep"):
        run_sweep(parse_spec(tomllib.loads(text)), out, workers=1, progress=False)


@pytest.mark.slow
def test_a_learner_trial_trains_its_own_policy_from_its_train_fields():
    fields = {
        "controller": "ippo",
        "episodes": 2,
        "seed": 1,
        "train.total_steps": 128,
        "train.num_envs": 2,
        "train.num_steps": 32,
        "train.update_epochs": 1,
        "train.curriculum_steps": 0,
    }
    first = run_trial(dict(fields))
    assert first["line"]["summary"]["sample_cost"] == 128
    assert run_trial(dict(fields)) == first
    joint = run_trial({**fields, "controller": "joint-ppo"})  # joint PPO trains as well
    assert joint["line"]["summary"]["sample_cost"] == 128 and joint != first


def test_a_controller_whose_checkpoint_a_sweep_cannot_train_is_refused_up_front():
    with pytest.raises(ValueError, match="benchmarl plays a checkpoint that a sweep cannot"):
        check_fields({"controller": "benchmarl", "episodes": 1, "seed": 0}, "spec")
