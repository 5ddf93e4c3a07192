"""The ``maif`` command line: one entry point, one sub-command per module.

Each sub-command lives next to the code it drives and is imported only when called, so
``maif generate`` does not pay for importing the trainer.

Example:
    >>> from maif.cli import main
    >>> main(["--help"])  # doctest: +ELLIPSIS
    usage: maif ...
    0
"""

from __future__ import annotations

import importlib
import logging
import sys

__all__ = ["COMMANDS", "main"]

#: sub-command -> ("module:function", one-line help). Each function takes ``argv`` and
#: returns an exit code.
COMMANDS: dict[str, tuple[str, str]] = {
    "generate": ("maif.data.cli:generate_main", "generate a seeded instance set"),
    "train": ("maif.trainers.cli:train_main", "train MFC-EQ (hydra-style key=value overrides)"),
    "evaluate": ("maif.evaluation.cli:evaluate_main", "run a solver on an instance set"),
    "demonstrate": (
        "maif.data.demonstrate_cli:demonstrate_main",
        "replay solver plans into a demonstration set (TensorDict shards)",
    ),
    "render": ("maif.envs.render:render_main", "write a GIF of one episode"),
}


def _usage() -> str:
    lines = ["usage: maif <command> [args]", "", "commands:"]
    lines += [f"  {name:<11} {text}" for name, (_, text) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``maif <command> ...``; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if not argv or argv[0] in ("-h", "--help"):
        sys.stdout.write(_usage() + "\n")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        sys.stderr.write(f"maif: unknown command {name!r}\n{_usage()}\n")
        return 2
    module, func = COMMANDS[name][0].split(":")
    try:
        return int(getattr(importlib.import_module(module), func)(rest) or 0)
    except ValueError as err:
        sys.stderr.write(f"maif {name}: error: {err}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
