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

__all__ = ["finish_logger", "make_logger"]

log = logging.getLogger(__name__)


def _wandb_logger_cls():
    from torchrl.record.loggers import WandbLogger

    class GifWandbLogger(WandbLogger):
        """``WandbLogger`` that can log a GIF file (``log_gif``) and be finished (``finish``).

        ``finish`` closes the W&B run (``maif train`` calls it when ``train()`` returns or
        raises), so a second trainer in the same process gets its own run; logging after
        ``finish`` resumes the same run id.
        """

        _finished = False

        def _live(self):
            if self._finished:
                self._wandb_kwargs.update(id=self.experiment.id, resume="allow")
                self.experiment = self._create_experiment()
                self._finished = False
            return self.experiment

        def log_scalar(self, name: str, value: float, step: int | None = None) -> None:
            self._live()
            super().log_scalar(name, value, step=step)

        def log_hparams(self, cfg) -> None:
            self._live()
            super().log_hparams(cfg)

        def log_gif(self, name: str, path: str | Path, step: int | None = None) -> None:
            import wandb

            self._live().log({name: wandb.Video(str(path), format="gif")}, step=step)

        def finish(self, exit_code: int = 0) -> None:
            """Finish the W&B run (idempotent); ``exit_code != 0`` marks it failed."""
            if not self._finished:
                self.experiment.finish(exit_code=exit_code)
                self._finished = True

    return GifWandbLogger


def finish_logger(logger, exit_code: int = 0) -> None:
    """Finish ``logger``'s run if it has one to finish (W&B); a no-op for CSV or ``None``."""
    finish = getattr(logger, "finish", None)
    if finish is not None:
        finish(exit_code=exit_code)


def make_logger(cfg, out_dir: str | Path):
    """Build the logger named by ``cfg.logger.backend``.

    ``wandb`` writes its run under ``out_dir/wandb`` and passes the mode and ``silent`` to
    ``wandb.init`` as settings, so the process environment (``WANDB_MODE``, ``WANDB_SILENT``)
    is left as it was.
    """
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
            import wandb
        except ImportError as err:
            raise ValueError("logger=wandb needs wandb: pip install 'maif[wandb]'") from err
        (out_dir / "wandb").mkdir(parents=True, exist_ok=True)
        silent = os.environ.get("WANDB_SILENT", "true").lower() in ("1", "true", "yes")
        # offline=False: torchrl would set os.environ["WANDB_MODE"] = "dryrun" for good
        return cls(
            exp,
            offline=False,
            save_dir=str(out_dir),
            project=cfg.logger.project,
            mode=mode,
            settings=wandb.Settings(silent=silent),
        )
    raise ValueError(f"logger.backend must be 'csv', 'wandb' or 'none', got {backend!r}")
