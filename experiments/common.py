"""Shared plumbing of the experiments: atomic files, run folders, episode rollouts and metrics."""

from __future__ import annotations

import argparse
import contextlib
import csv
import glob
import hashlib
import io
import json
import math
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aimem_marl.io import _umask, atomic_write_bytes
from aimem_marl.physics import DISTANCE_JITTER
from aimem_marl.rod_bearing import START_NAMES


def parse_overrides(items: list[str], flag: str = "--env") -> dict[str, Any]:
    """``["max_cycles=200", "network.k4=2"]`` -> ``{"max_cycles": 200, "network.k4": 2}``.

    Each item is ``FIELD=VALUE`` (a dotted field names a nested config's field); the value is
    read as JSON (``2``, ``0.5``, ``true``, ``[1, 2]``, ``null``) and otherwise kept as a
    string. A malformed item or a field given twice raises ``ValueError`` naming ``flag``.
    The fields themselves are validated by the config they override
    (:func:`controllers.teams.with_overrides`, ``RodBearingConfig.from_kwargs``).
    """
    overrides: dict[str, Any] = {}
    for item in items:
        key, eq, raw = str(item).partition("=")
        key = key.strip()
        if not eq or not key:
            raise ValueError(f"{flag} {item!r}: expected FIELD=VALUE")
        if key in overrides:
            raise ValueError(f"{flag} {item!r}: {key} is given twice")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        overrides[key] = value
    return overrides


def immune_config(items: list[str]) -> Any:
    """The default ``ImmuneConfig`` with ``--immune FIELD=VALUE`` items applied (validated)."""
    from controllers.teams import ImmuneConfig, with_overrides

    overrides = parse_overrides(items, "--immune")
    try:
        return with_overrides(ImmuneConfig(), overrides)
    except (TypeError, ValueError) as error:
        raise ValueError(f"--immune: {error}") from error


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write text (UTF-8) atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating | float):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """Write ``data`` as sorted, indented JSON atomically (numpy values converted, NaN -> null)."""
    text = json.dumps(_jsonable(data), indent=2, sort_keys=True, allow_nan=False)
    return atomic_write_text(path, text + "\n")


# --------------------------------------------------------------- CSV and JSONL
def write_csv(
    path: str | os.PathLike[str], rows: list[dict[str, Any]], fields: tuple[str, ...] | list[str]
) -> Path:
    """Write ``rows`` as CSV with the columns ``fields``, atomically (None: an empty cell)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fields), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in fields})
    return atomic_write_text(path, buffer.getvalue())


def append_jsonl(path: str | os.PathLike[str], record: dict[str, Any]) -> None:
    """Append ``record`` as one JSON line, in one write, flushed to disk before returning.

    A crash can leave at most a torn last line, which :func:`read_jsonl` sets aside.
    """
    data = memoryview(_jsonl_line(record).encode("utf-8"))
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        start = os.lseek(fd, 0, os.SEEK_END)
        try:
            while data:  # a short write (a full disk, a signal) goes on where it stopped
                data = data[os.write(fd, data) :]
        except BaseException:
            os.ftruncate(fd, start)  # a line written in part is taken back
            raise
        os.fsync(fd)
    finally:
        os.close(fd)


def write_jsonl(path: str | os.PathLike[str], records: Iterable[dict[str, Any]]) -> None:
    """Write ``records`` as JSON lines (:func:`append_jsonl`'s format), whole or not at all."""
    atomic_write_text(path, "".join(_jsonl_line(record) for record in records))


def _jsonl_line(record: dict[str, Any]) -> str:
    """One record of a JSON-lines file, as :func:`append_jsonl` and :func:`write_jsonl` write
    it."""
    return json.dumps(_jsonable(record), sort_keys=True, allow_nan=False) + "\n"


def read_jsonl(path: str | os.PathLike[str], repair: bool = False) -> list[dict[str, Any]]:
    """The records of a JSON-lines file; a torn last line (no newline) is set aside.

    With ``repair`` the torn line is cut from the file, so that appends start on a fresh line.
    A complete line that is not a JSON object raises ValueError naming the file and line.
    """
    path = Path(path)
    if not path.is_file():
        return []
    data = path.read_bytes()
    complete = data[: data.rfind(b"\n") + 1]
    if repair and len(complete) != len(data):
        with open(path, "r+b") as handle:
            handle.truncate(len(complete))
            os.fsync(handle.fileno())
    try:
        text = complete.decode("utf-8")
    except UnicodeDecodeError as error:
        line = complete[: error.start].count(b"\n") + 1
        raise ValueError(
            f"{path}: line {line}: not UTF-8 (byte {error.object[error.start]:#04x}); expected "
            "the UTF-8 JSON lines that aimem writes"
        ) from None
    records = []
    for number, line in enumerate(text.splitlines(), start=1):
        try:
            record = json.loads(line)
        except json.JSONDecodeError as error:
            raise ValueError(f"{path}: line {number}: not JSON ({error.msg})") from error
        if not isinstance(record, dict):
            raise ValueError(f"{path}: line {number}: expected a JSON object")
        records.append(record)
    return records


def read_json(path: str | os.PathLike[str]) -> Any:
    """A JSON file's contents; a missing file or bad JSON raises naming the file."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise ValueError(f"{path}: not a file (expected a JSON file)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from error


def read_csv_rows(
    path: str | os.PathLike[str], columns: tuple[str, ...], exact: bool = True
) -> list[tuple[int, dict[str, str]]]:
    """``(line, cells)`` of every row of a CSV file we wrote, checked whole.

    The header must be ``columns`` (``exact``) or hold them all; every row must have every
    cell (a row cut short is a truncated file) and there must be at least one row. Anything
    else raises a ValueError naming the file (and the line).
    """
    import csv

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    rows = []
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        try:
            header = tuple(reader.fieldnames or ())
            missing = [c for c in columns if c not in header]
            if (exact and header != columns) or missing:
                raise ValueError(f"{path}: columns {list(header)}, expected {list(columns)}")
            for cells in reader:
                if None in cells or any(value is None for value in cells.values()):
                    raise ValueError(f"{path}: line {reader.line_num} is cut short (truncated?)")
                rows.append((reader.line_num, cells))
        except UnicodeDecodeError as error:
            raise ValueError(
                f"{path}: not UTF-8 (byte {error.object[error.start]:#04x}); expected the "
                "UTF-8 CSV file that aimem writes"
            ) from None
        except csv.Error as error:
            raise ValueError(f"{path}: line {reader.line_num}: not a CSV row ({error})") from None
    if not rows:
        raise ValueError(f"{path}: no rows (a header only)")
    return rows


# ---------------------------------------------------------------- run folders
# A run folder's ``config.json`` says what wrote it (``kind``) and with which configuration.
# A command refuses a non-empty ``--out`` holding another kind of run or another
# configuration unless ``--overwrite``; commands that finish in one go write into a
# temporary sibling and rename it into place (:func:`staged_run_folder`), so a folder is
# whole or absent; training writes in place and continues with ``--resume``
# (:func:`claim_run_folder`).


def add_immune_argument(
    parser: argparse.ArgumentParser, scope: str = "immune controllers only"
) -> None:
    """``--immune FIELD=VALUE`` (repeatable): an ``ImmuneConfig`` field, dotted for nested ones,
    parsed by :func:`immune_config`."""
    parser.add_argument(
        "--immune",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="an ImmuneConfig field, dotted for nested ones (network.k4=2, memory.theta=0.5; "
        f"repeatable; {scope})",
    )


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    """``--overwrite``: replace a non-empty ``--out`` that holds another run."""
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a non-empty --out that holds another kind of run or configuration",
    )


def repeated(paths: list[Path]) -> Path | None:
    """The first of ``paths`` that names the same folder as another (``r``, ``./r/``,
    ``/abs/r``, a link to it), or ``None``."""
    resolved = [p.resolve() for p in paths]
    return next((p for p, r in zip(paths, resolved, strict=True) if resolved.count(r) > 1), None)


def a_or_an(word: object) -> str:
    """``a`` or ``an`` before ``word`` (by its first letter)."""
    return "an" if str(word)[:1] in "aeiou" else "a"


def counted(n: int, noun: str) -> str:
    """``1 trial``, ``2 trials``: ``n`` and ``noun``, plural where ``n`` is not 1."""
    return f"{n} {noun}{'s' * (n != 1)}"


def flag_of(name: str) -> str:
    """The command-line flag of an argument's name (``eval_episodes`` -> ``--eval-episodes``)."""
    return "--" + name.replace("_", "-")


def check_label(label: Any, where: str = "--label") -> None:
    """Refuse a label (``--label``, or the one a run folder records, named by ``where``) that
    would break the tables it names a row of (Markdown, CSV): None passes."""
    if label is not None and (
        not isinstance(label, str) or not label.strip() or any(c in label for c in "|\n\r")
    ):
        raise ValueError(
            f"{where}: expected a non-empty name without '|' or line breaks, got {label!r}"
        )


def holds_the_current_folder(out: Path) -> bool:
    """Whether ``out`` is the current folder or one above it (a run must not replace it)."""
    here = Path.cwd().resolve()
    return out.resolve() == here or out.resolve() in here.parents


def check_writable_folder(
    out: Path, flag: str = "--out", staged: bool = False, replaces: bool = False
) -> None:
    """Refuse ``out`` when it is a file, lies under a file, or cannot be written, before any
    work is done. ``staged``: the run is written beside ``out`` first, so its parent must
    take new files. ``staged`` or ``replaces`` (a run that clears ``out`` first): ``out``
    must not be the current folder or one above it, which the run would replace."""
    out = Path(out)
    if (staged or replaces) and holds_the_current_folder(out):
        raise ValueError(
            f"{flag} {out}: the current folder or one above it; expected a folder of its own"
        )

    def nearest_existing(path: Path) -> Path:
        while not path.exists() and path.parent != path:
            path = path.parent
        return path

    found = nearest_existing(out)
    if found.exists() and not found.is_dir():
        where = "is a file" if found == out else f"lies under {found}, a file"
        raise ValueError(f"{flag} {out}: {where}; expected a folder")
    probe_in = nearest_existing(out.parent if staged else out)
    before = probe_in.stat()
    try:
        fd, probe = tempfile.mkstemp(dir=probe_in, prefix=".aimem-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as error:
        raise ValueError(
            f"{flag} {out}: cannot write in {probe_in} ({error.strerror or error})"
        ) from error
    # The probe leaves the folder as it found it, its modification time included.
    with contextlib.suppress(OSError):
        os.utime(probe_in, ns=(before.st_atime_ns, before.st_mtime_ns))


def _normalised(config: Any, ignore: tuple[str, ...]) -> Any:
    data = json.loads(json.dumps(_jsonable(config), sort_keys=True))
    if isinstance(data, dict):
        for key in ignore:
            data.pop(key, None)
    return data


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                out += _differences(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [prefix.rstrip(".") or "(the whole config)"] if a != b else []


def run_folder_status(
    out: Path, kind: str, config: dict[str, Any], ignore: tuple[str, ...] = ()
) -> tuple[str, str]:
    """``(status, detail)`` of ``out`` for a run of ``kind`` with ``config``.

    ``status``: ``"empty"`` (absent or empty), ``"same"`` (a ``kind`` run with this config;
    keys in ``ignore`` aside), ``"other"`` (anything else; ``detail`` says what).
    """
    out = Path(out)
    if not out.exists() or not any(out.iterdir()):
        return "empty", ""
    path = out / "config.json"
    if not path.is_file():
        return "other", "it holds files but no config.json (not a run folder)"
    try:
        found = read_json(path)
    except ValueError as error:
        return "other", str(error)
    if not isinstance(found, dict) or found.get("kind") != kind:
        what = found.get("kind") if isinstance(found, dict) else None
        if not isinstance(what, str):
            return "other", f"its config.json names no kind of run, not {a_or_an(kind)} {kind!r}"
        return "other", f"it holds {a_or_an(what)} {what!r} run, not {a_or_an(kind)} {kind!r} one"
    differ = _differences(_normalised(found, ignore), _normalised(config, ignore))
    if differ:
        shown = ", ".join(differ[:5]) + (" ..." if len(differ) > 5 else "")
        return (
            "other",
            f"it holds {a_or_an(kind)} {kind} run of another configuration (differs in {shown})",
        )
    return "same", ""


def followed(out: str | os.PathLike[str]) -> Path:
    """``out``, or the folder it points to where ``out`` is a symbolic link: a run written
    to a link is written in place of its target, which is renamed and set aside as a folder
    would be, and the link is left as it was."""
    out = Path(out)
    return Path(os.path.realpath(out)) if out.is_symlink() else out


@contextmanager
def staged_run_folder(
    out: Path, kind: str, config: dict[str, Any], overwrite: bool = False
) -> Iterator[Path]:
    """A temporary sibling of ``out`` to write a whole run into, renamed to ``out`` on success.

    Refused first (ValueError naming ``--out``): an ``out`` that is a file, under a file or
    not writable, or one that is non-empty and holds another kind of run or another
    configuration (unless ``overwrite``). The same run with the same configuration is
    replaced whole. On an error or an interrupt the temporary folder is removed (with the
    parent folders of ``out`` this call created) and ``out`` is left as it was; a killed
    process leaves only a hidden ``.NAME.partial-*`` sibling.
    """
    out = followed(out)
    check_writable_folder(out, staged=True)
    status, detail = run_folder_status(out, kind, config)
    if status == "other" and not overwrite:
        raise ValueError(f"--out {out}: {detail}; pass --overwrite to replace it")
    with _staged(out, copy_old=False) as staging:
        yield staging


@contextmanager
def updated_folder(out: Path) -> Iterator[Path]:
    """A staging copy of the folder ``out`` to write a set of files into, renamed to ``out``
    when the block ends, so that ``out`` never holds some of the set new and some old.

    The copy holds ``out``'s other entries as hard links (copies where the file system has
    none): what the block does not write stays as it was. On an error or an interrupt the
    copy is removed and ``out`` is left as it was; a killed process leaves only a hidden
    ``.NAME.partial-*`` sibling. ``out`` may be absent (created, with its parents).
    """
    with _staged(followed(out), copy_old=True) as staging:
        yield staging


# Seeds are integers in [0, SEED_LIMIT): numpy takes any, torch's manual_seed 64 bits, and
# every command takes the same range.
SEED_LIMIT = 2**63


def or_na(value: Any, spec: str) -> str:
    """``value`` formatted with ``spec``, or ``n/a`` where it is None (a figure with nothing
    to count: no success, no timing)."""
    return "n/a" if value is None else format(value, spec)


def check_seed(seed: Any, flag: str = "--seed") -> int:
    """``seed``: an integer in [0, 2**63) (every command's range)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"{flag}: expected an integer in [0, 2**63), got {seed!r}")
    return seed


# Local worker processes beyond this many per core only cost memory (each builds its own
# envs and controllers): a larger --workers is refused.
WORKERS_PER_CORE = 4


def check_workers(workers: Any, flag: str = "--workers") -> int:
    """``workers`` for a local process pool: an integer in [1, WORKERS_PER_CORE x cores]."""
    cores = os.cpu_count() or 1
    top = WORKERS_PER_CORE * cores
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= top:
        raise ValueError(
            f"{flag}: expected an integer in [1, {top}] ({WORKERS_PER_CORE} per core of this "
            f"machine's {cores}), got {workers!r}"
        )
    return workers


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, read in blocks."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@contextmanager
def process_pool(workers: int, spawn: bool = True) -> Iterator[ProcessPoolExecutor]:
    """A pool of ``workers`` processes that die with this one (:func:`die_with_parent`);
    ``spawn``: fresh interpreters rather than forks (torch's threads are not fork-safe). An
    error or an interrupt (Ctrl-C, SIGTERM) in the block drops the tasks not started
    instead of waiting for them; those running are waited for."""
    import multiprocessing

    context = multiprocessing.get_context("spawn") if spawn else None
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=context,
        initializer=die_with_parent,
        initargs=(os.getpid(),),
    )
    with pool:
        try:
            yield pool
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def die_with_parent(parent: int) -> None:
    """A pool worker's initializer: on Linux the worker is killed when the process that
    started it (pid ``parent``) dies, so that a parent killed outright (SIGKILL) leaves no
    worker behind (a forked worker holds its siblings' pipe ends and would wait forever).
    Elsewhere nothing is done."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    try:
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def note_leftovers(out: Path) -> list[Path]:
    """Hidden siblings of ``out`` that a killed command left (``.NAME.partial-*``: a write
    cut short; ``.NAME.old-*``: what ``out`` held, set aside to be replaced), each named in
    one line on stderr; nothing is removed: a command still running may own one."""
    found: list[Path] = []
    for suffix, what in (
        ("partial", "a write cut short; remove it once no command is writing there"),
        ("old", "what it held before, set aside to be replaced; move it back or remove it"),
    ):
        for path in sorted(out.parent.glob(f".{glob.escape(out.name)}.{suffix}-*")):
            print(f"note: {path} beside {out} was left by a command that stopped: {what}",
                  file=sys.stderr)  # fmt: skip
            found.append(path)
    return found


@contextmanager
def _staged(out: Path, copy_old: bool) -> Iterator[Path]:
    """A hidden sibling of ``out``, renamed onto it when the block ends (:func:`_swap_in`);
    on an error or an interrupt removed, with the parents of ``out`` this call created (so
    that a refused command leaves no empty folders behind). ``copy_old``: it starts as a
    copy of ``out`` (:func:`_link_entry`), with its permissions."""
    created = [p for p in (out.parent, *out.parent.parents) if not p.exists()]
    if not created:
        note_leftovers(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
    except BaseException:
        _remove_empty(created)
        raise
    try:
        if copy_old and out.is_dir():
            os.chmod(staging, stat.S_IMODE(out.stat().st_mode))
            for entry in out.iterdir():
                _link_entry(entry, staging / entry.name)
        else:
            os.chmod(staging, 0o777 & ~_umask())
        yield staging
        _swap_in(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        _remove_empty(created)
        raise


def _link_or_copy(source: str | os.PathLike[str], target: str | os.PathLike[str]) -> None:
    try:
        os.link(source, target)
    except OSError:
        shutil.copy2(source, target)


def _link_entry(entry: Path, target: Path) -> None:
    """``entry`` (a file, a folder or a link) at ``target``, its files as hard links."""
    if entry.is_symlink():
        os.symlink(os.readlink(entry), target)
    elif entry.is_dir():
        shutil.copytree(entry, target, symlinks=True, copy_function=_link_or_copy)
    else:
        _link_or_copy(entry, target)


def _swap_in(staging: Path, out: Path) -> None:
    """Rename the folder ``staging`` to ``out``, replacing the folder there (removed after);
    an interrupt between the two renames puts the old folder back."""
    if not out.exists():
        os.replace(staging, out)
        return
    trash = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
    try:
        os.replace(out, trash)
        os.replace(staging, out)
    except BaseException:
        if out.exists():
            shutil.rmtree(trash, ignore_errors=True)  # still the empty folder mkdtemp made
        else:
            os.replace(trash, out)
        raise
    shutil.rmtree(trash, ignore_errors=True)


def _remove_empty(folders: list[Path]) -> None:
    """Remove ``folders`` (innermost first) while they are empty; stop at the first that is
    not (something else wrote there meanwhile)."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            return


def claim_run_folder(
    out: Path,
    kind: str,
    config: dict[str, Any],
    overwrite: bool = False,
    resume: bool = False,
    ignore: tuple[str, ...] = (),
) -> Path | None:
    """Make ``out`` ready for a run written in place (training): refuse, set aside or continue.

    Absent or empty: created. ``overwrite``: the run there is renamed to a hidden
    ``.NAME.old-*`` sibling, returned, and ``out`` starts empty; :func:`settle_replaced`
    removes that run once the new one is kept, or puts it back. ``resume``: must hold a
    ``kind`` run with this configuration. Otherwise a non-empty ``out`` is refused
    (ValueError), with the flag that would go on. Returns the set-aside run, or None.
    """
    out = followed(out)
    check_writable_folder(out, "--resume" if resume else "--out", replaces=overwrite)
    status, detail = run_folder_status(out, kind, config, ignore)
    if resume:
        if status != "same":
            reason = detail or "it holds no run to resume"
            raise ValueError(f"--resume {out}: {reason}")
        return None
    if out.parent.is_dir():
        note_leftovers(out)
    replaced: Path | None = None
    if status != "empty":
        if not overwrite:
            # --overwrite is refused for the current folder or one above it
            # (check_writable_folder): no hint towards it there.
            replaceable = not holds_the_current_folder(out)
            if status == "same":
                hint = f"it holds this {kind} run already; pass --resume {out} to continue it"
                hint += " or --overwrite to start again" if replaceable else ""
            elif replaceable:
                hint = f"{detail}; pass --overwrite to replace it"
            else:
                hint = f"{detail}, and it is the current folder or one above it; expected a "
                hint += "folder of its own"
            raise ValueError(f"--out {out}: {hint}")
        replaced = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
        os.replace(out, replaced)
    out.mkdir(parents=True, exist_ok=True)
    return replaced


def settle_replaced(out: Path, replaced: Path | None, kept: bool) -> None:
    """After a run claimed with ``overwrite`` (:func:`claim_run_folder`): the run it
    replaced is removed where the new one is ``kept`` (finished, or resumable), or else
    put back in ``out`` in place of what the new one wrote."""
    out = followed(out)
    if replaced is None or not replaced.is_dir():
        return
    if kept:
        shutil.rmtree(replaced, ignore_errors=True)
        return
    if out.is_dir():
        shutil.rmtree(out)
    os.replace(replaced, out)


def write_gif(path: str | os.PathLike[str], frames: list[np.ndarray], fps: int = 8) -> Path:
    """Write RGB frames as a looping GIF atomically."""
    import imageio.v3 as iio

    if not frames:
        raise ValueError(f"write_gif({path}): no frames to write")
    data = iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=1000 / fps, loop=0)
    return atomic_write_bytes(path, data)


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    import io

    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())


@dataclass
class EpisodeResult:
    """What one episode did: outcome, cost and the distance trace D_0..D_T."""

    success: bool
    rod_dropped: bool
    hazard: bool
    steps: int
    final_distance: float
    path_length: float
    distance_increases: int
    episode_return: float
    start: str
    distances: list[float] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The scalar metrics (no trace)."""
        data = asdict(self)
        data.pop("distances")
        extra = data.pop("extra")
        data.update(extra)
        return data


def count_increases(distances: list[float], tolerance: float = DISTANCE_JITTER) -> int:
    """Number of control steps on which D rose by more than ``tolerance``."""
    return int(sum(1 for a, b in zip(distances, distances[1:], strict=False) if b > a + tolerance))


# Episode outcomes a caption names on the frame where they happen (info key, text).
_OUTCOMES = (("success", "target reached"), ("rod_dropped", "rod dropped"), ("hazard", "hazard"))

Policy = Callable[[dict[str, np.ndarray], dict[str, dict[str, Any]]], dict[str, Any]]


def run_episode(
    env: Any,
    policy: Policy,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    record: bool = False,
    on_step: Callable[[dict[str, Any], dict[str, float], dict[str, dict[str, Any]]], None]
    | None = None,
    title: str | None = None,
    on_end: Callable[[dict[str, np.ndarray], dict[str, dict[str, Any]]], None] | None = None,
) -> tuple[EpisodeResult, list[np.ndarray]]:
    """Roll one episode of a parallel env with ``policy(observations, infos) -> actions``.

    ``on_step(actions, rewards, infos)`` is called after every step (controllers learn there),
    ``on_end(observations, infos)`` once with the episode's last (a controller's ``finish``).
    With ``record`` the env must have ``render_mode="rgb_array"``; the frames are returned,
    captioned with ``title``, the step, ``D`` and the behaviours executed when ``title`` is
    given (:func:`aimem_marl.render.frame_caption`).
    """
    observations, infos = env.reset(seed=seed, options=options)
    first = infos[env.possible_agents[0]]
    distances = [float(first["distance"])]

    def frame(info: dict[str, Any], actions: dict[str, Any] | None) -> np.ndarray:
        image = env.render()
        if title is None:
            return image
        from aimem_marl.render import annotate, frame_caption

        outcome = next((text for key, text in _OUTCOMES if info.get(key)), None)
        caption = frame_caption(title, int(info["step"]), float(info["distance"]), actions, outcome)
        return annotate(image, caption)

    frames = [frame(first, None)] if record else []
    total = 0.0
    last = first
    while env.agents:
        actions = policy(observations, infos)
        observations, rewards, _, _, infos = env.step(actions)
        if on_step is not None:
            on_step(actions, rewards, infos)
        total += float(next(iter(rewards.values()))) if rewards else 0.0
        last = infos[env.possible_agents[0]]
        distances.append(float(last["distance"]))
        if record:
            frames.append(frame(last, actions))
    if on_end is not None:
        on_end(observations, infos)
    result = EpisodeResult(
        success=bool(last["success"]),
        rod_dropped=bool(last["rod_dropped"]),
        hazard=bool(last["hazard"]),
        steps=int(last["step"]),
        final_distance=float(last["distance"]),
        path_length=float(last["path_length"]),
        distance_increases=count_increases(distances),
        episode_return=total,
        start=START_NAMES[int(first["start"])],
        distances=distances,
    )
    return result, frames
