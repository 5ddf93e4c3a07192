"""Loggers of ``maif train``, through ``torchrl.record.loggers``.

``logger.backend=csv`` (default, no account needed) writes ``out_dir/logs/<exp>/scalars/*.csv``;
``logger.backend=wandb`` writes a W&B run under ``out_dir/wandb`` (offline unless
``logger.wandb_mode=online`` and the user has configured an account); ``none`` logs nothing.

Example:
    >>> import tempfile
    >>> from maif.trainers.config import TrainConfig
    >>> from maif.trainers.loggers import make_logger
    >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
    >>> logger = make_logger(TrainConfig(), tmp.name)
    >>> type(logger).__name__
    'CSVLogger'
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from torchrl.record.loggers import CSVLogger

__all__ = ["make_logger"]

log = logging.getLogger(__name__)


def _wandb_logger_cls():
    from torchrl.record.loggers import WandbLogger

    class GifWandbLogger(WandbLogger):
        """``WandbLogger`` that can also log a GIF file (``log_gif``)."""

        def log_gif(self, name: str, path: str | Path, step: int | None = None) -> None:
            import wandb

            self.experiment.log({name: wandb.Video(str(path), format="gif")}, step=step)

    return GifWandbLogger


def make_logger(cfg, out_dir: str | Path):
    """Build the logger named by ``cfg.logger.backend``."""
    out_dir = Path(out_dir)
    exp = cfg.experiment
    backend = cfg.logger.backend
    if backend == "none":
        return None
    if backend == "csv":
        return CSVLogger(exp, log_dir=str(out_dir / "logs"))
    if backend == "wandb":
        mode = cfg.logger.wandb_mode
        if mode not in ("offline", "online"):
            raise ValueError(f"logger.wandb_mode must be 'offline' or 'online', got {mode!r}")
        try:
            cls = _wandb_logger_cls()
        except ImportError as err:
            raise ValueError("logger=wandb needs wandb: pip install 'maif[wandb]'") from err
        os.environ.setdefault("WANDB_SILENT", "true")
        (out_dir / "wandb").mkdir(parents=True, exist_ok=True)
        return cls(
            exp, offline=mode == "offline", save_dir=str(out_dir), project=cfg.logger.project
        )
    raise ValueError(f"logger.backend must be 'csv', 'wandb' or 'none', got {backend!r}")
