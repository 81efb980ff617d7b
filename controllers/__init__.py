"""The minds of the robot-team: one protocol, one registry of named controllers.

Every controller, immune, scripted or learned, is driven the same way by every experiment
(``aimem demo``, ``evaluate``, ``compare``, ``sweep``, ``study``):

* ``reset()`` at the start of each episode (a learner keeps what it learned);
* ``controller(observations, infos) -> actions``, the parallel env's dicts keyed by agent;
* optionally ``observe(actions, rewards, infos)`` after each step, where it learns;
* optionally ``finish(observations, infos)`` once an episode has ended, with its last
  observations (a controller that learns a step from the next observation learns the
  final step there).

:data:`REGISTRY` maps each name to a :class:`ControllerSpec`: how to build it, what it is,
and the options it takes. :func:`make_controller` is the one door; experiments never keep
lists of their own. Builders import their modules lazily, so a light command never pays for
torch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class Controller(Protocol):
    """What every controller offers (``observe`` and ``finish`` are optional: see
    :func:`observer` and :func:`finisher`)."""

    def reset(self) -> None: ...

    def __call__(
        self, observations: dict[str, Any], infos: dict[str, dict[str, Any]]
    ) -> dict[str, Any]: ...


def observer(controller: Any) -> Callable[..., None] | None:
    """The controller's ``observe(actions, rewards, infos)``, or None if it learns nothing."""
    return getattr(controller, "observe", None)


def finisher(controller: Any) -> Callable[..., None] | None:
    """The controller's ``finish(observations, infos)``, or None if it has none."""
    return getattr(controller, "finish", None)


@dataclass(frozen=True)
class ControllerSpec:
    """A named controller.

    Attributes:
        name: the registry name (``--controller NAME``).
        help: one line for ``--help`` and reports.
        kind: ``"immune"``, ``"reference"`` (scripted or random) or ``"learner"`` (trained
            offline from a checkpoint, or learning online).
        build: ``build(env, seed, immune, **options) -> Controller``; ``immune`` is an
            ``ImmuneConfig`` or None (the default), used by immune controllers only.
        options: the options the builder takes, with their defaults.
        learns_online: whether the controller learns while it is evaluated (its episodes
            are a primary response followed by secondary ones).
        fixed: the options its name states (``per-robot-common``: common seeding and a
            shared memory): :func:`make_controller` refuses another value for them, so that
            a run's controller name never contradicts its options.
    """

    name: str
    help: str
    kind: str
    build: Callable[..., Any]
    options: dict[str, Any] = field(default_factory=dict)
    learns_online: bool = False
    fixed: tuple[str, ...] = ()


REGISTRY: dict[str, ControllerSpec] = {}


def register(spec: ControllerSpec) -> ControllerSpec:
    """Add ``spec`` to :data:`REGISTRY` (a name may be registered once)."""
    if spec.name in REGISTRY:
        raise ValueError(f"controller {spec.name!r} is already registered")
    REGISTRY[spec.name] = spec
    return spec


def controller_names(kind: str | None = None) -> tuple[str, ...]:
    """Registered names, in registration order, optionally of one ``kind``."""
    return tuple(n for n, s in REGISTRY.items() if kind is None or s.kind == kind)


def make_controller(name: str, env: Any, seed: int = 0, immune: Any = None, **options: Any) -> Any:
    """Build controller ``name`` for ``env``; unknown names and options raise ValueError."""
    spec = REGISTRY.get(name)
    if spec is None:
        raise ValueError(f"controller: expected one of {controller_names()}, got {name!r}")
    unknown = sorted(set(options) - set(spec.options))
    if unknown:
        raise ValueError(
            f"controller {name}: unknown option(s) {unknown}; it takes {sorted(spec.options)}"
        )
    if immune is not None and spec.kind != "immune":
        raise ValueError(f"controller {name}: takes no immune options (it is {spec.kind})")
    for option in spec.fixed:
        if option in options and options[option] != spec.options[option]:
            raise ValueError(
                f"controller {name}: its name fixes {option}={spec.options[option]!r}, got "
                f"{option}={options[option]!r} (pick the controller of that {option})"
            )
    return spec.build(env, seed, immune, **{**spec.options, **options})


# --- the built-in controllers ------------------------------------------------------------


def _random(env: Any, seed: int, immune: Any) -> Any:
    from controllers.reference import RandomPolicy

    return RandomPolicy(env, seed=seed)


def _oracle(env: Any, seed: int, immune: Any) -> Any:
    from controllers.reference import OracleController

    return OracleController(env)


def _joint(env: Any, seed: int, immune: Any, primary: str | None = None) -> Any:
    """``primary`` None keeps the immune config's own (``ImmuneConfig.primary``)."""
    from controllers.teams import ImmuneConfig, JointTeamController, with_overrides

    config = immune if immune is not None else ImmuneConfig()
    if primary is not None:
        config = with_overrides(config, {"primary": primary})
    return JointTeamController(env, config=config, seed=seed)


def _per_robot(
    env: Any, seed: int, immune: Any, memory: str, seeding: str, channel_p: float = 0.5
) -> Any:
    from controllers.teams import PerRobotController

    return PerRobotController(
        env, config=immune, seed=seed, memory=memory, seeding=seeding, channel_p=channel_p
    )


def _ppo(algo: str) -> Callable[..., Any]:
    def build(
        env: Any, seed: int, immune: Any, checkpoint: Any = None, stochastic: bool = False
    ) -> Any:
        from controllers.baselines.benchmarl import run_folder
        from controllers.baselines.ppo import PPOController, load_checkpoint

        if checkpoint is None:
            raise ValueError(f"controller {algo}: needs a checkpoint (a .pt file or a run folder)")
        if run_folder(checkpoint) is not None:
            raise ValueError(
                f"controller {algo}: {checkpoint} is a BenchMARL run's policy: "
                "use --controller benchmarl"
            )
        args, nets, _ = load_checkpoint(checkpoint)
        if args.algo != algo:
            raise ValueError(f"controller {algo}: the checkpoint {checkpoint} is {args.algo}")
        trained_for = args.env_config().action_type
        if trained_for != env.config.action_type:
            raise ValueError(
                f"controller {algo}: the checkpoint acts {trained_for}, "
                f"the env {env.config.action_type}"
            )
        return PPOController(args, nets.actor, deterministic=not stochastic, seed=seed)

    return build


register(ControllerSpec("random", "uniformly random behaviours per robot", "reference", _random))
register(
    ControllerSpec("oracle", "a planner over the four behaviours (reference)", "reference", _oracle)
)
register(
    ControllerSpec(
        "joint-immune",
        "the paper's joint team controller: one idiotypic network and one memory",
        "immune",
        _joint,
        options={"primary": None},
        learns_online=True,
    )
)
register(
    ControllerSpec(
        "joint-table",
        "the joint controller without the network: a greedy table of learned stimulations",
        "immune",
        _joint,
        options={"primary": "table"},
        learns_online=True,
        fixed=("primary",),
    )
)
for _memory in ("shared", "private"):
    register(
        ControllerSpec(
            f"per-robot-{_memory}",
            f"one idiotypic network per robot, {_memory} memory",
            "immune",
            _per_robot,
            options={"memory": _memory, "seeding": "independent", "channel_p": 0.5},
            learns_online=True,
            fixed=("memory",),
        )
    )
register(
    ControllerSpec(
        "per-robot-common",
        "one idiotypic network per robot with common seeding, shared memory",
        "immune",
        _per_robot,
        options={"memory": "shared", "seeding": "common", "channel_p": 0.5},
        learns_online=True,
        fixed=("memory", "seeding"),
    )
)
register(
    ControllerSpec(
        "per-robot-lossy",
        "one idiotypic network per robot, own memories; each write reaches the partner "
        "with probability channel_p (0.5)",
        "immune",
        _per_robot,
        options={"memory": "lossy", "seeding": "independent", "channel_p": 0.5},
        learns_online=True,
        fixed=("memory",),
    )
)
for _algo in ("ippo", "mappo", "joint-ppo"):
    register(
        ControllerSpec(
            _algo,
            f"{_algo.upper()} policy from a checkpoint (aimem train --algo {_algo})",
            "learner",
            _ppo(_algo),
            options={"checkpoint": None, "stochastic": False},
        )
    )


def _benchmarl(env: Any, seed: int, immune: Any, checkpoint: Any = None) -> Any:
    from controllers.baselines.benchmarl import load_policy, require_benchmarl, run_folder

    require_benchmarl("--controller benchmarl")  # before TorchRL's modules are imported
    from aimem_marl.integrations.benchmarl import PolicyController

    folder = run_folder(checkpoint) if checkpoint is not None else None
    if folder is None:
        raise ValueError(
            f"controller benchmarl: needs the folder of an `aimem train --trainer benchmarl` "
            f"run (or its checkpoints/policy.pt), got {checkpoint}"
        )
    args, policy = load_policy(folder)
    trained_for = args.env_config().action_type
    if trained_for != env.config.action_type:
        raise ValueError(
            f"controller benchmarl: the policy of {folder} acts {trained_for}, "
            f"the env {env.config.action_type}"
        )
    return PolicyController(policy, trained_for == "continuous")


register(
    ControllerSpec(
        "benchmarl",
        "a BenchMARL MAPPO/IPPO policy from its run folder (aimem train --trainer benchmarl)",
        "learner",
        _benchmarl,
        options={"checkpoint": None},
    )
)


# --- the ablations: what the memory, the abstraction and the shaping each give -------------


def _immune_variant(per_robot: bool, overrides: dict[str, Any]) -> Callable[..., Any]:
    """A builder of an immune controller with ``overrides`` applied to its ImmuneConfig."""

    def build(env: Any, seed: int, immune: Any, **options: Any) -> Any:
        from controllers.teams import ImmuneConfig, with_overrides

        config = with_overrides(immune if immune is not None else ImmuneConfig(), overrides)
        if per_robot:
            return _per_robot(env, seed, config, **options)
        return _joint(env, seed, config)

    return build


_NO_MEMORY = {"use_memory": False, "memorize": False, "keep_network": True}
register(
    ControllerSpec(
        "joint-immune-nomemory",
        "the joint controller with the memory off; its network keeps what it learned",
        "immune",
        _immune_variant(False, _NO_MEMORY),
        learns_online=True,
    )
)
register(
    ControllerSpec(
        "joint-immune-transient",
        "the joint controller with the memory off and nothing kept: every episode a primary one",
        "immune",
        _immune_variant(False, {**_NO_MEMORY, "keep_network": False}),
        learns_online=True,
    )
)
register(
    ControllerSpec(
        "joint-immune-distance",
        "the joint controller reinforcing the distance D alone (bearing_weight = 0, no shaping)",
        "immune",
        _immune_variant(False, {"bearing_weight": 0.0}),
        learns_online=True,
    )
)
register(
    ControllerSpec(
        "per-robot-nomemory",
        "one idiotypic network per robot, memory off; the networks keep what they learned",
        "immune",
        _immune_variant(True, _NO_MEMORY),
        options={"memory": "shared", "seeding": "independent"},
        learns_online=True,
    )
)


def _q_learning(bearing_weight: float | None) -> Callable[..., Any]:
    def build(env: Any, seed: int, immune: Any) -> Any:
        from controllers.baselines.qlearning import QLearningConfig, QLearningController

        return QLearningController(env, QLearningConfig(bearing_weight=bearing_weight), seed)

    return build


register(
    ControllerSpec(
        "q-learning",
        "tabular Q-learning over the antigen, joint behaviours, the objective J as reward",
        "learner",
        _q_learning(None),
        learns_online=True,
    )
)
register(
    ControllerSpec(
        "q-learning-distance",
        "tabular Q-learning as q-learning, rewarded by the fall of D alone (no shaping)",
        "learner",
        _q_learning(0.0),
        learns_online=True,
    )
)
