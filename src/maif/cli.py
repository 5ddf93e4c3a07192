"""The ``maif`` command line: one entry point, one sub-command per module.

Each sub-command lives next to the code it drives and is imported only when called, so
``maif generate`` does not pay for importing the trainer. Every command takes ``key=value``
arguments (hydra style); ``maif generate`` also accepts ``--key value`` flags as an alias
(``--map-size 32`` is ``map_size=32``). ``maif --help`` lists the commands, ``maif --version``
prints the version and ``maif <command> --help`` prints the command's purpose, its keys with
their defaults and an example.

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
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = [
    "COMMANDS",
    "REQUIRED",
    "CommandHelp",
    "flags_to_key_values",
    "is_help",
    "main",
    "parse_key_values",
    "print_help",
]

#: sub-command -> ("module:function", one-line help). Each function takes ``argv`` and
#: returns an exit code; ``module.HELP`` (a :class:`CommandHelp`, or a function returning
#: one) is what ``maif <command> --help`` prints.
COMMANDS: dict[str, tuple[str, str]] = {
    "generate": ("maif.data.cli:generate_main", "generate a seeded instance set"),
    "train": ("maif.trainers.cli:train_main", "train MFC-EQ (hydra-style key=value overrides)"),
    "evaluate": ("maif.evaluation.cli:evaluate_main", "run a solver on an instance set"),
    "demonstrate": (
        "maif.data.demonstrate_cli:demonstrate_main",
        "replay solver plans into a demonstration set (TensorDict shards)",
    ),
    "render": ("maif.envs.render:render_main", "write a GIF of one episode"),
    "calibrate": (
        "maif.trainers.calibration:calibrate_main",
        "measure which network preference minimises each MIX(lam) on a validation set",
    ),
}


#: The default of a key that has none (printed as ``required``) in :attr:`CommandHelp.keys`.
REQUIRED = object()


@dataclass
class CommandHelp:
    """What ``maif <command> --help`` prints.

    Args:
        usage: the synopsis after ``maif``.
        purpose: a paragraph on what the command does.
        keys: ``(key, default, meaning)`` rows; a :data:`REQUIRED` default prints as
            ``required``.
        examples: command lines to copy.
        notes: extra lines printed after the keys.
    """

    usage: str
    purpose: str
    keys: Sequence[tuple[str, object, str]]
    examples: Sequence[str]
    notes: str = ""

    def format(self) -> str:
        rows = [(f"{k}={'(required)' if d is REQUIRED else _show(d)}", m) for k, d, m in self.keys]
        width = min(max((len(r) for r, _ in rows), default=0), 40)
        purpose = textwrap.fill(" ".join(self.purpose.split()), width=92)
        lines = [f"usage: maif {self.usage}", "", purpose, "", "keys (key=default  meaning):"]
        for row, meaning in rows:
            pad = f"{row:<{width}}" if len(row) <= width else row + "\n" + " " * (width + 2)
            lines.append(f"  {pad}  {meaning}".rstrip())
        if self.notes:
            lines += ["", self.notes.strip()]
        lines += ["", "example:" if len(self.examples) == 1 else "examples:"]
        lines += [f"  {e}" for e in self.examples]
        return "\n".join(lines) + "\n"


def _show(value) -> str:
    import dataclasses

    if isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
        return "[" + ", ".join(str(dataclasses.asdict(v)) for v in value) + "]"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    return str(value)


def is_help(argv: Sequence[str]) -> bool:
    """Whether ``argv`` asks for help (``-h`` / ``--help`` / ``help``)."""
    return any(a in ("-h", "--help") for a in argv) or list(argv[:1]) == ["help"]


def _command_help(name: str) -> CommandHelp:
    module = importlib.import_module(COMMANDS[name][0].split(":")[0])
    helper = module.HELP
    return helper() if callable(helper) else helper


def print_help(name: str) -> int:
    """Print ``maif <name> --help`` to stdout; returns 0."""
    sys.stdout.write(_command_help(name).format())
    return 0


def parse_key_values(
    argv: Sequence[str],
    top_keys: Sequence[str],
    raw_keys: Sequence[str] = (),
    solver_options: bool = True,
) -> tuple[dict, dict]:
    """Split ``key=value`` arguments into settings and ``solver.*`` options.

    Values are YAML scalars (``0.5`` a float, ``true`` a bool, ``null`` ``None``) except for
    ``raw_keys``, kept as stripped strings (paths, solver specs). A leading ``+`` (hydra's
    append) is ignored; an unknown key is a ``ValueError`` naming the accepted ones.

    Example:
        >>> parse_key_values(["solver.lam=0.3", "workers=2", "out=01"], ["workers", "out"],
        ...                  raw_keys=["out"])
        ({'workers': 2, 'out': '01'}, {'lam': 0.3})
    """
    import yaml

    top: dict = {}
    opts: dict = {}
    for arg in argv:
        key, sep, raw = arg.partition("=")
        key = key.strip().lstrip("+")
        if not sep or not key:
            raise ValueError(f"arguments are key=value, got {arg!r}")
        if key in raw_keys:
            top[key] = raw.strip()
            continue
        try:
            value = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError:
            value = raw
        if solver_options and key.startswith("solver."):
            opts[key[len("solver.") :]] = value
        elif key in top_keys:
            top[key] = value
        else:
            extra = " or solver.KEY" if solver_options else ""
            raise ValueError(f"unknown key {key!r}; expected one of {sorted(top_keys)}{extra}")
    return top, opts


def flags_to_key_values(argv: Sequence[str], booleans: Sequence[str] = ()) -> list[str]:
    """Turn ``--some-key value`` / ``--some-key=value`` / ``--flag`` into ``some_key=value``.

    ``booleans`` are the keys whose flag takes no value (``--dynamic`` is ``dynamic=true``).
    ``key=value`` items pass through unchanged.

    Example:
        >>> flags_to_key_values(["--map-size", "32", "--dynamic", "seed=1"], booleans=["dynamic"])
        ['map_size=32', 'dynamic=true', 'seed=1']
    """
    out, items = [], list(argv)
    while items:
        item = items.pop(0)
        if not item.startswith("--"):
            out.append(item)
            continue
        key, sep, value = item[2:].partition("=")
        key = key.replace("-", "_")
        if not sep:
            if key in booleans:
                value = "true"
            elif items and not items[0].startswith("--"):
                value = items.pop(0)
            else:
                raise ValueError(f"--{item[2:]} needs a value")
        out.append(f"{key}={value}")
    return out


def _usage() -> str:
    lines = ["usage: maif <command> [key=value ...]", "", "commands:"]
    lines += [f"  {name:<11} {text}" for name, (_, text) in COMMANDS.items()]
    lines += [
        "",
        "maif <command> --help prints a command's keys, defaults and an example;",
        "maif --version prints the version.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``maif <command> ...``; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if not argv or argv[0] in ("-h", "--help", "help"):
        sys.stdout.write(_usage() + "\n")
        return 0
    if argv[0] in ("-V", "--version"):
        from maif import __version__

        sys.stdout.write(f"maif {__version__}\n")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        sys.stderr.write(f"maif: unknown command {name!r}\n{_usage()}\n")
        return 2
    if is_help(rest):
        return print_help(name)
    module, func = COMMANDS[name][0].split(":")
    try:
        return int(getattr(importlib.import_module(module), func)(rest) or 0)
    except ValueError as err:
        sys.stderr.write(f"maif {name}: error: {err}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
