"""IPPO/MAPPO: GAE and value normalisation by hand, learning, determinism, checkpoints, CLI."""

import json
import math
import threading

import numpy as np
import pytest
import torch

from aimem_marl.rod_bearing import OBS_DIM, STATE_DIM, RodBearingEnv
from controllers.baselines import ppo
from controllers.baselines.ppo import (
    CURVE_FIELDS,
    Args,
    PPOController,
    ValueNorm,
    build_networks,
    compute_gae,
    critic_inputs,
    huber,
    load_checkpoint,
    load_policy,
    load_training_state,
    train,
    update_actor,
    update_critic,
)
from controllers.reference import RandomPolicy
from experiments import cli
from experiments.common import run_episode
from experiments.evaluate import episode_seeds, evaluate, summarise

TINY = {
    "num_envs": 2,
    "num_steps": 32,
    "update_epochs": 2,
    "torch_threads": 1,
    "curriculum_steps": 0,
}


def test_gae_matches_hand_computed_values_with_truncation_and_termination():
    # t=0 ordinary; t=1 truncated (bootstrap from the final observation's value 0.9, but no
    # advantage flows back across the cut); t=2 terminated (no bootstrap).
    rewards = torch.tensor([1.0, 2.0, 3.0])
    values = torch.tensor([0.5, 0.4, 0.3])
    next_values = torch.tensor([0.4, 0.9, 0.7])
    terminated = torch.tensor([0.0, 0.0, 1.0])
    dones = torch.tensor([0.0, 1.0, 1.0])
    advantages, returns = compute_gae(rewards, values, next_values, terminated, dones, 0.9, 0.8)
    a2 = 3.0 - 0.3
    a1 = 2.0 + 0.9 * 0.9 - 0.4
    a0 = 1.0 + 0.9 * 0.4 - 0.5 + 0.9 * 0.8 * a1
    assert advantages.tolist() == pytest.approx([a0, a1, a2])
    assert returns.tolist() == pytest.approx([a0 + 0.5, a1 + 0.4, a2 + 0.3])


def test_gae_without_episode_ends_is_the_discounted_lambda_sum():
    rewards = torch.tensor([[1.0], [1.0]])
    values = torch.zeros((2, 1))
    next_values = torch.tensor([[0.0], [2.0]])
    zeros = torch.zeros((2, 1))
    advantages, _ = compute_gae(rewards, values, next_values, zeros, zeros, 0.5, 0.5)
    # A1 = 1 + 0.5 * 2 = 2;  A0 = 1 + 0.25 * A1 = 1.5
    assert advantages[:, 0].tolist() == pytest.approx([1.5, 2.0])


def test_value_norm_tracks_debiased_running_mean_and_variance_by_hand():
    norm = ValueNorm(beta=0.9)
    norm.update(torch.tensor([1.0, 2.0, 3.0]))
    mean, var = norm.stats()
    # One batch: the debiased statistics are the batch's own.
    assert mean.item() == pytest.approx(2.0)
    assert var.item() == pytest.approx(14 / 3 - 4)
    assert norm.normalize(torch.tensor([3.0])).item() == pytest.approx(1 / math.sqrt(2 / 3))
    norm.update(torch.tensor([5.0]))
    weight = 0.9 * 0.1 + 0.1
    m = (0.9 * 0.1 * 2.0 + 0.1 * 5.0) / weight
    s = (0.9 * 0.1 * 14 / 3 + 0.1 * 25.0) / weight
    mean, var = norm.stats()
    assert mean.item() == pytest.approx(m)
    assert var.item() == pytest.approx(s - m**2)
    x = torch.tensor([-3.0, 0.5, 7.0])
    assert torch.allclose(norm.denormalize(norm.normalize(x)), x, atol=1e-5)


def test_value_norm_floors_the_variance_of_constant_targets():
    norm = ValueNorm(beta=0.9)
    norm.update(torch.full((4,), 3.0))
    assert norm.stats()[1].item() == pytest.approx(1e-2)


def test_huber_is_quadratic_inside_delta_and_linear_outside():
    error = torch.tensor([0.5, -2.0, 30.0])
    assert huber(error, 10.0).tolist() == pytest.approx([0.125, 2.0, 10.0 * (30.0 - 5.0)])


def test_mappo_critic_sees_the_global_state_ippo_the_local_observation():
    obs = np.random.default_rng(0).random((3, 2, OBS_DIM)).astype(np.float32)
    state = np.random.default_rng(1).random((3, STATE_DIM)).astype(np.float32)
    mappo = critic_inputs("mappo", obs, state)
    ippo = critic_inputs("ippo", obs, None)
    assert mappo.shape == (3, 2, STATE_DIM + 2) and ippo.shape == (3, 2, OBS_DIM + 2)
    assert np.array_equal(mappo[:, 0, :STATE_DIM], state) and np.array_equal(
        mappo[:, 1, :STATE_DIM], state
    )
    assert np.array_equal(mappo[0, :, STATE_DIM:], np.eye(2))
    assert np.array_equal(ippo[:, 1, :OBS_DIM], obs[:, 1])


def _comparable(curve):
    return [
        {k: v for k, v in row.items() if k not in ("wall_time_s", "frames_per_s")} for row in curve
    ]


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_same_seed_gives_the_same_curve(algo):
    args = Args(algo=algo, total_steps=128, seed=3, env={"max_cycles": 20}, **TINY)
    first = train(args, progress=False).curve
    second = train(args, progress=False).curve
    assert _comparable(first) == _comparable(second)
    other = train(
        Args(algo=algo, total_steps=128, seed=4, env={"max_cycles": 20}, **TINY), progress=False
    )
    assert _comparable(other.curve) != _comparable(first)
    assert list(first[0]) == list(CURVE_FIELDS)


def test_the_same_run_writes_the_same_checkpoint_bytes(tmp_path):
    # torch names the archive inside a file after the file it writes: checkpoints are saved
    # through a handle, so no temporary file name (random) reaches their bytes.
    args = Args(algo="ippo", total_steps=128, seed=3, env={"max_cycles": 20}, **TINY)
    for name in ("a", "b"):
        train(args, out_dir=tmp_path / name, progress=False)
    # The training state aside: it records the run's wall time.
    files = sorted(
        p.relative_to(tmp_path / "a")
        for p in (tmp_path / "a").rglob("*.pt")
        if p.name != "train_state.pt"
    )
    assert [f.name for f in files if f.name == "final.pt"] == ["final.pt"]
    for file in files:
        assert (tmp_path / "a" / file).read_bytes() == (tmp_path / "b" / file).read_bytes(), file


def test_the_curve_does_not_depend_on_the_workers_stepping_the_worlds():
    # 32 worlds fill two spaces: --workers 2 steps them in two processes (aimem_marl.shards).
    args = {"algo": "mappo", "total_steps": 32 * 8 * 2, "num_envs": 32, "num_steps": 8}
    args |= {"curriculum_steps": 0, "checkpoint_every": 0, "env": {"max_cycles": 12}}
    one = train(Args(workers=1, **args), progress=False)
    two = train(Args(workers=2, **args), progress=False)
    assert _comparable(one.curve) == _comparable(two.curve)
    assert one.curve[-1]["episodes"] > 0
    assert 0.0 < one.env_time_s < one.wall_time_s and 0.0 < two.env_time_s < two.wall_time_s


def _summed_loss_update(args, nets, orders, minibatch, actor_batch, critic_batch):
    """The update as one backward pass of ``pg - ent_coef ent + vf_coef v`` per minibatch."""
    actor, critic = nets.actor, nets.critic
    actor_opt = torch.optim.Adam(actor.parameters(), lr=args.lr, eps=args.adam_eps)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=args.lr, eps=args.adam_eps)
    for order in orders:
        for begin in range(0, order.shape[0], minibatch):
            idx = order[begin : begin + minibatch]
            x, action, old_logprob, advantage = (t[idx] for t in actor_batch)
            critic_x, old_value, target = (t[idx] for t in critic_batch)
            logprob, entropy = actor.log_prob_entropy(x, action)
            ratio = (logprob - old_logprob).exp()
            clipped_ratio = ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)
            pg = -torch.min(ratio * advantage, clipped_ratio * advantage).mean()
            value = critic(critic_x)
            clipped = old_value + (value - old_value).clamp(-args.clip_coef, args.clip_coef)
            v = torch.max(
                huber(target - value, args.huber_delta), huber(target - clipped, args.huber_delta)
            ).mean()
            actor_opt.zero_grad()
            critic_opt.zero_grad()
            (pg - args.ent_coef * entropy.mean() + args.vf_coef * v).backward()
            torch.nn.utils.clip_grad_norm_(actor.parameters(), args.max_grad_norm)
            torch.nn.utils.clip_grad_norm_(critic.parameters(), args.max_grad_norm)
            actor_opt.step()
            critic_opt.step()


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_the_actor_and_critic_updates_apart_equal_one_pass_of_the_summed_loss(action_type):
    # Non-default coefficients, so that a factor lost or doubled shows.
    args = Args(env={"action_type": action_type}, ent_coef=0.03, vf_coef=0.7, max_grad_norm=0.5)
    rows, minibatch = 512, 128
    gen = torch.Generator().manual_seed(5)
    actor_in, critic_in = (
        torch.randn(rows, OBS_DIM + 2, generator=gen),
        torch.randn(rows, 25, generator=gen),
    )
    if action_type == "discrete":
        actions = torch.randint(0, 4, (rows,), generator=gen).float()
    else:
        actions = torch.randn(rows, 2, generator=gen)
    logprobs, advantages = torch.randn(rows, generator=gen) - 1.5, torch.randn(rows, generator=gen)
    values, targets = torch.randn(rows, generator=gen), torch.randn(rows, generator=gen)
    actor_batch, critic_batch = (
        (actor_in, actions, logprobs, advantages),
        (critic_in, values, targets),
    )
    orders = [torch.randperm(rows, generator=gen) for _ in range(3)]

    torch.manual_seed(0)
    reference = build_networks(args)
    torch.manual_seed(0)
    apart = build_networks(args)
    _summed_loss_update(args, reference, orders, minibatch, actor_batch, critic_batch)
    actor_opt = torch.optim.Adam(apart.actor.parameters(), lr=args.lr, eps=args.adam_eps)
    critic_opt = torch.optim.Adam(apart.critic.parameters(), lr=args.lr, eps=args.adam_eps)
    # The critic first: the order of the two does not matter.
    v_losses = update_critic(apart.critic, critic_opt, args, orders, minibatch, critic_batch)
    stats = update_actor(apart.actor, actor_opt, args, orders, minibatch, actor_batch)
    assert len(v_losses) == len(stats["pg"]) == 3 * rows // minibatch
    for mine, theirs in ((apart.actor, reference.actor), (apart.critic, reference.critic)):
        for (name, a), b in zip(
            mine.state_dict().items(), theirs.state_dict().values(), strict=True
        ):
            assert torch.equal(a, b), name
    start = next(iter(build_networks(args).actor.parameters()))
    assert not torch.equal(next(iter(apart.actor.parameters())), start)


def test_the_curve_and_weights_do_not_depend_on_the_update_threads(tmp_path, monkeypatch):
    args = {"algo": "mappo", "total_steps": 4 * 16 * 3, "num_envs": 4, "num_steps": 16}
    args |= {"curriculum_steps": 0, "checkpoint_every": 0, "env": {"max_cycles": 12}}
    # Which thread runs each critic update.
    critic_threads: list[str] = []

    def recording(*a, **k):
        critic_threads.append(threading.current_thread().name)
        return update_critic(*a, **k)

    monkeypatch.setattr(ppo, "update_critic", recording)
    runs = {}
    for threads in (1, 2):
        critic_threads.clear()
        out = tmp_path / f"threads{threads}"
        result = train(Args(update_threads=threads, **args), out, progress=False)
        runs[threads] = (
            _comparable(result.curve),
            load_checkpoint(out / "checkpoints" / "final.pt"),
        )
        main = threading.main_thread().name
        assert len(critic_threads) == 3
        assert all((name == main) == (threads == 1) for name in critic_threads), critic_threads
    assert runs[1][0] == runs[2][0]
    one, two = runs[1][1][1], runs[2][1][1]
    for net in ("actor", "critic", "value_norm"):
        a, b = getattr(one, net).state_dict(), getattr(two, net).state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a), net


@pytest.mark.parametrize("algo", ["mappo", "joint-ppo"])
def test_every_value_an_update_starts_from_is_the_critic_s_value_as_it_is(monkeypatch, algo):
    # The old values of the value clip (and of GAE) are the critic's at the rollout: the
    # first step's too, not the value its state had before the last update.
    args = {"algo": algo, "total_steps": 4 * 16 * 3, "num_envs": 4, "num_steps": 16}
    args |= {"curriculum_steps": 0, "checkpoint_every": 0, "env": {"max_cycles": 12}}
    gaps: list[float] = []

    def checking(critic, optimizer, a, orders, minibatch, batch):
        inputs, values, _ = batch
        with torch.no_grad():
            gaps.append(float((critic(inputs).reshape(-1) - values).abs().max()))
        return update_critic(critic, optimizer, a, orders, minibatch, batch)

    monkeypatch.setattr(ppo, "update_critic", checking)
    train(Args(update_threads=1, **args), progress=False)
    assert len(gaps) == 3 and max(gaps) < 1e-5, gaps


# An easy world: no rod drops, the target 1 m away.
EASY = {"grip_time": 1e9, "start_distance": 1.0, "max_cycles": 60}


def test_a_short_training_run_beats_random_on_an_easy_configuration(tmp_path):
    args = Args(
        algo="mappo",
        total_steps=12_288,
        seed=0,
        env=EASY,
        num_envs=8,
        num_steps=64,
        checkpoint_every=0,
        curriculum_steps=0,
    )
    result = train(args, out_dir=tmp_path, progress=False)
    env = RodBearingEnv(config=args.env_config())
    seeds = episode_seeds(0, 12)
    random = RandomPolicy(env, seed=0)
    random_return = np.mean([run_episode(env, random, seed=s)[0].episode_return for s in seeds])
    rows, _ = evaluate(load_policy(result.checkpoint), args.env_config(), seeds)
    learned = summarise(rows)
    assert learned["episode_return"] > random_return + 1.0
    assert learned["success_rate"] >= 0.5
    # The training curve itself improved too.
    assert result.curve[-1]["episode_return"] > result.curve[0]["episode_return"]


def test_checkpoint_round_trip_restores_every_weight_and_the_same_actions(tmp_path):
    args = Args(algo="mappo", total_steps=64, seed=1, env={"max_cycles": 20}, **TINY)
    result = train(args, out_dir=tmp_path, progress=False)
    payload = torch.load(result.checkpoint, weights_only=True)  # state_dicts and plain values
    assert payload["format"] == "aimem-ppo-v1" and payload["env_steps"] == result.env_steps
    loaded_args, nets, steps = load_checkpoint(result.checkpoint)
    assert loaded_args == args and steps == result.env_steps
    # The training state, written from the live networks at the last iteration beside the
    # checkpoint, holds the trained weights: the checkpoint restores every one of them.
    trained = load_training_state(result.state_path).networks
    for name in ("actor", "critic", "value_norm"):
        restored = getattr(nets, name).state_dict()
        assert restored.keys() == payload[name].keys() == trained[name].keys()
        assert all(torch.equal(restored[k], trained[name][k]) for k in restored), name
    # And training moved them: the initial weights (train seeds torch with args.seed, then
    # builds the networks) differ from the restored ones.
    torch.manual_seed(args.seed)
    initial = build_networks(args).actor.state_dict()
    restored = nets.actor.state_dict()
    assert any(not torch.equal(initial[k], restored[k]) for k in restored)
    # The checkpoint's controller is the trained actor: the same distribution over behaviours
    # and the same actions, step by step through an episode, as a controller built on the
    # trained weights themselves (and not the initial weights' distribution).
    trained_actor = build_networks(args).actor
    trained_actor.load_state_dict(trained["actor"])
    expected = PPOController(args, trained_actor)
    loaded = load_policy(result.checkpoint)
    env = RodBearingEnv(config=args.env_config())
    obs, infos = env.reset(seed=0)
    torch.manual_seed(args.seed)
    untrained = build_networks(args).actor.eval()
    steps = 0
    while env.agents:
        x = torch.from_numpy(
            ppo.with_agent_id(ppo.policy_inputs(args, np.stack([obs[a] for a in env.agents])))
        )
        with torch.no_grad():
            probs = loaded.actor.distribution(x).probs
            assert torch.equal(probs, expected.actor.distribution(x).probs)
            assert not torch.equal(probs, untrained.distribution(x).probs)
        actions = loaded(obs, infos)
        assert actions == expected(obs, infos)
        obs, _, _, _, infos = env.step(actions)
        steps += 1
    assert steps > 1


def test_curriculum_trains_first_in_the_forgiving_world_then_in_the_default_one():
    args = Args(algo="ippo", total_steps=256, seed=0, **{**TINY, "curriculum_steps": 128})
    phases = [row["phase"] for row in train(args, progress=False).curve]
    assert phases == ["curriculum", "curriculum", "main", "main"]
    assert args.curriculum_config().grip_time == 1e9 and args.env_config().grip_time == 0.4


def test_continuous_actions_train_and_act_within_the_wheel_limits(tmp_path):
    args = Args(
        algo="ippo",
        total_steps=64,
        seed=0,
        env={"action_type": "continuous", "max_cycles": 20},
        **TINY,
    )
    result = train(args, out_dir=tmp_path, progress=False)
    env = RodBearingEnv(config=args.env_config())
    policy = load_policy(result.checkpoint, deterministic=False, seed=0)
    obs, infos = env.reset(seed=0)
    for _ in range(10):
        actions = policy(obs, infos)
        assert all(
            a.shape == (2,) and np.abs(a).max() <= env.config.max_wheel_speed
            for a in actions.values()
        )
        obs, _, _, _, infos = env.step(actions)
        if not env.agents:
            break


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("algo", "qmix", "algo"),
        ("gamma", 1.5, "gamma"),
        ("num_envs", 0, "num_envs"),
        ("num_minibatches", 3, "num_minibatches"),
        ("update_threads", 3, "update_threads"),
        ("env", {"max_cycles": 0}, "max_cycles"),
    ],
)
def test_bad_arguments_raise_naming_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        Args(**{field: value})


def test_the_minibatches_divide_the_batch_of_policy_inputs():
    # Joint PPO has one policy input per world, the others one per robot.
    Args(algo="mappo", num_envs=1, num_steps=3, num_minibatches=2)  # 6 samples
    with pytest.raises(ValueError, match=r"num_minibatches.* num_envs \* num_steps \* 1 = 3"):
        Args(algo="joint-ppo", num_envs=1, num_steps=3, num_minibatches=2)


def test_cli_train_writes_config_curve_checkpoints_and_report(tmp_path, capsys):
    out = tmp_path / "run"
    code = cli.main(
        [
            "train",
            "--algo",
            "ippo",
            "--total-steps",
            "128",
            "--seed",
            "2",
            "--out",
            str(out),
            "--num-envs",
            "2",
            "--num-steps",
            "32",
            "--update-epochs",
            "1",
            "--env",
            "max_cycles=20",
            "--eval-episodes",
            "2",
            "--no-progress",
        ]
    )
    assert code == 0
    for name in (
        "config.json",
        "curve.csv",
        "curve.png",
        "summary.json",
        "REPORT.md",
        "checkpoints/final.pt",
    ):
        assert (out / name).is_file(), name
    config = json.loads((out / "config.json").read_text())
    assert config["kind"] == "training" and config["args"]["seed"] == 2
    assert config["env"]["max_cycles"] == 20
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] == 128 and summary["frames_per_s"] > 0
    assert "frames/s" in capsys.readouterr().out


def test_options_a_trainer_cannot_apply_are_refused_naming_them():
    from controllers.baselines.benchmarl import benchmarl_settings

    with pytest.raises(ValueError, match="Args.joint_action: expected 'shared' unless algo"):
        ppo.Args(algo="mappo", joint_action="product")
    for change, flag in (
        ({"antigen": True}, "--antigen"),
        ({"reward": "objective"}, "--reward objective"),
        ({"vector": "loop"}, "--vector loop"),
    ):
        with pytest.raises(ValueError, match=f"{flag}: not available with --trainer benchmarl"):
            benchmarl_settings(ppo.Args(algo="mappo", **change))
    assert benchmarl_settings(ppo.Args(algo="mappo"))["task"]["curriculum_steps"] == 100_000


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("aimem train: error: "), err
    return lines[0]


HUGE = str(10**26)


@pytest.mark.parametrize(
    "flag, field",
    [
        ("--num-steps", "Args.num_steps"),
        ("--num-envs", "Args.num_envs"),
        ("--hidden", "Args.hidden"),
        ("--torch-threads", "Args.torch_threads"),
        ("--total-steps", "Args.total_steps"),
        ("--update-epochs", "Args.update_epochs"),
    ],
)
def test_a_count_beyond_its_bound_is_one_line_and_writes_nothing(tmp_path, capsys, flag, field):
    out = tmp_path / "run"
    argv = "train --algo mappo --total-steps 128 --num-envs 2 --num-steps 16 --curriculum-steps 0"
    argv += f" --eval-episodes 0 --workers 1 --no-progress --out {out} {flag} {HUGE}"
    assert cli.main(argv.split()) == 2
    assert f"{field}: expected an integer in [" in _one_error_line(capsys)
    assert not out.exists()


def test_args_bound_the_rollout_that_the_buffers_hold():
    Args(num_envs=ppo.MAX_NUM_ENVS, num_steps=ppo.MAX_ROLLOUT_FRAMES // ppo.MAX_NUM_ENVS)
    with pytest.raises(ValueError, match="Args.num_steps: expected num_envs \\* num_steps <="):
        Args(num_envs=ppo.MAX_NUM_ENVS, num_steps=ppo.MAX_NUM_STEPS)


def test_a_run_that_fails_before_its_first_iteration_leaves_no_config(
    tmp_path, capsys, monkeypatch
):
    def fails(*_args, **_kwargs):
        raise ValueError("the worlds could not start")

    monkeypatch.setattr(ppo, "train", fails)
    out = tmp_path / "run"
    argv = "train --algo mappo --total-steps 64 --num-envs 2 --num-steps 16 --curriculum-steps 0"
    argv += f" --eval-episodes 0 --workers 1 --no-progress --out {out}"
    assert cli.main(argv.split()) == 2
    assert "the worlds could not start" in _one_error_line(capsys)
    assert not out.exists()
    out.mkdir()
    assert cli.main(argv.split()) == 2
    capsys.readouterr()
    assert list(out.iterdir()) == []  # empty as it was: the same command may run again


def test_curriculum_env_without_a_curriculum_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    argv = f"train --algo mappo --curriculum-env grip_time=5 --curriculum-steps 0 --out {out}"
    assert cli.main(argv.split()) == 2
    line = _one_error_line(capsys)
    assert "--curriculum-env grip_time=5: unused with --curriculum-steps 0" in line
    assert not out.exists()
