"""The batched env cut into shards, each stepped by its own process: every core steps worlds.

:class:`RodBearingShardedVecEnv` has :class:`~aimem_marl.vector.RodBearingVecEnv`'s API and its
results, bit for bit: its worlds are the batched env's, cut along the batched env's own
spaces (``worlds_per_space`` worlds each), so every space holds the same worlds at the same
places as in one process, and each world draws from its own random stream
(tests/test_shards.py pins the equality). The first shard is stepped in the calling process
while the others are stepped at the same time in worker processes; actions go out and
every array of the results comes back through one block of shared memory (each worker reads
and writes its worlds' rows), the pipe carrying a one-byte word to step and, back, the
finished episodes' ``final_info``. A worker computes its worlds' global state after a step
once the env's :meth:`~RodBearingShardedVecEnv.state` has been called (MAPPO calls it every
step); until then a call asks for it on its own.

Most of a batched step is chipmunk's solver (``aimem bench env`` prints the batched env beside
its physics alone): what is left to gain in one process is small, while a second core shares
the solver's work. :meth:`RodBearingShardedVecEnv.step_async` sends the workers their actions
and returns, so that the caller can work while they step. Workers start with the env (the
``fork`` start method where the platform has it, else ``spawn``), live in their own process
group (a Ctrl-C reaches only the calling process, which then closes them) and exit when the
calling process goes.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import pickle
import time
import traceback
import weakref
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from aimem_marl.config import RodBearingConfig
from aimem_marl.physics import WORLDS_PER_SPACE
from aimem_marl.rod_bearing import AGENTS, OBS_DIM, STATE_DIM, check_reset_options
from aimem_marl.vector import BATCHED_INFO_FIELDS, INFO_DTYPES, RodBearingVecEnv, _VecEnvBase

# How long a process polls for the next message before it blocks (see _wait).
SPIN_S = 0.005
# The words that ask a worker to step on the actions in its rows of the block, computing
# its worlds' global state after it or not (other commands are pickled: b"\x80..." first).
STEP, STEP_WITH_STATE = b"s", b"S"


def available_cores() -> int:
    """The CPU cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def shard_ranges(num_envs: int, workers: int, worlds_per_space: int) -> list[tuple[int, int]]:
    """``[start, stop)`` of each shard's worlds: whole spaces, as even as they can be.

    At most one shard per space (``ceil(num_envs / worlds_per_space)`` of them), so a space is
    never cut and stays the one-process batched env's.
    """
    spaces = math.ceil(num_envs / worlds_per_space)
    count = max(1, min(workers, spaces))
    edges = [min(num_envs, (k * spaces // count) * worlds_per_space) for k in range(count + 1)]
    edges[-1] = num_envs
    return list(zip(edges[:-1], edges[1:], strict=True))


def default_workers(num_envs: int, worlds_per_space: int = WORLDS_PER_SPACE) -> int:
    """Shards ``vector_env`` uses by default: one per core, at most one per space."""
    return len(shard_ranges(num_envs, available_cores(), worlds_per_space))


def _result_slots(discrete: bool) -> list[tuple[str, np.dtype, tuple[int, ...]]]:
    """``(name, dtype, shape of one world's rows)`` of every array a reset or a step hands back
    (:class:`RodBearingVecEnv`'s), the global state included; the infos in their order; then
    the step's actions (behaviours as int64, wheel speeds as float64: either holds every
    checked action exactly)."""
    robots = (len(AGENTS), OBS_DIM)
    slots: list[tuple[str, Any, tuple[int, ...]]] = [
        ("observations", np.float32, robots),
        ("rewards", np.float64, (len(AGENTS),)),
        ("terminated", np.bool_, ()),
        ("truncated", np.bool_, ()),
        ("state", np.float32, (STATE_DIM,)),
    ]
    slots += [(name, INFO_DTYPES[name], ()) for name in BATCHED_INFO_FIELDS]
    slots += [
        ("episode_return", np.float64, ()),
        ("_final", np.bool_, ()),
        ("final_observation", np.float32, robots),
        ("final_state", np.float32, (STATE_DIM,)),
        ("actions", *((np.int64, robots[:1]) if discrete else (np.float64, (len(AGENTS), 2)))),
    ]
    return [(name, np.dtype(dtype), shape) for name, dtype, shape in slots]


# The slots that are a step's own outputs (or the state), not its infos.
_RESULT_ARRAYS = frozenset({"observations", "rewards", "terminated", "truncated", "state"})


def _result_layout(
    num_envs: int, discrete: bool
) -> tuple[list[tuple[str, np.dtype, tuple, int, int]], int]:
    """Where each slot lies in the block: ``(name, dtype, shape, byte offset, bytes)`` for the
    whole batch, each 8-byte aligned, and the block's size."""
    layout = []
    end = 0
    for name, dtype, shape in _result_slots(discrete):
        offset = -(-end // 8) * 8
        size = num_envs * math.prod(shape) * dtype.itemsize
        layout.append((name, dtype, (num_envs, *shape), offset, size))
        end = offset + size
    return layout, end


def _result_views(block: Any, num_envs: int, discrete: bool) -> dict[str, np.ndarray]:
    """The whole batch's result arrays (and actions) as views into ``block`` (shared memory),
    by name."""
    memory = np.frombuffer(block, dtype=np.uint8)
    layout, _ = _result_layout(num_envs, discrete)
    return {
        name: memory[offset : offset + size].view(dtype).reshape(shape)
        for name, dtype, shape, offset, size in layout
    }


def _arrays_of(command: str, result: Any) -> tuple[dict[str, np.ndarray], list[Any]]:
    """A reset's or a step's arrays by slot name (infos in their order), and its final_info."""
    if command == "step":
        observations, rewards, terminated, truncated, infos = result
        arrays = {
            "observations": observations,
            "rewards": rewards,
            "terminated": terminated,
            "truncated": truncated,
        }
    else:
        observations, infos = result
        arrays = {"observations": observations}
    arrays.update((key, value) for key, value in infos.items() if key != "final_info")
    return arrays, infos["final_info"]


def _serve(
    conn: Connection,
    rows: tuple[int, int],
    config: RodBearingConfig,
    layout: str,
    worlds_per_space: int,
    spin_s: float,
    block: Any,
    total: int,
) -> None:
    """A worker: one :class:`RodBearingVecEnv` shard (worlds ``rows`` of ``total``), stepped on
    the calling process's word.

    A step (:data:`STEP`, :data:`STEP_WITH_STATE`) reads the actions from its rows of
    ``block``. After a reset or a step it writes the results' arrays, and after a reset or a
    step that asks for it the shard's global state, into its rows of ``block`` and replies
    ``("ok", final_info)``; ``"state"`` writes the state alone; otherwise it replies ``("ok",
    None)`` or ``("error", exception)``.
    """
    if hasattr(os, "setpgrp"):
        os.setpgrp()
    start, stop = rows
    try:
        env = RodBearingVecEnv(
            stop - start, config=config, layout=layout, worlds_per_space=worlds_per_space
        )
        views = _result_views(block, total, env.discrete)
    except Exception as exc:
        _reply_error(conn, exc)
        return
    conn.send(("ok", None))
    while True:
        try:
            message = _wait(conn, spin_s, raw=True)
        except (EOFError, OSError):
            return
        try:
            if message in (STEP, STEP_WITH_STATE):
                # The calling process has checked the whole batch's actions.
                command, with_state = "step", message == STEP_WITH_STATE
                result = env._step(views["actions"][start:stop].copy())
            else:
                (command, payload), with_state = pickle.loads(message), True
                if command == "state":
                    views["state"][start:stop] = env.state()
                    conn.send(("ok", None))
                    continue
                if command == "close":
                    env.close()
                    conn.send(("ok", None))
                    return
                if command != "reset":
                    raise ValueError(f"unknown command {command!r}")
                seeds, options = payload
                result = env.reset(seed=seeds, options=options)
            arrays, final_info = _arrays_of(command, result)
            if with_state:
                arrays["state"] = env.state()
            for name, array in arrays.items():
                views[name][start:stop] = array
            conn.send(("ok", final_info))
        except Exception as exc:
            _reply_error(conn, exc)


def _wait(conn: Connection, spin_s: float, raw: bool = False) -> Any:
    """``conn.recv()`` (with ``raw``, ``conn.recv_bytes()``), polling for up to ``spin_s``
    seconds before blocking.

    A process that blocks between steps lets its core idle for a fraction of a millisecond;
    on the virtual machines measured, it then runs the next step's physics ~20% slower, and
    the wake-up itself costs ~0.1 ms. Polling through the short wait between two steps
    avoids both; a longer wait (a trainer's update) blocks.
    """
    if spin_s > 0 and not conn.poll(0):
        end = time.perf_counter() + spin_s
        while not conn.poll(0):
            if time.perf_counter() > end:
                break
    return conn.recv_bytes() if raw else conn.recv()


def _reply_error(conn: Connection, exc: Exception) -> None:
    """Send ``exc`` back (or, where it does not pickle, a RuntimeError with its traceback)."""
    try:
        conn.send(("error", exc))
    except Exception:
        text = "".join(traceback.format_exception(exc))
        conn.send(("error", RuntimeError(text)))


def _close_workers(conns: list[Connection], processes: list[Any]) -> None:
    for conn in conns:
        try:
            conn.send(("close", None))
        except (OSError, ValueError):
            pass
    for process in processes:
        process.join(timeout=5)
        if process.is_alive():
            process.terminate()
            process.join(timeout=5)
    for conn in conns:
        conn.close()


class RodBearingShardedVecEnv(_VecEnvBase):
    """``num_envs`` batched worlds in ``workers`` shards stepped at once, one per process.

    ``RodBearingShardedVecEnv(num_envs, config=None, workers=None, layout="apart",
    worlds_per_space=16, start_method=None, spin_s=0.005, **kwargs)``: as
    :class:`~aimem_marl.vector.RodBearingVecEnv`, plus ``workers`` (shards, the calling
    process's own included; ``None``: one per available core), capped at one per space
    (:func:`shard_ranges`), and ``start_method`` (``multiprocessing``'s; ``None``: ``fork``
    where available) and ``spin_s`` (how long a process polls for the next message before
    it blocks: :func:`_wait`). Call :meth:`reset` first and :meth:`close` at the end (it is also
    called when the env is garbage-collected).
    """

    def __init__(
        self,
        num_envs: int,
        config: RodBearingConfig | None = None,
        workers: int | None = None,
        layout: str = "apart",
        worlds_per_space: int = WORLDS_PER_SPACE,
        start_method: str | None = None,
        spin_s: float = SPIN_S,
        **kwargs: Any,
    ) -> None:
        super().__init__(num_envs, config, kwargs)
        self.spin_s = spin_s
        if workers is None:
            workers = available_cores()
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(
                f"RodBearingShardedVecEnv.workers: expected an integer >= 1, got {workers!r}"
            )
        self.ranges = shard_ranges(num_envs, workers, worlds_per_space)
        self.workers = len(self.ranges)
        if start_method is None:
            methods = multiprocessing.get_all_start_methods()
            start_method = "fork" if "fork" in methods else "spawn"
        context = multiprocessing.get_context(start_method)
        # The workers' results, every world's rows of every array (the first shard's unused).
        self._block = context.RawArray("B", _result_layout(num_envs, self.discrete)[1])
        self._views = _result_views(self._block, num_envs, self.discrete)
        # Whether the workers write their state after each step (from the first state()
        # call on), and whether the block holds the state of the worlds as they are now.
        self._state_wanted = False
        self._state_current = False
        self._conns: list[Connection] = []
        self._processes: list[Any] = []
        self._closer = weakref.finalize(self, _close_workers, self._conns, self._processes)
        for start, stop in self.ranges[1:]:
            parent, child = context.Pipe()
            process = context.Process(
                target=_serve,
                args=(
                    child,
                    (start, stop),
                    self.config,
                    layout,
                    worlds_per_space,
                    spin_s,
                    self._block,
                    num_envs,
                ),
                name=f"aimem-shard-{start}-{stop}",
                daemon=True,
            )
            process.start()
            child.close()
            self._conns.append(parent)
            self._processes.append(process)
        start, stop = self.ranges[0]
        self._local = RodBearingVecEnv(
            stop - start, config=self.config, layout=layout, worlds_per_space=worlds_per_space
        )
        for k in range(1, self.workers):
            self._receive(k)

    # ------------------------------------------------------------------ talking
    def _ended(self, k: int) -> RuntimeError:
        """The error for shard ``k``'s worker having gone."""
        process = self._processes[k - 1]
        process.join(timeout=1)
        start, stop = self.ranges[k]
        return RuntimeError(
            f"RodBearingShardedVecEnv: the worker of worlds {start}..{stop - 1} ended "
            f"(exit code {process.exitcode}); the env cannot go on"
        )

    def _receive(self, k: int) -> Any:
        """Shard ``k``'s reply (``k >= 1``); its error is raised here."""
        try:
            status, value = _wait(self._conns[k - 1], self.spin_s)
        except (EOFError, OSError):
            raise self._ended(k) from None
        if status == "error":
            raise value
        return value

    def _all(self, command: str, payloads: list[Any], local: Any) -> tuple[Any, list[Any]]:
        """Send ``command`` to every worker, run ``local()`` meanwhile, gather all replies:
        ``(local()'s result, the workers' replies)``."""
        self._send(command, payloads)
        return self._gather(local)

    def _send(self, command: str, payloads: list[Any]) -> None:
        """Send ``command`` with ``payloads[k]`` to worker ``k`` (``payloads[0]`` is the
        calling process's)."""
        for k, (conn, payload) in enumerate(zip(self._conns, payloads[1:], strict=True), 1):
            try:
                conn.send((command, payload))
            except (OSError, ValueError):
                raise self._ended(k) from None

    def _gather(self, local: Any) -> tuple[Any, list[Any]]:
        """Run ``local()`` and read every worker's reply to the command sent.

        Every reply is read, errors or not, so that none is left for the next command; the
        first error (the calling process's shard first) is then raised.
        """
        errors: list[Exception] = []
        try:
            first = local()
        except Exception as exc:
            errors.append(exc)
        replies = []
        for k in range(1, self.workers):
            try:
                replies.append(self._receive(k))
            except Exception as exc:
                errors.append(exc)
        if errors:
            raise errors[0]
        return first, replies

    def _merged(self, command: str, local: Any, replies: list[Any]) -> Any:
        """The whole batch's reset or step result: the first shard's arrays, then the workers'
        rows of the shared block (copied), and every shard's final_info in world order."""
        arrays, final_info = _arrays_of(command, local)
        split = self.ranges[0][1]
        out = {
            name: np.concatenate([array, self._views[name][split:]])
            for name, array in arrays.items()
        }
        infos = {key: out.pop(key) for key in list(out) if key not in _RESULT_ARRAYS}
        received = [item for part in replies for item in part]
        for info in received:
            # Unpickled copies of the antigens: read-only, as the calling process's own.
            for value in (info or {}).values():
                if isinstance(value, np.ndarray):
                    value.setflags(write=False)
        infos["final_info"] = [*final_info, *received]
        if command == "step":
            return (
                out["observations"],
                out["rewards"],
                out["terminated"],
                out["truncated"],
                infos,
            )
        return out["observations"], infos

    # -------------------------------------------------------------- the env API
    def reset(
        self,
        seed: int | Sequence[int] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every world; as :meth:`RodBearingVecEnv.reset` (world ``i`` seeded ``s + i``),
        except that a reset refused in one shard (a start it cannot place) leaves the other
        shards reset: the env then refuses to step until a reset succeeds."""
        self._ready("reset", started=False)
        options = check_reset_options(options)
        seeds = self._seeds(seed)
        payloads = [
            (None if seed is None else seeds[start:stop], options) for start, stop in self.ranges
        ]
        try:
            local, replies = self._all("reset", payloads, lambda: self._local.reset(*payloads[0]))
        except BaseException:
            self._started = False  # some shards reset, some not: no step mixes them
            raise
        self._started = True
        self._state_current = True
        return self._merged("reset", local, replies)

    def _step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """The workers sent their part of the checked actions, then :meth:`step_wait`."""
        self._no_step_in_flight("step")
        self._hand_out(actions)
        return self.step_wait()

    def step_async(self, actions: np.ndarray) -> None:
        """Check the actions and send the workers theirs: they step while the caller goes on
        (the calling process's own shard steps in :meth:`step_wait`). A bad action raises
        here and nothing is sent."""
        super().step_async(actions)
        assert self._sent is not None
        self._hand_out(self._sent)

    def _hand_out(self, actions: np.ndarray) -> None:
        """Write the workers' rows of the checked ``actions`` into the block and tell each to
        step (with its state after it once state() has been called); keep the first
        shard's."""
        split = self.ranges[0][1]
        self._sent = actions[:split]
        self._views["actions"][split:] = actions[split:]
        self._state_current = False
        word = STEP_WITH_STATE if self._state_wanted else STEP
        for k, conn in enumerate(self._conns, 1):
            try:
                conn.send_bytes(word)
            except (OSError, ValueError):
                raise self._ended(k) from None

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step the calling process's shard, then gather the workers' results: the step's
        results, as :meth:`step` returns them."""
        mine = self._take_sent()
        local, replies = self._gather(lambda: self._local._step(mine))
        # state() is refused between step_async and step_wait: the wish is the one sent.
        self._state_current = self._state_wanted
        return self._merged("step", local, replies)

    def state(self) -> np.ndarray:
        """The global state of every world, ``(N, 23)`` float32 (after any autoreset)."""
        self._ready("state")
        self._state_wanted = True
        if not self._state_current:
            self._all("state", [None] * self.workers, lambda: None)
            self._state_current = True
        return np.concatenate([self._local.state(), self._views["state"][self.ranges[0][1] :]])

    def close(self) -> None:
        """Stop the workers and release this process's shard (idempotent); the env cannot
        be stepped after it."""
        self._closer()
        self._local.close()
        self._closed = True
