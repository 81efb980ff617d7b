"""The ``aimem`` command line: one entry point, one module per subcommand.

Each subcommand module in :data:`SUBCOMMANDS` defines ``HELP`` (one line),
``add_arguments(parser)`` and ``main(args) -> int``. Only the chosen subcommand's module is
imported, so a light command (``demo``) never pays for torch; the top-level help reads each
module's ``HELP`` from its source without importing it.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import importlib
import importlib.util
import os
import signal
import sys
from collections.abc import Iterator
from typing import Any, NoReturn

SUBCOMMANDS: dict[str, str] = {
    "demo": "experiments.demo",
    "bench": "experiments.bench",
    "reproduce": "experiments.reproduce",
    "train": "experiments.train",
    "evaluate": "experiments.evaluate",
    "compare": "experiments.compare",
    "sweep": "experiments.sweep",
    "study": "experiments.study",
    "traces": "experiments.traces",
}


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults-in-help formatter, minus the ``(default: None)`` of required flags
    and of flags whose help already says what their default is."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.required or "(default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


def show_defaults(parser: argparse.ArgumentParser) -> None:
    """Give every optional flag without a help text one that shows its default."""
    for action in parser._actions:
        if (
            action.help is None
            and action.option_strings
            and not action.required
            and action.default is not argparse.SUPPRESS
        ):
            action.help = "(default: %(default)s)"


def _available() -> dict[str, str]:
    return {
        name: module
        for name, module in SUBCOMMANDS.items()
        if importlib.util.find_spec(module) is not None
    }


def help_line(module: str) -> str:
    """A subcommand module's ``HELP``, read from its source (no import), else imported."""
    spec = importlib.util.find_spec(module)
    origin = getattr(spec, "origin", None)
    if origin and origin.endswith(".py"):
        with open(origin, encoding="utf-8") as handle:
            tree = ast.parse(handle.read())
        for node in tree.body:
            if (
                isinstance(node, ast.Assign)
                and any(isinstance(t, ast.Name) and t.id == "HELP" for t in node.targets)
                and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)
            ):
                return node.value.value
    return str(getattr(importlib.import_module(module), "HELP", ""))


def version() -> str:
    """The package version (single-sourced in ``aimem_marl.__version__``)."""
    from aimem_marl import __version__

    return __version__


class OneLineParser(argparse.ArgumentParser):
    """A command's parser whose usage errors are one line (the flag and what was expected),
    with a pointer to ``--help`` instead of the whole usage block; exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def top_parser(available: dict[str, str]) -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="aimem",
        description="Artificial immune system memory on the multi-agent rod-bearing problem.",
        epilog="Run 'aimem COMMAND --help' for a command's flags and their defaults.",
    )
    parser.add_argument("--version", action="version", version=f"aimem {version()}")
    commands = parser.add_subparsers(dest="command", title="commands", metavar="COMMAND")
    for name in sorted(available):
        line = help_line(available[name]).replace("%", "%%")
        commands.add_parser(name, help=line, add_help=False)
    return parser


class Terminated(BaseException):
    """SIGTERM, raised in the command like Ctrl-C's KeyboardInterrupt, so that it unwinds
    (run folders staged for writing are removed, process pools stop) instead of dying."""


@contextlib.contextmanager
def _terminated_as_exception() -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` while the block runs (where SIGTERM has no handler
    of its own: a command may install one, as ``aimem train`` does)."""

    def terminate(signum: int, frame: Any) -> None:
        raise Terminated(signum)

    previous = signal.getsignal(signal.SIGTERM)
    installed = False
    if previous == signal.SIG_DFL:
        try:
            signal.signal(signal.SIGTERM, terminate)
            installed = True
        except ValueError:  # not the main thread: SIGTERM keeps its default
            pass
    try:
        yield
    finally:
        if installed:
            signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    """Run ``aimem SUBCOMMAND ...``; returns the process exit code."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    argv = list(sys.argv[1:] if argv is None else argv)
    available = _available()
    if not argv or argv[0] not in available:
        parser = top_parser(available)
        if not argv:
            parser.print_help()
            print("aimem: error: a command is required (one of those above)", file=sys.stderr)
            return 2
        try:
            parser.parse_args(argv[:1])  # --help, --version or an unknown command: exits
        except SystemExit as stop:
            return int(stop.code or 0)
        return 2
    name = argv[0]
    module = importlib.import_module(available[name])
    sub = OneLineParser(
        prog=f"aimem {name}", description=module.HELP, formatter_class=HelpFormatter
    )
    module.add_arguments(sub)
    show_defaults(sub)
    args = sub.parse_intermixed_args(argv[1:])  # positionals after flags too
    try:
        with _terminated_as_exception():
            return int(module.main(args) or 0)
    except Terminated:
        # Raised where the command was: its staged folders are removed on the way out.
        print(f"aimem {name}: stopped by SIGTERM", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"aimem {name}: stopped by Ctrl-C (SIGINT)", file=sys.stderr)
        return 128 + signal.SIGINT
    except (OSError, ValueError) as error:
        # Bad input (a missing or unreadable file, a folder that cannot be written, a
        # malformed checkpoint or memory, a bad config field): one clear line, not a traceback.
        print(f"aimem {name}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
