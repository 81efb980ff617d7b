"""IPPO and MAPPO on the rod-bearing problem, in one file (the manner of CleanRL's ``ppo.py``).

Read it top to bottom: the arguments (:class:`Args`, MAPPO's defaults), the networks
(:class:`Actor`, :class:`Critic`), value normalisation (:class:`ValueNorm`), advantages
(:func:`compute_gae`), then :func:`train`, whose loop is marked in phases: ROLLOUT, ADVANTAGE,
UPDATE, LOGGING. :func:`load_policy` turns a checkpoint into a controller for evaluation.

* **MAPPO** (Yu et al., NeurIPS 2022 D&B, arXiv 2103.01955): a centralised critic on the
  env's global state (``state()``, 23 values) joined to a one-hot agent id.
* **IPPO**: the same, with a local critic on the agent's own observation and id.
* **joint PPO** (``algo="joint-ppo"``): single-agent PPO on the joint action, one policy
  driving both robots from both robots' observations joined (30 values), with a critic on
  the same input. ``joint_action="shared"`` (default) chooses one of the four behaviours and
  both robots execute it: the joint immune controller's behaviour set, in which the rod cannot
  be pulled apart by disagreement; ``"product"`` chooses a behaviour per robot (16 actions).
  Discrete actions only.

Two options put a learner on the immune controllers' footing (:mod:`controllers.teams`):
``antigen=True`` appends the paper's 8-element antigen (bipolar) to each policy input, each
robot's own antigen computed from its own observation (:func:`controllers.observation.
robot_view`; joint PPO: the team's antigen from the infos, as the joint immune controller
reads it); ``reward="objective"`` replaces the distance term of the env's reward with the
immune controllers' objective ``J = D + kappa |bearing|``
(:func:`controllers.teams.objective`): ``progress_reward * (J_prev - J)`` each step, success,
drop and step terms unchanged.

Both share one actor (and one critic) between the two robots, told apart by the agent id;
normalise values with running statistics; use GAE, the clipped surrogate, a clipped Huber
value loss and gradient clipping, with the MAPPO paper's defaults (lr 5e-4, Adam eps 1e-5,
15 epochs, one minibatch, clip 0.2, entropy 0.01, value coefficient 1, Huber delta 10, max
grad norm 10, gamma 0.99, lambda 0.95, hidden 64, feature normalisation). Two departures:
MLP networks instead of the paper's recurrent ones (the observation is a complete pose), and
the value normaliser is updated once per rollout rather than once per minibatch.

**The curriculum.** Trained in the default world from the first step, both algorithms settle
within ~100k frames into a safe convention that never reaches the target: the robots
dither (forward/backward in turn, or one forward while the other backs) so that the rod is
never dropped, at a return of about -3 per episode against -10 for a drop, and the entropy
collapses before the coordinated turn-then-drive sequence is found (0% success after 1M
frames, measured). Exploring a sequence that needs both robots to pick the same behaviour step
after step is what independent sampling makes hard. So the first ``curriculum_steps`` frames
(default 100k) are trained with a rod that is never dropped (``grip_time = 1e9``): the robots
learn to turn to the target and drive, then in the default world they learn to do it in
step. Same networks, optimiser and hyperparameters throughout; the curve logs the phase.

What CleanRL's PettingZoo PPO gets wrong and this file does not: a *truncated* episode
(``max_cycles``) is bootstrapped with the critic's value of its final observation/state
(handed back by the batched env's autoreset), a *terminated* one with zero; and finished
episodes are logged (return, success, length).

Actions: ``discrete`` (the paper's four behaviours, a categorical policy) or ``continuous``
(wheel speeds, a Gaussian policy with a learned state-independent log std; samples are
clipped to ``[-1, 1]`` and scaled by ``max_wheel_speed`` for the env, the log-probability is
that of the unclipped sample).

Frames: one env step moves both robots; "frames" below are env steps (``agent steps`` are
twice that).

**Measured** (2-core VM, torch 2.13 CPU, 1 torch thread: 2 threads ran at half the rate;
default arguments, 3 seeds; greedy success over 100 default-scenario episodes):
MAPPO, 1M frames: 100% on every seed (last-5% training episodes 87-94%); IPPO, 1M frames:
72% (seed 0 never solves the N start), 100%, 100%; 2M frames: 100% on every seed
(training 92-98%). One training alone runs at ~2,300 frames/s (MAPPO) to ~2,650 (IPPO),
two side by side at ~2,200 each (1M frames in 7.5 min). Under a busy host (up to 60% CPU
steal) the same runs took 12-15 min (1M) and 27-28.5 min (2M, two side by side): under
30 min on 2 cores either way. Without the curriculum: 0% after 1M frames for both.
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical, Normal
from tqdm import tqdm

from aimem_marl import encoding
from aimem_marl.behaviours import N_BEHAVIOURS
from aimem_marl.config import RodBearingConfig
from aimem_marl.rod_bearing import AGENTS, OBS_DIM, STATE_DIM
from aimem_marl.vector import VECTORS, RodBearingLoopVecEnv, RodBearingVecEnv, vector_env
from controllers.observation import robot_view
from controllers.teams import default_bearing_weight, objective

ALGOS: tuple[str, ...] = ("mappo", "ippo", "joint-ppo")
REWARDS: tuple[str, ...] = ("env", "objective")
JOINT_ACTIONS: tuple[str, ...] = ("shared", "product")
ANTIGEN_DIM = 8
CHECKPOINT_FORMAT = "aimem-ppo-v1"
TRAIN_STATE_FORMAT = "aimem-ppo-train-state-v1"
# Where a run folder keeps its training state (``--resume``), beside the policy checkpoints.
TRAIN_STATE_FILE = "checkpoints/train_state.pt"
CURVE_FIELDS: tuple[str, ...] = (
    "iteration",
    "phase",
    "env_steps",
    "wall_time_s",
    "episodes",
    "episode_return",
    "success_rate",
    "episode_length",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "frames_per_s",
)


# ================================================================ ARGUMENTS
@dataclass(frozen=True)
class Args:
    """Everything one training run depends on (saved next to its results)."""

    algo: str = "mappo"
    """``mappo`` (centralised critic on the global state) or ``ippo`` (local critic)."""
    seed: int = 0
    total_steps: int = 1_000_000
    """Env steps (frames) to train for, curriculum included; rounded up to whole iterations.
    Enough for MAPPO; IPPO needed 2M on one seed of three (module docstring)."""
    num_envs: int = 16
    """Worlds stepped together (``--envs``; :mod:`aimem_marl.vector`)."""
    vector: str = "batched"
    """How the worlds are stepped: ``batched`` (:class:`aimem_marl.vector.RodBearingVecEnv`,
    shared spaces, numpy) or ``loop`` (:class:`aimem_marl.vector.RodBearingLoopVecEnv`, one
    single env after another); the same worlds to a tolerance (aimem_marl.vector)."""
    num_steps: int = 128
    """Rollout length per world per iteration: a batch is num_envs * num_steps * 2 samples."""
    env: dict[str, Any] = field(default_factory=dict)
    """Fields of :class:`RodBearingConfig` (``start``, ``action_type``, ``max_cycles``, ...)."""
    curriculum_steps: int = 100_000
    """Env steps trained first in a forgiving world (``env`` updated by ``curriculum_env``);
    0 trains in ``env`` from the start (see the module docstring for why the default is not)."""
    curriculum_env: dict[str, Any] = field(default_factory=lambda: {"grip_time": 1e9})
    """What the forgiving world changes; by default a rod that is never dropped."""
    lr: float = 5e-4
    adam_eps: float = 1e-5
    update_epochs: int = 15
    num_minibatches: int = 1
    clip_coef: float = 0.2
    """Clip of the policy ratio and of the value change (MAPPO's value clipping)."""
    ent_coef: float = 0.01
    vf_coef: float = 1.0
    huber_delta: float = 10.0
    max_grad_norm: float = 10.0
    gamma: float = 0.99
    gae_lambda: float = 0.95
    hidden: int = 64
    value_norm: bool = True
    feature_norm: bool = True
    """LayerNorm on the networks' inputs (MAPPO's ``use_feature_normalization``)."""
    log_std_init: float = -0.5
    """Initial log std of the Gaussian policy (continuous actions), in units of max speed."""
    torch_threads: int = 1
    checkpoint_every: int = 50
    """Iterations between checkpoints (0: only the final one)."""
    antigen: bool = False
    """Append the paper's antigen (bipolar, 8 values) to each policy input (module docstring)."""
    reward: str = "env"
    """``env`` (the env's distance-based reward) or ``objective`` (its distance term replaced
    by the immune controllers' objective J = D + kappa |bearing|)."""
    joint_action: str = "shared"
    """joint PPO only: ``shared`` (one behaviour both robots execute) or ``product``."""

    def __post_init__(self) -> None:
        def require(ok: bool, name: str, expected: str) -> None:
            if not ok:
                raise ValueError(f"Args.{name}: expected {expected}, got {getattr(self, name)!r}")

        def integer(name: str, low: int) -> None:
            value = getattr(self, name)
            ok = isinstance(value, int) and not isinstance(value, bool) and value >= low
            require(ok, name, f"an integer >= {low}")

        def number(name: str, low: float, high: float = math.inf, open_low: bool = False) -> None:
            value = getattr(self, name)
            ok = (
                isinstance(value, int | float)
                and not isinstance(value, bool)
                and math.isfinite(value)
            )
            ok = ok and (value > low if open_low else value >= low) and value <= high
            bracket = "(" if open_low else "["
            require(ok, name, f"a finite number in {bracket}{low}, {high}]")

        require(self.algo in ALGOS, "algo", f"one of {ALGOS}")
        require(self.vector in VECTORS, "vector", f"one of {VECTORS}")
        require(self.reward in REWARDS, "reward", f"one of {REWARDS}")
        require(self.joint_action in JOINT_ACTIONS, "joint_action", f"one of {JOINT_ACTIONS}")
        require(isinstance(self.antigen, bool), "antigen", "a bool")
        integer("seed", 0)
        for name in ("total_steps", "num_envs", "num_steps", "update_epochs", "num_minibatches"):
            integer(name, 1)
        integer("hidden", 1)
        integer("torch_threads", 1)
        integer("checkpoint_every", 0)
        integer("curriculum_steps", 0)
        for name in ("env", "curriculum_env"):
            value = getattr(self, name)
            ok = isinstance(value, dict) and all(isinstance(k, str) for k in value)
            require(ok, name, "a dict of RodBearingConfig fields")
        number("lr", 0.0, open_low=True)
        number("adam_eps", 0.0, open_low=True)
        number("clip_coef", 0.0, open_low=True)
        number("ent_coef", 0.0)
        number("vf_coef", 0.0)
        number("huber_delta", 0.0, open_low=True)
        number("max_grad_norm", 0.0, open_low=True)
        number("gamma", 0.0, 1.0)
        number("gae_lambda", 0.0, 1.0)
        number("log_std_init", -10.0, 2.0)
        require(isinstance(self.value_norm, bool), "value_norm", "a bool")
        require(isinstance(self.feature_norm, bool), "feature_norm", "a bool")
        samples = self.num_envs * self.num_steps * len(AGENTS)
        require(
            samples % self.num_minibatches == 0,
            "num_minibatches",
            f"a divisor of the batch size num_envs * num_steps * 2 = {samples}",
        )
        self.env_config()  # names a bad env field
        require(
            self.algo != "joint-ppo" or self.env_config().action_type == "discrete",
            "algo",
            "mappo or ippo with continuous actions (joint-ppo acts on the discrete behaviours)",
        )
        curriculum = self.curriculum_config()
        require(
            curriculum.action_type == self.env_config().action_type,
            "curriculum_env",
            "the same action_type as env",
        )

    def env_config(self) -> RodBearingConfig:
        """The world trained in (after any curriculum) and evaluated in."""
        return RodBearingConfig.from_kwargs(**self.env)

    def curriculum_config(self) -> RodBearingConfig:
        """The forgiving world of the first ``curriculum_steps``."""
        return RodBearingConfig.from_kwargs(**{**self.env, **self.curriculum_env})

    @property
    def iterations(self) -> int:
        return math.ceil(self.total_steps / (self.num_envs * self.num_steps))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Args:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


# ================================================================= NETWORKS
def layer(n_in: int, n_out: int, gain: float) -> nn.Linear:
    """A linear layer with orthogonal weights of ``gain`` and zero bias (MAPPO's init)."""
    linear = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(linear.weight, gain)
    nn.init.zeros_(linear.bias)
    return linear


def mlp(n_in: int, hidden: int, feature_norm: bool) -> nn.Sequential:
    relu_gain = nn.init.calculate_gain("relu")
    norm: nn.Module = nn.LayerNorm(n_in) if feature_norm else nn.Identity()
    return nn.Sequential(
        norm, layer(n_in, hidden, relu_gain), nn.ReLU(), layer(hidden, hidden, relu_gain), nn.ReLU()
    )


class Actor(nn.Module):
    """The shared policy: observation + one-hot agent id -> action distribution."""

    def __init__(
        self,
        n_in: int,
        hidden: int,
        feature_norm: bool,
        discrete: bool,
        n_out: int,
        log_std_init: float,
    ) -> None:
        super().__init__()
        self.discrete = discrete
        self.body = mlp(n_in, hidden, feature_norm)
        self.head = layer(hidden, n_out, 0.01)
        if not discrete:
            self.log_std = nn.Parameter(torch.full((n_out,), float(log_std_init)))

    def distribution(self, x: torch.Tensor) -> Categorical | Normal:
        out = self.head(self.body(x))
        if self.discrete:
            return Categorical(logits=out)
        return Normal(out, self.log_std.exp().expand_as(out))

    def log_prob_entropy(
        self, x: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Log-probability of ``action`` and the policy's entropy, per sample."""
        if self.discrete:
            # The categorical by hand: torch.distributions costs more than the network here.
            log_p = torch.log_softmax(self.head(self.body(x)), dim=-1)
            taken = log_p.gather(-1, action.long().unsqueeze(-1)).squeeze(-1)
            return taken, -(log_p.exp() * log_p).sum(-1)
        dist = self.distribution(x)
        return dist.log_prob(action).sum(-1), dist.entropy().sum(-1)

    def act(
        self, x: torch.Tensor, deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(action, log-probability)``; deterministic: the mode (argmax or mean)."""
        if self.discrete:
            log_p = torch.log_softmax(self.head(self.body(x)), dim=-1)
            if deterministic:
                action = log_p.argmax(-1)
            else:
                flat = torch.multinomial(log_p.exp().reshape(-1, log_p.shape[-1]), 1)
                action = flat.reshape(log_p.shape[:-1])
            return action, log_p.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        dist = self.distribution(x)
        action = dist.mean if deterministic else dist.sample()
        return action, dist.log_prob(action).sum(-1)


class Critic(nn.Module):
    """The shared value function, in normalised units (see :class:`ValueNorm`)."""

    def __init__(self, n_in: int, hidden: int, feature_norm: bool) -> None:
        super().__init__()
        self.body = mlp(n_in, hidden, feature_norm)
        self.head = layer(hidden, 1, 1.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.body(x)).squeeze(-1)


class ValueNorm(nn.Module):
    """Running mean and variance of the value targets, debiased (MAPPO's ``ValueNorm``).

    After each batch ``x``: ``m <- beta m + (1 - beta) mean(x)``, ``s <- beta s + (1 - beta)
    mean(x^2)``, ``w <- beta w + (1 - beta)``; the statistics are ``mu = m / w`` and
    ``var = max(s / w - mu^2, 1e-2)``. The critic learns ``(G - mu) / sqrt(var)``.
    """

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5) -> None:
        super().__init__()
        self.beta = beta
        self.epsilon = epsilon
        self.register_buffer("running_mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("running_mean_sq", torch.zeros((), dtype=torch.float64))
        self.register_buffer("debiasing_term", torch.zeros((), dtype=torch.float64))

    def stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        weight = self.debiasing_term.clamp(min=self.epsilon)
        mean = self.running_mean / weight
        mean_sq = self.running_mean_sq / weight
        return mean, (mean_sq - mean**2).clamp(min=1e-2)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.detach().to(torch.float64)
        self.running_mean.mul_(self.beta).add_((1 - self.beta) * x.mean())
        self.running_mean_sq.mul_(self.beta).add_((1 - self.beta) * (x**2).mean())
        self.debiasing_term.mul_(self.beta).add_(1 - self.beta)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.stats()
        return ((x.to(torch.float64) - mean) / var.sqrt()).to(x.dtype)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.stats()
        return (x.to(torch.float64) * var.sqrt() + mean).to(x.dtype)


# =============================================================== ADVANTAGES
def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    terminated: torch.Tensor,
    dones: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a rollout; returns ``(advantages, returns)``.

    All arguments have the time axis first. ``values[t] = V(s_t)``; ``next_values[t]`` is the
    value of the state that step ``t`` led to *in the same episode*: ``V(s_{t+1})`` normally,
    the value of the final observation when the episode was truncated there (the env has
    already reset). ``terminated[t]`` zeroes the bootstrap (a true end: no future reward);
    ``dones[t]`` (terminated or truncated) stops the advantage from flowing back across an
    episode boundary:

    ``delta_t = r_t + gamma (1 - terminated_t) next_values_t - values_t``,
    ``A_t = delta_t + gamma lambda (1 - dones_t) A_{t+1}``, ``returns = A + values``.
    """
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    not_terminated = 1.0 - terminated.to(rewards.dtype)
    not_done = 1.0 - dones.to(rewards.dtype)
    for t in reversed(range(rewards.shape[0])):
        delta = rewards[t] + gamma * not_terminated[t] * next_values[t] - values[t]
        last = delta + gamma * gae_lambda * not_done[t] * last
        advantages[t] = last
    return advantages, advantages + values


def huber(error: torch.Tensor, delta: float) -> torch.Tensor:
    """Elementwise Huber loss: quadratic within ``delta``, linear outside."""
    absolute = error.abs()
    return torch.where(absolute <= delta, 0.5 * error**2, delta * (absolute - 0.5 * delta))


# ================================================================ THE AGENT
@dataclass
class Networks:
    actor: Actor
    critic: Critic
    value_norm: ValueNorm


def policy_agents(args: Args) -> int:
    """How many policy inputs one world gives: 1 for joint PPO, one per robot otherwise."""
    return 1 if args.algo == "joint-ppo" else len(AGENTS)


def policy_input_dim(args: Args) -> int:
    """Width of a policy input before the agent id (:func:`policy_inputs`)."""
    width = OBS_DIM * len(AGENTS) if args.algo == "joint-ppo" else OBS_DIM
    return width + (ANTIGEN_DIM if args.antigen else 0)


def n_policy_actions(args: Args) -> int:
    """Categorical size (discrete) or action width (continuous) of the policy's output."""
    if args.env_config().action_type != "discrete":
        return 2
    if args.algo == "joint-ppo" and args.joint_action == "product":
        return N_BEHAVIOURS ** len(AGENTS)
    return N_BEHAVIOURS


def build_networks(args: Args) -> Networks:
    cfg = args.env_config()
    n_policy = policy_agents(args)
    discrete = cfg.action_type == "discrete"
    actor = Actor(
        policy_input_dim(args) + n_policy,
        args.hidden,
        args.feature_norm,
        discrete,
        n_policy_actions(args),
        args.log_std_init,
    )
    critic_in = (STATE_DIM if args.algo == "mappo" else policy_input_dim(args)) + n_policy
    critic = Critic(critic_in, args.hidden, args.feature_norm)
    return Networks(actor, critic, ValueNorm())


def robot_antigens(observations: np.ndarray) -> np.ndarray:
    """Each robot's bipolar antigen from its own observation: ``(..., A, 15) -> (..., A, 8)``."""
    flat = np.asarray(observations).reshape(-1, OBS_DIM)
    antigens = np.array([robot_view(o).antigen("bipolar") for o in flat], dtype=np.float32)
    return antigens.reshape(*np.shape(observations)[:-1], ANTIGEN_DIM)


def team_situation(observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The team's target bearing ``(...,)`` and bipolar antigen ``(..., 8)`` from the robots'
    observations ``(..., A, 15)``: the team heading is the circular mean of the robots'
    headings (as the env's ``heading`` info), the bearing robot 0's bearing from the robots'
    midpoint turned into that heading's frame; equal to the env's ``bearing`` and
    ``antigen_bipolar`` infos up to float32 rounding when ``obs_noise = 0``."""
    obs = np.asarray(observations, dtype=np.float64)
    flat = obs.reshape(-1, *obs.shape[-2:])
    bearings = np.empty(len(flat))
    antigens = np.empty((len(flat), ANTIGEN_DIM), dtype=np.float32)
    for i, robots in enumerate(flat):
        heading = math.atan2(robots[:, 3].sum(), robots[:, 2].sum())
        first = robot_view(robots[0])
        bearings[i] = encoding.wrap_angle(first.bearing + first.heading - heading)
        antigens[i] = encoding.DEFAULT_CODE.encode(
            encoding.team_status(heading), encoding.target_status(bearings[i]), "bipolar"
        )
    return bearings.reshape(obs.shape[:-2]), antigens.reshape(*obs.shape[:-2], ANTIGEN_DIM)


def policy_inputs(args: Args, observations: np.ndarray) -> np.ndarray:
    """The policy's inputs before the agent id, ``(..., A', D)``, from the robots' observations
    ``(..., A, 15)``."""
    x = np.asarray(observations, dtype=np.float32)
    if args.algo == "joint-ppo":
        joined = x.reshape(*x.shape[:-2], 1, x.shape[-2] * x.shape[-1])
        if args.antigen:
            team = team_situation(x)[1][..., None, :]
            joined = np.concatenate([joined, team], axis=-1)
        x = joined
    elif args.antigen:
        x = np.concatenate([x, robot_antigens(x)], axis=-1)
    return x


def robot_actions(args: Args, actions: np.ndarray) -> np.ndarray:
    """Policy actions ``(..., A')`` -> one behaviour per robot ``(..., A)`` (joint PPO)."""
    if args.algo != "joint-ppo":
        return actions
    joint = np.asarray(actions)[..., 0]
    if args.joint_action == "shared":
        per_robot = [joint] * len(AGENTS)
    else:
        per_robot = [
            (joint // N_BEHAVIOURS ** (len(AGENTS) - 1 - i)) % N_BEHAVIOURS
            for i in range(len(AGENTS))
        ]
    return np.stack(per_robot, axis=-1)


def objective_shaping(
    args: Args, bearing_before: np.ndarray, bearing_after: np.ndarray
) -> np.ndarray:
    """What ``reward="objective"`` adds to the env's reward: ``progress_reward`` times the
    bearing term's fall, ``kappa (|b_prev| - |b|)``, which with the env's ``D_prev - D``
    makes ``J_prev - J`` (:func:`controllers.teams.objective`); zero for ``reward="env"``."""
    if args.reward != "objective":
        return np.zeros(np.shape(bearing_after))
    cfg = args.env_config()
    kappa = default_bearing_weight(cfg)
    before = objective(0.0, np.asarray(bearing_before), kappa)
    after = objective(0.0, np.asarray(bearing_after), kappa)
    return cfg.progress_reward * (before - after)


def with_agent_id(x: np.ndarray) -> np.ndarray:
    """Join a one-hot agent id to per-agent inputs ``(..., A, D)`` -> ``(..., A, D + A)``."""
    n_agents = x.shape[-2]
    ids = np.broadcast_to(np.eye(n_agents, dtype=np.float32), (*x.shape[:-1], n_agents))
    return np.concatenate([x.astype(np.float32, copy=False), ids], axis=-1)


def critic_inputs(algo: str, observations: np.ndarray, states: np.ndarray | None) -> np.ndarray:
    """MAPPO: the global state per agent, with its id; IPPO: the agent's own observation."""
    if algo == "mappo":
        assert states is not None, "MAPPO's critic needs the global state"
        n_agents = observations.shape[-2]
        per_agent = np.repeat(states[..., None, :], n_agents, axis=-2)
        return with_agent_id(per_agent)
    return with_agent_id(observations)


def env_actions(actions: np.ndarray, discrete: bool, max_wheel_speed: float) -> np.ndarray:
    """What the env is sent: behaviours as ints, or Gaussian samples clipped and scaled to m/s."""
    if discrete:
        return actions.astype(np.int64)
    return (np.clip(actions, -1.0, 1.0) * max_wheel_speed).astype(np.float32)


# ============================================================== CHECKPOINTS
def save_checkpoint(
    path: str | os.PathLike[str], args: Args, nets: Networks, env_steps: int
) -> Path:
    """``state_dict``s and plain values only (loadable with ``weights_only=True``), atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "args": args.to_dict(),
        "env_config": args.env_config().to_dict(),
        "env_steps": int(env_steps),
        "actor": nets.actor.state_dict(),
        "critic": nets.critic.state_dict(),
        "value_norm": nets.value_norm.state_dict(),
    }
    return _atomic_torch_save(payload, path)


def _atomic_torch_save(payload: dict[str, Any], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _torch_load(path: Path, what: str) -> dict[str, Any]:
    """A torch file as a dict, without pickle; a missing, empty or damaged file raises one line."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what}")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: not a {what}: the file is empty")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many kinds for a damaged zip or pickle
        detail = str(error).strip().splitlines()[0] if str(error).strip() else ""
        raise ValueError(
            f"{path}: not a readable {what} ({type(error).__name__}: {detail[:200]})"
        ) from error
    if not isinstance(payload, dict):
        raise ValueError(f"{path}: not a {what}: it holds a {type(payload).__name__}")
    return payload


def _require_keys(payload: dict[str, Any], keys: tuple[str, ...], path: Path, what: str) -> None:
    missing = [key for key in keys if key not in payload]
    if missing:
        raise ValueError(f"{path}: {what} lacks {', '.join(repr(k) for k in missing)}")


def _load_module_state(module: nn.Module, state: Any, path: Path, name: str) -> None:
    """Load ``state`` into ``module`` after checking every key, shape and value (one line)."""
    expected = module.state_dict()
    if not isinstance(state, dict):
        raise ValueError(f"{path}: {name} is a {type(state).__name__}, expected a state_dict")
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise ValueError(
            f"{path}: {name} does not fit these networks (missing {missing}, unexpected "
            f"{unexpected})"
        )
    for key, tensor in expected.items():
        value = state[key]
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"{path}: {name}.{key} is a {type(value).__name__}, not a tensor")
        if value.shape != tensor.shape:
            raise ValueError(
                f"{path}: {name}.{key} has shape {tuple(value.shape)}, expected "
                f"{tuple(tensor.shape)}"
            )
        if value.is_floating_point() and not torch.isfinite(value).all():
            raise ValueError(f"{path}: {name}.{key} holds NaN or infinite values")
    module.load_state_dict(state)


def _args_from(payload: dict[str, Any], path: Path) -> Args:
    if not isinstance(payload.get("args"), dict):
        raise ValueError(f"{path}: 'args' is not a dict of training arguments")
    try:
        return Args.from_dict(payload["args"])
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: invalid training arguments: {error}") from error


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[Args, Networks, int]:
    """``(args, networks, env_steps)`` of a checkpoint written by :func:`save_checkpoint`.

    Read with ``weights_only=True``; a file that is empty, truncated or not a checkpoint, that
    lacks a key, holds a tensor of the wrong shape or a weight that is NaN raises a
    ValueError of one line naming the file and the problem.
    """
    path = Path(path)
    payload = _torch_load(path, "checkpoint")
    if payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not an {CHECKPOINT_FORMAT} checkpoint")
    _require_keys(payload, ("args", "env_steps", "actor", "critic", "value_norm"), path, "it")
    args = _args_from(payload, path)
    nets = build_networks(args)
    _load_module_state(nets.actor, payload["actor"], path, "actor")
    _load_module_state(nets.critic, payload["critic"], path, "critic")
    _load_module_state(nets.value_norm, payload["value_norm"], path, "value_norm")
    steps = payload["env_steps"]
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ValueError(f"{path}: env_steps is {steps!r}, expected an integer >= 0")
    return args, nets, steps


class PPOController:
    """A trained actor as a controller: ``reset()``, ``controller(observations, infos) -> actions``.

    ``deterministic`` (default) takes the policy's mode: argmax behaviour / mean wheel speeds.
    """

    def __init__(self, args: Args, actor: Actor, deterministic: bool = True, seed: int = 0) -> None:
        self.args = args
        self.actor = actor.eval()
        self.deterministic = deterministic
        cfg = args.env_config()
        self.discrete = cfg.action_type == "discrete"
        self.max_wheel_speed = cfg.max_wheel_speed
        self.generator = torch.Generator().manual_seed(seed)

    def reset(self) -> None:
        """No episode state (the actor is a feed-forward network)."""

    @torch.no_grad()
    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, Any]:
        obs = np.stack([observations[agent] for agent in AGENTS])
        x = torch.from_numpy(with_agent_id(policy_inputs(self.args, obs)))
        if self.deterministic:
            action, _ = self.actor.act(x, deterministic=True)
        else:
            dist = self.actor.distribution(x)
            if self.discrete:
                action = torch.multinomial(dist.probs, 1, generator=self.generator).squeeze(-1)
            else:
                noise = torch.randn(dist.mean.shape, generator=self.generator)
                action = dist.mean + dist.stddev * noise
        sent = env_actions(action.numpy(), self.discrete, self.max_wheel_speed)
        sent = robot_actions(self.args, sent)
        if self.discrete:
            return {agent: int(sent[i]) for i, agent in enumerate(AGENTS)}
        return {agent: sent[i] for i, agent in enumerate(AGENTS)}


def load_policy(
    path: str | os.PathLike[str], deterministic: bool = True, seed: int = 0
) -> PPOController:
    """The controller of a checkpoint (see :class:`PPOController`)."""
    args, nets, _ = load_checkpoint(path)
    return PPOController(args, nets.actor, deterministic=deterministic, seed=seed)


# ==================================================================== TRAIN
@dataclass
class TrainResult:
    curve: list[dict[str, Any]]
    env_steps: int
    wall_time_s: float
    frames_per_s: float
    checkpoint: Path | None
    interrupted: bool = False
    """True when ``stop()`` ended the run early (its state is in ``state_path``)."""
    state_path: Path | None = None


# ============================================================ RESUMING A RUN
@dataclass
class TrainingState:
    """Everything that continues a run from an iteration boundary as if it had never stopped.

    Networks, optimisers, the value normaliser, torch's random state and the curve so far,
    plus the worlds: pymunk spaces cannot be snapshotted exactly (NOTES.md §3), so the
    worlds of the current phase are rebuilt from their seeds and ``actions`` (every action
    sent to them in this phase, time first) is replayed through them; the replay is checked
    against the saved inputs of the next rollout (``actor_in``, ``critic_in``).
    """

    args: Args
    iteration: int
    env_steps: int
    phase: int
    wall_time_s: float
    curve: list[dict[str, Any]]
    networks: dict[str, Any]
    optimizers: dict[str, Any]
    torch_rng: torch.Tensor
    actions: torch.Tensor
    actor_in: torch.Tensor
    critic_in: torch.Tensor
    value: torch.Tensor


def save_training_state(path: str | os.PathLike[str], state: TrainingState) -> Path:
    """Write a :class:`TrainingState` atomically (plain values and tensors: no pickle)."""
    payload = {
        "format": TRAIN_STATE_FORMAT,
        **{f.name: getattr(state, f.name) for f in fields(TrainingState)},
    }
    payload["args"] = state.args.to_dict()
    return _atomic_torch_save(payload, Path(path))


def load_training_state(path: str | os.PathLike[str]) -> TrainingState:
    """A :class:`TrainingState` from :func:`save_training_state`'s file; a bad one raises."""
    path = Path(path)
    payload = _torch_load(path, "training state")
    if payload.get("format") != TRAIN_STATE_FORMAT:
        raise ValueError(f"{path}: not an {TRAIN_STATE_FORMAT} file")
    names = tuple(f.name for f in fields(TrainingState))
    _require_keys(payload, names, path, "the training state")
    args = _args_from(payload, path)
    for name in ("iteration", "env_steps", "phase"):
        value = payload[name]
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{path}: {name} is {value!r}, expected an integer >= 0")
    if payload["iteration"] > args.iterations:
        raise ValueError(f"{path}: iteration {payload['iteration']} > {args.iterations}")
    for name in ("torch_rng", "actions", "actor_in", "critic_in", "value"):
        if not isinstance(payload[name], torch.Tensor):
            raise ValueError(f"{path}: {name} is not a tensor")
    n, a = args.num_envs, len(AGENTS)
    if payload["actor_in"].shape != (n, a, OBS_DIM + a):
        raise ValueError(f"{path}: actor_in has shape {tuple(payload['actor_in'].shape)}")
    if payload["value"].shape != (n, a):
        raise ValueError(f"{path}: value has shape {tuple(payload['value'].shape)}")
    if payload["actions"].ndim < 3 or tuple(payload["actions"].shape[1:3]) != (n, a):
        raise ValueError(f"{path}: actions has shape {tuple(payload['actions'].shape)}")
    if not isinstance(payload["curve"], list) or len(payload["curve"]) != payload["iteration"]:
        raise ValueError(f"{path}: the curve does not have one row per iteration done")
    for name in ("networks", "optimizers"):
        if not isinstance(payload[name], dict):
            raise ValueError(f"{path}: {name} is not a dict")
    return TrainingState(**{**{k: payload[k] for k in names}, "args": args})


def write_curve(path: str | os.PathLike[str], rows: list[dict[str, Any]]) -> Path:
    """The learning curve as CSV (atomically: a temporary file, then a rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=CURVE_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)
    return path


def train(
    args: Args,
    out_dir: str | os.PathLike[str] | None = None,
    progress: bool = True,
    on_log: Callable[[dict[str, Any]], None] | None = None,
    resume: TrainingState | None = None,
    stop: Callable[[], bool] | None = None,
    checkpoint_minutes: float = 5.0,
) -> TrainResult:
    """Train ``args.algo``; with ``out_dir``, write ``curve.csv`` and ``checkpoints/*.pt`` there.

    ``on_log(row)`` is called after every iteration with that iteration's curve row
    (:data:`CURVE_FIELDS`). Same ``args`` (seed included), same curve, wall time aside.

    With ``out_dir``, the training state (:class:`TrainingState`) is written to
    :data:`TRAIN_STATE_FILE` every ``checkpoint_minutes`` (0: every iteration), at the end,
    and when ``stop()`` (asked after every iteration) returns True, which also ends the run
    (``interrupted``). ``resume`` continues from such a state: the run then ends with the
    same weights and curve as one that never stopped.
    """
    if resume is not None and resume.args != args:
        raise ValueError("train(resume=...): the state was saved by a run with other arguments")
    torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    # Argument checks in every distribution call cost ~10% of the rollout; inputs are ours.
    torch.distributions.Distribution.set_default_validate_args(False)
    out = Path(out_dir) if out_dir is not None else None
    cfg = args.env_config()
    discrete = cfg.action_type == "discrete"
    n_envs, n_steps, n_agents = args.num_envs, args.num_steps, policy_agents(args)
    mappo = args.algo == "mappo"

    def bearings_after(obs: np.ndarray, infos: dict[str, Any]) -> np.ndarray:
        """The team's bearing after a step: at the final observation where a world finished."""
        robots = np.where(infos["_final"][:, None, None], infos["final_observation"], obs)
        return team_situation(robots)[0]

    nets = build_networks(args)
    actor, critic, value_norm = nets.actor, nets.critic, nets.value_norm
    actor_opt = torch.optim.Adam(actor.parameters(), lr=args.lr, eps=args.adam_eps)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=args.lr, eps=args.adam_eps)

    # Rollout storage, time first: (T, N, A, ...).
    actor_in_dim = policy_input_dim(args) + n_agents
    critic_in_dim = (STATE_DIM if mappo else policy_input_dim(args)) + n_agents
    action_shape = () if discrete else (2,)
    buf_actor_in = torch.zeros((n_steps, n_envs, n_agents, actor_in_dim))
    buf_critic_in = torch.zeros((n_steps, n_envs, n_agents, critic_in_dim))
    buf_actions = torch.zeros((n_steps, n_envs, n_agents, *action_shape))
    buf_logprobs = torch.zeros((n_steps, n_envs, n_agents))
    buf_values = torch.zeros((n_steps, n_envs, n_agents))  # normalised, as the critic outputs
    buf_next_values = torch.zeros((n_steps, n_envs, n_agents))  # denormalised bootstrap
    buf_rewards = torch.zeros((n_steps, n_envs, n_agents))
    buf_terminated = torch.zeros((n_steps, n_envs, n_agents))
    buf_dones = torch.zeros((n_steps, n_envs, n_agents))

    def start_worlds(
        config: RodBearingConfig, phase: int
    ) -> tuple[RodBearingVecEnv | RodBearingLoopVecEnv, np.ndarray, np.ndarray | None]:
        """Fresh worlds for a phase, seeded from the run's seed (phase 0: curriculum)."""
        world = vector_env(n_envs, config=config, vector=args.vector)
        seeds = np.random.SeedSequence([args.seed, phase]).generate_state(n_envs).tolist()
        first, _ = world.reset(seed=seeds)
        return world, first, (world.state() if mappo else None)

    phase = 0 if args.curriculum_steps > 0 else 1
    curve: list[dict[str, Any]] = []
    env_steps = 0
    done_iterations = 0
    elapsed = 0.0
    # Every action sent to the worlds of the current phase (what a resume replays).
    sent: list[np.ndarray] = []
    if resume is not None:
        phase, env_steps, done_iterations = resume.phase, resume.env_steps, resume.iteration
        curve, elapsed = list(resume.curve), resume.wall_time_s
        actor.load_state_dict(resume.networks["actor"])
        critic.load_state_dict(resume.networks["critic"])
        value_norm.load_state_dict(resume.networks["value_norm"])
        actor_opt.load_state_dict(resume.optimizers["actor"])
        critic_opt.load_state_dict(resume.optimizers["critic"])
    vec, observations, states = start_worlds(args.curriculum_config() if phase == 0 else cfg, phase)
    bearings = team_situation(observations)[0] if args.reward == "objective" else None
    policy_in = policy_inputs(args, observations)
    actor_in = torch.from_numpy(with_agent_id(policy_in))
    critic_in = torch.from_numpy(critic_inputs(args.algo, policy_in, states))
    with torch.no_grad():
        value = critic(critic_in)
    if resume is not None and done_iterations < args.iterations:
        sent = [a.numpy().astype(np.float32 if not discrete else np.int64) for a in resume.actions]
        for batch in tqdm(sent, desc="replaying the worlds", unit="step", disable=not progress):
            observations, *_ = vec.step(batch)
        states = vec.state() if mappo else None
        policy_in = policy_inputs(args, observations)
        actor_in = torch.from_numpy(with_agent_id(policy_in))
        critic_in = torch.from_numpy(critic_inputs(args.algo, policy_in, states))
        bearings = team_situation(observations)[0] if args.reward == "objective" else None
        same = torch.equal(actor_in, resume.actor_in) and torch.equal(critic_in, resume.critic_in)
        if not same:
            raise ValueError(
                "resume: replaying the saved actions did not rebuild the saved worlds "
                "(the env or its config changed since the state was written)"
            )
        value = resume.value
    if resume is not None:
        torch.set_rng_state(resume.torch_rng)

    start = time.perf_counter() - elapsed
    last_save = time.perf_counter()
    checkpoint: Path | None = None
    state_path = out / TRAIN_STATE_FILE if out is not None else None
    interrupted = False

    def save_state(iteration: int) -> None:
        assert state_path is not None
        log = np.stack(sent) if sent else np.zeros((0, n_envs, n_agents, *action_shape))
        save_training_state(
            state_path,
            TrainingState(
                args=args,
                iteration=iteration,
                env_steps=env_steps,
                phase=phase,
                wall_time_s=time.perf_counter() - start,
                curve=curve,
                networks={
                    "actor": actor.state_dict(),
                    "critic": critic.state_dict(),
                    "value_norm": value_norm.state_dict(),
                },
                optimizers={"actor": actor_opt.state_dict(), "critic": critic_opt.state_dict()},
                torch_rng=torch.get_rng_state(),
                actions=torch.from_numpy(log.astype(np.uint8 if discrete else np.float32)),
                actor_in=actor_in,
                critic_in=critic_in,
                value=value,
            ),
        )

    bar = tqdm(
        total=args.iterations * n_envs * n_steps,
        initial=done_iterations * n_envs * n_steps,
        desc=args.algo,
        unit="frame",
        disable=not progress,
        dynamic_ncols=True,
    )
    for iteration in range(done_iterations + 1, args.iterations + 1):
        if phase == 0 and env_steps >= args.curriculum_steps:
            # The curriculum is over: from here on, the world of ``args.env``.
            vec.close()
            phase = 1
            sent = []
            vec, observations, states = start_worlds(cfg, phase)
            bearings = team_situation(observations)[0] if args.reward == "objective" else None
            policy_in = policy_inputs(args, observations)
            actor_in = torch.from_numpy(with_agent_id(policy_in))
            critic_in = torch.from_numpy(critic_inputs(args.algo, policy_in, states))
            with torch.no_grad():
                value = critic(critic_in)

        # ---------------------------------------------------------------- ROLLOUT
        episode_returns, successes, lengths = [], [], []
        for t in range(n_steps):
            buf_actor_in[t] = actor_in
            buf_critic_in[t] = critic_in
            buf_values[t] = value
            with torch.no_grad():
                action, logprob = actor.act(actor_in)
            buf_actions[t] = action
            buf_logprobs[t] = logprob
            batch_actions = robot_actions(
                args, env_actions(action.numpy(), discrete, cfg.max_wheel_speed)
            )
            sent.append(batch_actions)
            observations, rewards, terminated, truncated, infos = vec.step(batch_actions)
            if args.reward == "objective":
                after = bearings_after(observations, infos)
                rewards = rewards + objective_shaping(args, bearings, after)[:, None]
                bearings = team_situation(observations)[0]
            rewards = rewards[:, :n_agents]
            env_steps += n_envs
            states = vec.state() if mappo else None
            policy_in = policy_inputs(args, observations)
            actor_in = torch.from_numpy(with_agent_id(policy_in))
            critic_in = torch.from_numpy(critic_inputs(args.algo, policy_in, states))
            with torch.no_grad():
                value = critic(critic_in)
                bootstrap = value.clone()
                if truncated.any():
                    # The episode went on past the cut: its value is that of the final obs.
                    final_in = critic_inputs(
                        args.algo,
                        policy_inputs(args, infos["final_observation"]),
                        infos["final_state"],
                    )
                    bootstrap[truncated] = critic(torch.from_numpy(final_in[truncated]))
                buf_next_values[t] = (
                    value_norm.denormalize(bootstrap) if args.value_norm else bootstrap
                )
            buf_rewards[t] = torch.from_numpy(rewards).float()
            buf_terminated[t] = torch.from_numpy(terminated)[:, None].float()
            buf_dones[t] = torch.from_numpy(terminated | truncated)[:, None].float()
            for info in infos["final_info"]:
                if info is not None:
                    episode_returns.append(info["episode_return"])
                    successes.append(float(info["success"]))
                    lengths.append(info["step"])

        # -------------------------------------------------------------- ADVANTAGE
        with torch.no_grad():
            values = value_norm.denormalize(buf_values) if args.value_norm else buf_values
            advantages, returns = compute_gae(
                buf_rewards,
                values,
                buf_next_values,
                buf_terminated,
                buf_dones,
                args.gamma,
                args.gae_lambda,
            )
            if args.value_norm:
                value_norm.update(returns)

        # ----------------------------------------------------------------- UPDATE
        b_actor_in = buf_actor_in.reshape(-1, actor_in_dim)
        b_critic_in = buf_critic_in.reshape(-1, critic_in_dim)
        b_actions = buf_actions.reshape(-1, *action_shape)
        b_logprobs = buf_logprobs.reshape(-1)
        b_values = buf_values.reshape(-1)
        b_advantages = advantages.reshape(-1)
        b_advantages = (b_advantages - b_advantages.mean()) / (b_advantages.std() + 1e-8)
        b_targets = returns.reshape(-1)
        if args.value_norm:
            b_targets = value_norm.normalize(b_targets)
        batch = b_logprobs.shape[0]
        minibatch = batch // args.num_minibatches
        stats: dict[str, list[float]] = {k: [] for k in ("pg", "v", "ent", "kl", "clip")}
        for _ in range(args.update_epochs):
            order = torch.randperm(batch)
            for begin in range(0, batch, minibatch):
                idx = order[begin : begin + minibatch]
                new_logprob, entropy = actor.log_prob_entropy(b_actor_in[idx], b_actions[idx])
                log_ratio = new_logprob - b_logprobs[idx]
                ratio = log_ratio.exp()
                adv = b_advantages[idx]
                pg_loss = -torch.min(
                    ratio * adv, ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef) * adv
                ).mean()
                entropy_loss = entropy.mean()

                new_value = critic(b_critic_in[idx])
                old_value = b_values[idx]
                clipped = old_value + (new_value - old_value).clamp(-args.clip_coef, args.clip_coef)
                target = b_targets[idx]
                v_loss = torch.max(
                    huber(target - new_value, args.huber_delta),
                    huber(target - clipped, args.huber_delta),
                ).mean()

                actor_opt.zero_grad()
                critic_opt.zero_grad()
                (pg_loss - args.ent_coef * entropy_loss + args.vf_coef * v_loss).backward()
                nn.utils.clip_grad_norm_(actor.parameters(), args.max_grad_norm)
                nn.utils.clip_grad_norm_(critic.parameters(), args.max_grad_norm)
                actor_opt.step()
                critic_opt.step()
                with torch.no_grad():
                    stats["pg"].append(pg_loss.item())
                    stats["v"].append(v_loss.item())
                    stats["ent"].append(entropy_loss.item())
                    stats["kl"].append(((ratio - 1) - log_ratio).mean().item())
                    stats["clip"].append(((ratio - 1).abs() > args.clip_coef).float().mean().item())

        # ---------------------------------------------------------------- LOGGING
        wall = time.perf_counter() - start
        row = {
            "iteration": iteration,
            "phase": "curriculum" if phase == 0 else "main",
            "env_steps": env_steps,
            "wall_time_s": round(wall, 3),
            "episodes": len(episode_returns),
            "episode_return": float(np.mean(episode_returns)) if episode_returns else math.nan,
            "success_rate": float(np.mean(successes)) if successes else math.nan,
            "episode_length": float(np.mean(lengths)) if lengths else math.nan,
            "policy_loss": float(np.mean(stats["pg"])),
            "value_loss": float(np.mean(stats["v"])),
            "entropy": float(np.mean(stats["ent"])),
            "approx_kl": float(np.mean(stats["kl"])),
            "clip_fraction": float(np.mean(stats["clip"])),
            "frames_per_s": round(env_steps / wall, 1),
        }
        curve.append(row)
        if on_log is not None:
            on_log(row)
        bar.update(n_envs * n_steps)
        bar.set_postfix(
            ret=f"{row['episode_return']:.2f}",
            success=f"{row['success_rate']:.2f}",
            len=f"{row['episode_length']:.0f}",
            fps=f"{row['frames_per_s']:.0f}",
        )
        if out is not None:
            if args.checkpoint_every and iteration % args.checkpoint_every == 0:
                save_checkpoint(
                    out / "checkpoints" / f"step_{env_steps:09d}.pt", args, nets, env_steps
                )
                write_curve(out / "curve.csv", curve)
            if iteration == args.iterations:
                checkpoint = save_checkpoint(
                    out / "checkpoints" / "final.pt", args, nets, env_steps
                )
                write_curve(out / "curve.csv", curve)
        interrupted = stop is not None and stop()
        if out is not None:
            due = time.perf_counter() - last_save >= checkpoint_minutes * 60.0
            if interrupted or due or iteration == args.iterations:
                save_state(iteration)
                write_curve(out / "curve.csv", curve)
                last_save = time.perf_counter()
        if interrupted:
            break
    bar.close()
    vec.close()
    if out is not None and not interrupted:
        final = out / "checkpoints" / "final.pt"
        checkpoint = final if final.is_file() else None
    wall = time.perf_counter() - start
    rate = env_steps / wall if wall > 0 else 0.0
    return TrainResult(curve, env_steps, wall, rate, checkpoint, interrupted, state_path)
