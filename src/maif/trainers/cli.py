"""``maif train experiment=NAME out_dir=DIR [resume=PATH] [key=value ...]``.

Overrides are hydra's ``key=value`` over the presets in ``configs/``; ``logger=wandb`` is short
for ``logger.backend=wandb``. With ``resume=PATH`` (a checkpoint or a run directory) the run
continues with the checkpoint's own config; overrides given beside it (``collector.total_frames``,
``max_iterations``, ...) apply on top.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

from omegaconf import OmegaConf

from maif.trainers.config import (
    TrainConfig,
    check_keys,
    register_configs,
    schema_keys,
    unknown_keys,
)

__all__ = ["CONFIG_DIR", "HELP", "load_config", "train_main"]

log = logging.getLogger(__name__)

#: ``configs/`` of the source tree (``MAIF_CONFIG_DIR`` overrides it).
CONFIG_DIR = Path(__file__).resolve().parents[3] / "configs"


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
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), node))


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

    from maif.trainers.checkpoint import read_checkpoint, resolve_checkpoint

    items = dict(o.split("=", 1) for o in _normalise(overrides))
    path = resolve_checkpoint(items.pop("resume"))
    saved = read_checkpoint(path)["config"]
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
        keys=[*schema_keys(), ("print_config", False, "print the resolved config and exit")],
        examples=["maif train experiment=smoke out_dir=runs/smoke optim.lr=1e-3"],
        notes="maif train --cfg job ... (or print_config=true) prints the resolved config as "
        "YAML and exits without training.",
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
    """Entry point of ``maif train``."""
    from maif.cli import is_help, print_help

    if is_help(argv):
        return print_help("train")
    print_config, argv = _print_config_requested(list(argv))
    if print_config:
        resuming = any(a.startswith("resume=") and a != "resume=null" for a in argv)
        cfg = _resume_config(argv) if resuming else load_config(argv)
        sys.stdout.write(OmegaConf.to_yaml(OmegaConf.structured(cfg)))
        return 0
    from maif.trainers.trainer import MFCEQTrainer

    resuming = any(a.startswith("resume=") and a != "resume=null" for a in argv)
    cfg = _resume_config(argv) if resuming else load_config(argv)
    trainer = MFCEQTrainer(cfg)
    if cfg.resume:
        trainer.load(cfg.resume)
    trainer.train()
    log.info(
        "done: %d frames, %d updates, level %d, checkpoint %s",
        trainer.frames,
        trainer.updates,
        trainer.curriculum.level,
        trainer.checkpoint_path,
    )
    return 0
