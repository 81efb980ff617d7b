"""The sharded batched env: the one-process batched env's results, bit for bit, over workers."""

import os
import signal

import numpy as np
import pytest

from aimem_marl.shards import RodBearingShardedVecEnv, default_workers, shard_ranges
from aimem_marl.vector import RodBearingVecEnv, vector_env


def team_actions(rng, n, discrete=True):
    """Mostly one behaviour for both robots (episodes last), sometimes not (rods drop)."""
    if not discrete:
        same = rng.uniform(-0.5, 0.5, (n, 1, 2)).repeat(2, axis=1)
        other = rng.uniform(-0.5, 0.5, (n, 2, 2))
        return np.where((rng.random(n) < 0.1)[:, None, None], other, same).astype(np.float32)
    same = rng.integers(0, 4, (n, 1)).repeat(2, axis=1)
    other = rng.integers(0, 4, (n, 2))
    return np.where((rng.random(n) < 0.15)[:, None], other, same)


def assert_same_infos(a, b):
    assert a.keys() == b.keys()
    for key in a:
        if key == "final_info":
            assert [x is None for x in a[key]] == [y is None for y in b[key]]
            for x, y in zip(a[key], b[key], strict=True):
                if x is not None:
                    assert x.keys() == y.keys()
                    assert all(np.array_equal(x[k], y[k]) for k in x), key
                    # Arrays read-only in every shard's worlds, as in the batched env's.
                    for k in y:
                        if isinstance(y[k], np.ndarray):
                            assert not y[k].flags.writeable, k
        else:
            assert np.array_equal(a[key], b[key]), key
            assert a[key].dtype == b[key].dtype, key


def test_shards_are_whole_spaces_split_as_evenly_as_they_can_be():
    assert shard_ranges(64, 2, 16) == [(0, 32), (32, 64)]
    assert shard_ranges(64, 3, 16) == [(0, 16), (16, 32), (32, 64)]
    assert shard_ranges(40, 2, 8) == [(0, 16), (16, 40)]
    assert shard_ranges(16, 4, 16) == [(0, 16)]  # one space: never cut
    assert shard_ranges(50, 8, 16) == [(0, 16), (16, 32), (32, 48), (48, 50)]
    assert 1 <= default_workers(64) <= 4


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_cycles": 30},
        {"max_cycles": 30, "action_type": "continuous"},
        {"start": "random", "obs_noise": 0.02, "hazards": ((1.0, 1.0, 0.4),), "max_cycles": 40},
    ],
    ids=["discrete", "continuous", "noise-hazard"],
)
def test_every_world_matches_the_one_process_batched_env_bit_for_bit(kwargs):
    n, per_space = 20, 4  # 5 spaces: shards of 8, 4 and 8 worlds
    one = RodBearingVecEnv(n, worlds_per_space=per_space, **kwargs)
    sharded = RodBearingShardedVecEnv(n, workers=3, worlds_per_space=per_space, **kwargs)
    assert sharded.workers == 3
    try:
        a, ia = one.reset(seed=5)
        b, ib = sharded.reset(seed=5)
        assert np.array_equal(a, b)
        assert_same_infos(ia, ib)
        discrete = kwargs.get("action_type", "discrete") == "discrete"
        rng = np.random.default_rng(0)
        finished = 0
        for step in range(120):
            actions = team_actions(rng, n, discrete)
            ra, rb = one.step(actions), sharded.step(actions)
            for x, y in zip(ra[:4], rb[:4], strict=True):
                assert np.array_equal(x, y) and x.dtype == y.dtype
            assert_same_infos(ra[4], rb[4])
            # The workers write no state until state() is first called (at step 40: they
            # are asked for it then); from then on they write it after every step.
            assert sharded._state_wanted == (step > 40)
            if step >= 40:
                sa, sb = one.state(), sharded.state()
                assert np.array_equal(sa, sb) and sa.dtype == sb.dtype
            finished += int(ra[4]["_final"].sum())
        assert finished >= 20  # autoresets happened in every shard's worlds
        # A reset without a seed carries every world's stream on; options reach every world.
        ra, rb = one.reset(), sharded.reset()
        assert np.array_equal(ra[0], rb[0])
        assert np.array_equal(one.state(), sharded.state())
        options = {"start": "N"}
        ra = one.reset(seed=[3] * n, options=options)
        rb = sharded.reset(seed=[3] * n, options=options)
        assert np.array_equal(ra[0], rb[0])
    finally:
        sharded.close()


def test_spawned_workers_give_the_same_results_through_the_shared_block():
    # spawn: the workers import the package afresh and get the result block by inheritance
    # of its file descriptor, not by fork.
    n, per_space = 24, 8
    one = RodBearingVecEnv(n, worlds_per_space=per_space, max_cycles=15)
    sharded = RodBearingShardedVecEnv(
        n, workers=2, worlds_per_space=per_space, start_method="spawn", max_cycles=15
    )
    try:
        assert np.array_equal(one.reset(seed=2)[0], sharded.reset(seed=2)[0])
        rng = np.random.default_rng(1)
        for _ in range(40):
            actions = team_actions(rng, n)
            ra, rb = one.step(actions), sharded.step(actions)
            assert all(np.array_equal(x, y) for x, y in zip(ra[:4], rb[:4], strict=True))
            assert_same_infos(ra[4], rb[4])
            assert np.array_equal(one.state(), sharded.state())
    finally:
        sharded.close()


def test_step_async_then_step_wait_is_a_step_and_the_order_is_checked():
    n, per_space = 16, 8
    one = RodBearingVecEnv(n, worlds_per_space=per_space, max_cycles=12)
    sharded = RodBearingShardedVecEnv(n, workers=2, worlds_per_space=per_space, max_cycles=12)
    try:
        for env in (one, sharded):
            env.reset(seed=4)
            with pytest.raises(RuntimeError, match="before step_async"):
                env.step_wait()
        rng = np.random.default_rng(3)
        for _ in range(30):
            actions = team_actions(rng, n)
            for env in (one, sharded):
                env.step_async(actions)
            # The workers step and reply before step_wait is called.
            assert sharded._conns[0].poll(10)
            ra, rb = one.step_wait(), sharded.step_wait()
            assert all(np.array_equal(x, y) for x, y in zip(ra[:4], rb[:4], strict=True))
            assert_same_infos(ra[4], rb[4])
        for env in (one, sharded):
            env.step_async(actions)
            with pytest.raises(RuntimeError, match="twice"):
                env.step_async(actions)
        for call in (sharded.state, sharded.reset, lambda: sharded.step(actions)):
            with pytest.raises(RuntimeError, match="between step_async"):
                call()
        ra, rb = one.step_wait(), sharded.step_wait()  # what was sent still steps
        assert np.array_equal(ra[0], rb[0])
        for env in (one, sharded):
            with pytest.raises(ValueError, match="behaviour"):
                env.step_async(np.full((n, 2), 9))  # nothing is sent
        assert np.array_equal(one.step(actions)[0], sharded.step(actions)[0])
    finally:
        sharded.close()


def test_step_async_keeps_the_actions_it_was_handed_and_step_wait_after_close_is_refused():
    n, per_space = 16, 8
    rng = np.random.default_rng(5)
    first, second = team_actions(rng, n), team_actions(rng, n)
    reference = RodBearingVecEnv(n, worlds_per_space=per_space, max_cycles=12)
    reference.reset(seed=2)
    expected = reference.step(first)[0]
    one = RodBearingVecEnv(n, worlds_per_space=per_space, max_cycles=12)
    sharded = RodBearingShardedVecEnv(n, workers=2, worlds_per_space=per_space, max_cycles=12)
    try:
        for env in (one, sharded):
            env.reset(seed=2)
            buffer = first.copy()
            env.step_async(buffer)
            buffer[:] = second  # the caller fills its buffer for the next step meanwhile
            buffer[0, 0] = -1  # even with an action step_async would have refused
            assert np.array_equal(env.step_wait()[0], expected)
            env.step_async(first)
            env.close()
            with pytest.raises(RuntimeError, match=r"step_wait\(\) called after close"):
                env.step_wait()
            with pytest.raises(RuntimeError, match="after close"):
                env.step_wait()
    finally:
        sharded.close()


def test_a_reset_refused_in_one_world_or_shard_leaves_the_env_to_be_reset_again(monkeypatch):
    from aimem_marl.vector import RodBearingLoopVecEnv

    n = 16
    loop = RodBearingLoopVecEnv(4, max_cycles=12)
    sharded = RodBearingShardedVecEnv(n, workers=2, worlds_per_space=8, max_cycles=12)
    try:
        for env, count in ((loop, 4), (sharded, n)):
            env.reset(seed=1)
            actions = np.zeros((count, 2), dtype=np.int64)
            env.step(actions)

            def refused(*_args, **_kwargs):
                raise ValueError("start='random': no clear start in 1000 tries")

            # The loop env's third world, the sharded env's own shard (the workers reset).
            target = loop.envs[2] if env is loop else sharded._local
            with monkeypatch.context() as patch:
                patch.setattr(target, "reset", refused)
                with pytest.raises(ValueError, match="no clear start"):
                    env.reset(seed=2)
            with pytest.raises(RuntimeError, match="before reset"):
                env.step(actions)
            env.reset(seed=2)  # a reset that succeeds: one episode in every world again
            env.step(actions)
    finally:
        sharded.close()
        loop.close()


def test_vector_env_shards_only_where_there_is_more_than_one_space():
    assert isinstance(vector_env(16, workers=2), RodBearingVecEnv)
    sharded = vector_env(32, workers=2)
    try:
        assert isinstance(sharded, RodBearingShardedVecEnv) and sharded.workers == 2
    finally:
        sharded.close()
    with pytest.raises(ValueError, match="workers"):
        vector_env(32, workers=0)


def test_errors_come_back_from_the_workers_and_bad_actions_step_no_world():
    sharded = RodBearingShardedVecEnv(8, workers=2, worlds_per_space=4)
    try:
        with pytest.raises(RuntimeError, match="before reset"):
            sharded.step(np.zeros((8, 2), dtype=int))
        # A bad option is refused by every shard; the worker's own ValueError is raised here.
        with pytest.raises(ValueError, match="start"):
            sharded.reset(seed=0, options={"start": "nowhere"})
        obs, infos = sharded.reset(seed=0)
        bad = np.zeros((8, 2), dtype=int)
        bad[6, 1] = 7
        with pytest.raises(ValueError, match=r"actions\[6, 1\].*no world was stepped"):
            sharded.step(bad)
        # Nothing stepped: the next step is the first of the episode everywhere.
        _, _, _, _, infos = sharded.step(np.zeros((8, 2), dtype=int))
        assert (infos["step"] == 1).all()
    finally:
        sharded.close()


def test_a_worker_that_dies_is_named_and_close_is_idempotent():
    sharded = RodBearingShardedVecEnv(8, workers=2, worlds_per_space=4)
    sharded.reset(seed=0)
    os.kill(sharded._processes[0].pid, signal.SIGKILL)
    sharded._processes[0].join(timeout=10)
    with pytest.raises(RuntimeError, match=r"worlds 4\.\.7 ended"):
        sharded.step(np.zeros((8, 2), dtype=int))
    sharded.close()
    sharded.close()


def test_closing_stops_every_worker():
    sharded = RodBearingShardedVecEnv(12, workers=3, worlds_per_space=4)
    processes = list(sharded._processes)
    assert len(processes) == 2 and all(p.is_alive() for p in processes)
    sharded.close()
    assert not any(p.is_alive() for p in processes)


def test_close_stops_the_workers_empties_the_local_shard_and_refuses_to_step():
    sharded = RodBearingShardedVecEnv(4, workers=2, worlds_per_space=2)
    sharded.reset(seed=0)
    sharded.step(np.zeros((4, 2), dtype=np.int64))
    local = sharded._local.worlds.spaces
    sharded.close()
    sharded.close()  # idempotent
    assert all(not space.bodies for space in local)
    assert not any(process.is_alive() for process in sharded._processes)
    with pytest.raises(RuntimeError, match="after close"):
        sharded.step(np.zeros((4, 2), dtype=np.int64))
    for call in (sharded.reset, sharded.state):
        with pytest.raises(RuntimeError, match=r"\(\) called after close\(\)"):
            call()
