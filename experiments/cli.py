"""The ``aimem`` command line: one entry point, one module per subcommand.

Each subcommand module in :data:`SUBCOMMANDS` defines ``HELP`` (one line),
``add_arguments(parser)`` and ``main(args) -> int``. Only the chosen subcommand's module is
imported, so a light command (``demo``) never pays for torch.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

SUBCOMMANDS: dict[str, str] = {
    "demo": "experiments.demo",
    "bench": "experiments.bench",
    "reproduce": "experiments.reproduce",
    "train": "experiments.train",
    "evaluate": "experiments.evaluate",
    "compare": "experiments.compare",
    "sweep": "experiments.sweep",
    "study": "experiments.study",
}


def _available() -> dict[str, str]:
    return {
        name: module
        for name, module in SUBCOMMANDS.items()
        if importlib.util.find_spec(module) is not None
    }


def main(argv: list[str] | None = None) -> int:
    """Run ``aimem SUBCOMMAND ...``; returns the process exit code."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    argv = list(sys.argv[1:] if argv is None else argv)
    available = _available()
    parser = argparse.ArgumentParser(
        prog="aimem",
        description="Artificial immune system memory on the multi-agent rod-bearing problem.",
    )
    parser.add_argument("command", choices=sorted(available), help="what to run")
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in available:
        parser.print_help() if not argv or argv[0] in ("-h", "--help") else parser.parse_args(
            argv[:1]
        )
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    name = argv[0]
    module = importlib.import_module(available[name])
    sub = argparse.ArgumentParser(prog=f"aimem {name}", description=module.HELP)
    module.add_arguments(sub)
    args = sub.parse_args(argv[1:])
    try:
        return int(module.main(args) or 0)
    except (FileNotFoundError, ValueError) as error:
        # Bad input (a missing file, a malformed checkpoint or memory, a bad config field):
        # one clear line, not a traceback.
        print(f"aimem {name}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
