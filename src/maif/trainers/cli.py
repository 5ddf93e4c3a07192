"""``maif train experiment=NAME out_dir=DIR [resume=PATH] [key=value ...]``.

Overrides are hydra's ``key=value`` over the presets in ``configs/``; ``logger=wandb`` is short
for ``logger.backend=wandb``. With ``resume=PATH`` (a checkpoint or a run directory) the run
continues with the checkpoint's own config; overrides given beside it (``collector.total_frames``,
``max_iterations``, ...) apply on top; a corrupt ``last.pt`` falls back to ``previous.pt``.

A fresh run refuses an ``out_dir`` that already holds a run (``checkpoints/`` or ``logs/``):
continue it with ``resume=DIR``, or pass ``overwrite=true`` to delete that run's outputs
(``checkpoints/``, ``logs/``, ``eval/``, ``buffer_storage/``, ``wandb/``; nothing else) first.

SIGINT (Ctrl-C) or SIGTERM ends the run after the current iteration: the checkpoint is written
and the process exits with 130 / 143 and one line saying how to resume. A second signal
abandons the run at once without writing a checkpoint.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import sys
from pathlib import Path

from omegaconf import OmegaConf

from maif.trainers.config import (
    LevelConfig,
    TrainConfig,
    check_keys,
    level_keys,
    register_configs,
    schema_keys,
    unknown_keys,
)

__all__ = ["CONFIG_DIR", "HELP", "RUN_OUTPUTS", "load_config", "train_main"]

log = logging.getLogger(__name__)

#: ``configs/`` of the source tree (``MAIF_CONFIG_DIR`` overrides it).
CONFIG_DIR = Path(__file__).resolve().parents[3] / "configs"


#: What ``maif train`` writes under ``out_dir``; ``overwrite=true`` deletes exactly these.
RUN_OUTPUTS = ("checkpoints", "logs", "eval", "buffer_storage", "wandb")
#: Their presence marks a directory that holds a run.
_RUN_MARKERS = ("checkpoints", "logs")


def _config_dir() -> Path:
    path = Path(os.environ.get("MAIF_CONFIG_DIR", CONFIG_DIR))
    if not (path / "train.yaml").is_file():
        raise ValueError(
            f"no configs/train.yaml under {str(path)!r}: install maif from its source tree "
            "(pip install -e .) or point MAIF_CONFIG_DIR at a configs directory"
        )
    return path


def _normalise(overrides: list[str]) -> list[str]:
    out = []
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"overrides are key=value, got {item!r}")
        key, value = item.split("=", 1)
        check_keys([key], "config key")  # with or without hydra's +: a typo is an error
        out.append(f"logger.backend={value}" if key == "logger" else item)
    return out


def _to_object(node) -> TrainConfig:
    merged = OmegaConf.merge(OmegaConf.structured(TrainConfig), node)
    for k, level in enumerate(merged.curriculum.levels):  # a bad level, named by its index
        try:
            LevelConfig(**OmegaConf.to_container(level))
        except ValueError as err:
            raise ValueError(f"curriculum.levels[{k}]: {err}") from None
    return OmegaConf.to_object(merged)


def load_config(overrides: list[str] | None = None) -> TrainConfig:
    """Compose ``configs/train.yaml`` with ``experiment=NAME`` and ``key=value`` overrides.

    Example:
        >>> load_config(["experiment=smoke", "optim.lr=0.01"]).optim.lr
        0.01
    """
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    overrides = _normalise(list(overrides or []))
    register_configs()
    try:
        with initialize_config_dir(config_dir=str(_config_dir()), version_base=None):
            node = compose(config_name="train", overrides=overrides)
        stray = unknown_keys(OmegaConf.to_container(node))
        if stray:  # e.g. a typo in a preset under configs/experiment/
            check_keys(stray, "config key (from the presets)")
        return _to_object(node)
    except (HydraException, OmegaConfBaseException) as err:
        raise ValueError(f"bad train config: {err}") from err


def _resume_config(overrides: list[str]) -> TrainConfig:
    from omegaconf.errors import OmegaConfBaseException

    from maif.trainers.checkpoint import read_resumable

    items = dict(o.split("=", 1) for o in _normalise(overrides))
    path, state = read_resumable(items.pop("resume"))
    saved = state["config"]
    if "experiment" in items and items.pop("experiment") != saved["experiment"]:
        raise ValueError(
            f"checkpoint {str(path)!r} was trained with experiment={saved['experiment']}; "
            "drop experiment= to resume it"
        )
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        # the same override grammar as a fresh run (e.g. ``levels=[{map_size:30,...}]``)
        parsed = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in items.items()])
        overrides = OmegaConf.create()
        for override in parsed:
            OmegaConf.update(overrides, override.key_or_group, override.value())
        cfg = _to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), saved, overrides))
    except (HydraException, OmegaConfBaseException) as err:
        raise ValueError(f"bad override for a resumed run: {err}") from err
    cfg.resume = str(path)
    return cfg


def _pop_overwrite(argv: list[str]) -> tuple[list[str], bool]:
    rest, overwrite = [], False
    for arg in argv:
        key, sep, value = arg.partition("=")
        if key.strip() != "overwrite":
            rest.append(arg)
            continue
        if value.strip().lower() not in ("true", "false"):
            raise ValueError(f"overwrite must be true or false, got {value!r}")
        overwrite = value.strip().lower() == "true"
    return rest, overwrite


def _prepare_out_dir(out_dir: Path, overwrite: bool) -> None:
    """Refuse (or, with ``overwrite``, clear) an ``out_dir`` that already holds a run."""
    found = [name for name in _RUN_MARKERS if (out_dir / name).exists()]
    if not found:
        return
    if not overwrite:
        raise ValueError(
            f"out_dir {str(out_dir)!r} already holds a run ({', '.join(f + '/' for f in found)}): "
            f"continue it with `maif train resume={out_dir}`, choose another out_dir, or pass "
            "overwrite=true to delete that run's checkpoints and logs and start afresh"
        )
    for name in RUN_OUTPUTS:
        target = out_dir / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        elif target.exists() or target.is_symlink():
            target.unlink()
    log.info("overwrite=true: deleted the previous run's outputs in %s", out_dir)


class _Abandon(BaseException):
    """A second signal: leave at once, without a checkpoint."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _stop_on_signals(trainer):
    """SIGINT / SIGTERM ask ``trainer`` to stop after its iteration; a second one abandons."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []

    def handler(signum, frame):
        received.append(signum)
        if len(received) > 1:
            raise _Abandon(signum)
        trainer.request_stop(signal.Signals(signum).name)
        log.warning(
            "%s: stopping after the current iteration to write a checkpoint (send it again to "
            "abandon the run without one)",
            signal.Signals(signum).name,
        )

    # a signal the parent set to be ignored (SIGINT of a background job) stays ignored
    sigs = [s for s in (signal.SIGINT, signal.SIGTERM) if signal.getsignal(s) != signal.SIG_IGN]
    old = {s: signal.signal(s, handler) for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _run(trainer) -> int:
    from maif.trainers.checkpoint import CheckpointWriteError

    try:
        with _stop_on_signals(trainer):
            trainer.train()
    except _Abandon as stop:
        name = signal.Signals(stop.signum).name
        last = trainer.checkpoint_path
        where = f"the last checkpoint is {last}" if last.is_file() else "no checkpoint exists"
        sys.stderr.write(
            f"maif train: {name} twice: abandoned at iteration {trainer.iteration} without "
            f"writing a checkpoint; {where}\n"
        )
        return 128 + stop.signum
    except CheckpointWriteError as err:
        sys.stderr.write(f"maif train: error: {err.strerror}\n")
        return 1
    if trainer.stop_requested is not None:
        signum = int(getattr(signal, trainer.stop_requested, signal.SIGINT))
        sys.stderr.write(
            f"maif train: {trainer.stop_requested}: stopped at iteration {trainer.iteration} "
            f"({trainer.frames} frames); checkpoint written to {trainer.checkpoint_path}; "
            f"continue with: maif train resume={trainer.out_dir}\n"
        )
        return 128 + signum
    return 0


def _level_help() -> str:
    """The keys of one ``curriculum.levels`` entry, from :class:`LevelConfig`'s comments."""
    from maif.cli import _show

    rows = [(f"{name}={_show(default)}", comment) for name, default, comment in level_keys()]
    width = max(len(row) for row, _ in rows)
    lines = [
        "curriculum.levels entries (LevelConfig; e.g. 'curriculum.levels=[{map_size:[32,48],"
        "num_agents:[10,20],layout:[paper,scattered],dynamic:0.25}]'):"
    ]
    lines += [f"  {row:<{width}}  {comment}" for row, comment in rows]
    return "\n".join(lines)


def HELP():  # noqa: N802 - the command's help, as maif.cli reads it
    """``maif train --help``: every key of :class:`TrainConfig` with its default and comment."""
    from maif.cli import CommandHelp

    presets = sorted(p.stem for p in (_config_dir() / "experiment").glob("*.yaml"))
    return CommandHelp(
        usage="train experiment=NAME out_dir=DIR [resume=PATH] [key=value ...]",
        purpose="Train MFC-EQ. Overrides are hydra key=value over the presets "
        f"experiment={'|'.join(presets)} (configs/experiment/), which override the defaults "
        "below; logger=wandb is short for logger.backend=wandb. resume=PATH (a checkpoint or a "
        "run directory) continues a run with its own config, overrides apply on top. "
        "Unknown keys are errors, with or without +.",
        keys=[
            *schema_keys(),
            ("print_config", False, "print the resolved config and exit"),
            ("overwrite", False, "delete the run already in out_dir and start afresh"),
        ],
        examples=["maif train experiment=smoke out_dir=runs/smoke optim.lr=1e-3"],
        notes="maif train --cfg job ... (or print_config=true) prints the resolved config as "
        "YAML and exits without training.\n\n" + _level_help(),
    )


def _print_config_requested(argv: list[str]) -> tuple[bool, list[str]]:
    """Strip ``--cfg job`` / ``print_config=BOOL`` from ``argv``."""
    rest, wanted, items = [], False, list(argv)
    while items:
        item = items.pop(0)
        if item == "--cfg":
            what = items.pop(0) if items else None
            if what != "job":
                raise ValueError(f"--cfg takes 'job' (the resolved config), got {what!r}")
            wanted = True
        elif item.lstrip("+").startswith("print_config="):
            value = item.split("=", 1)[1].lower()
            if value not in ("true", "false"):
                raise ValueError(f"print_config must be true or false, got {value!r}")
            wanted = wanted or value == "true"
        else:
            rest.append(item)
    return wanted, rest


def train_main(argv: list[str]) -> int:
    """Entry point of ``maif train``; returns 0, 1 (a checkpoint write failed), or
    130 / 143 after SIGINT / SIGTERM (the checkpoint written)."""
    from maif.cli import is_help, print_help

    if is_help(argv):
        return print_help("train")
    print_config, argv = _print_config_requested(list(argv))
    argv, overwrite = _pop_overwrite(argv)
    resuming = any(a.startswith("resume=") and a != "resume=null" for a in argv)
    if resuming and overwrite:
        raise ValueError("overwrite=true starts a fresh run; it cannot be combined with resume=")
    cfg = _resume_config(argv) if resuming else load_config(argv)
    if print_config:
        sys.stdout.write(OmegaConf.to_yaml(OmegaConf.structured(cfg)))
        return 0
    from maif.trainers.trainer import MFCEQTrainer

    if not cfg.resume:
        _prepare_out_dir(Path(cfg.out_dir), overwrite)
    trainer = MFCEQTrainer(cfg)
    if cfg.resume:
        trainer.load(cfg.resume)
    code = _run(trainer)
    if code:
        return code
    log.info(
        "done: %d frames, %d updates, level %d, checkpoint %s",
        trainer.frames,
        trainer.updates,
        trainer.curriculum.level,
        trainer.checkpoint_path,
    )
    return 0
