"""The reusable MFC-EQ trainer (paper Algorithm 1) composed from torchrl pieces.

One iteration: collect a batch with the exploration policy -> store it (and optionally write it
to a dataset) -> record finished episodes in the curriculum -> ``updates_per_batch`` gradient
steps of the envelope loss, each followed by a soft target update and a homotopy step -> anneal
the exploration -> sync the collectors' weights -> log, evaluate, checkpoint. Promotion to a
new curriculum level rebuilds the collectors (and empties the buffer when the agent count
changes, since transitions of different ``M`` do not stack).

With ``demo.dataset`` set (DQfD; :mod:`maif.trainers.demos`), every batch mixes in a scheduled
share of demonstration rows from their own never-evicted buffer, the
:class:`~maif.objectives.DemonstrationMarginLoss` joins the envelope loss (all ``loss_*``
entries are summed), and ``demo.pretrain_updates`` updates on demonstrations alone precede the
first collection.

The periodic evaluation runs on instances of the current level and on fixed held-out sets
(``eval.instances``); ``eval.best`` keeps ``checkpoints/best.pt`` by one of its metrics and
``eval.patience`` stops a run that no longer improves it (:mod:`maif.trainers.best`).

Every piece can be passed in instead of built from the config, and hooks
(``post_collect``, ``post_update``, ``post_iteration``, ``post_eval``) receive the trainer and a
tensordict or dict of what just happened.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.objectives import HardUpdate
from tqdm.auto import tqdm

from maif.data.instances import load_instances
from maif.data.solutions import summarize
from maif.data.trajectories import TransitionWriter, prefill_buffer
from maif.envs import find_shaping, preference_low
from maif.metrics import path_metrics
from maif.modules import exploration_module, get_precision
from maif.solvers.rollout import greedy_rollout
from maif.trainers import builders
from maif.trainers.best import BestTracker
from maif.trainers.calibration import start_layouts
from maif.trainers.checkpoint import (
    check_state_dict,
    read_checkpoint,
    read_resumable,
    rng_state,
    set_rng_state,
    with_still_input,
    with_widened_network,
    write_checkpoint,
)
from maif.trainers.config import TrainConfig
from maif.trainers.curriculum import Curriculum
from maif.trainers.demos import DemoReplay, make_demo_loss
from maif.trainers.loggers import finish_logger, make_logger

__all__ = ["MFCEQTrainer", "HOOK_EVENTS"]

log = logging.getLogger(__name__)

HOOK_EVENTS = ("post_collect", "post_update", "post_iteration", "post_eval")


def _in_turn(collectors: list, start: int = 0):
    """The collectors' batches in turn (one each, round after round, the first from
    ``collectors[start]``) until one runs out."""
    iterators = [iter(c) for c in collectors]
    iterators = iterators[start:] + iterators[:start]
    while True:
        for it in iterators:
            batch = next(it, None)
            if batch is None:
                return
            yield batch


def _check_device(value_network, device: str) -> None:
    """Every parameter of the learner's network on ``TrainConfig.device`` (the samples go there)."""
    want = torch.device(device)
    for name, p in value_network.named_parameters():
        if p.device.type != want.type or (want.index is not None and p.device != want):
            raise ValueError(
                f"device={device!r}, but the value network's parameter {name!r} is on "
                f"{p.device}: move the network there (value_network.to({device!r})) or set "
                "device to where it lives"
            )


class MFCEQTrainer:
    """Train MFC-EQ from a :class:`~maif.trainers.config.TrainConfig`.

    Args:
        cfg: the config (a ``TrainConfig`` or an OmegaConf node of one).

    Keyword Args:
        value_network, policy, loss, optimizer, replay_buffer, target_updater, homotopy,
        curriculum, logger: pieces to use instead of building them from ``cfg``.
        replay_buffer_factory: builds an empty buffer (used for each new team size: when the
            curriculum changes the agent count, and for every team size of a level with
            several; default: from ``cfg.buffer`` unless ``replay_buffer`` was given).
        collector_factory: ``(policy, map_size, num_agents, seed, total_frames) -> collector``
            for the current level (``map_size`` is the level's: an int, or a list of sizes for
            a mixed level; :attr:`Curriculum.spec <maif.trainers.curriculum.Curriculum.spec>`
            has the rest of it). A level with several team sizes gets one collector per team
            size (``num_agents`` one of them), whose batches the trainer takes in turn.

    Example:
        >>> import tempfile
        >>> from maif.trainers import MFCEQTrainer, load_config
        >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
        >>> cfg = load_config(["experiment=smoke", f"out_dir={tmp.name}",
        ...                    "collector.total_frames=64", "progress=false", "eval.every=0"])
        >>> trainer = MFCEQTrainer(cfg)
        >>> trainer.train().frames
        64
    """

    def __init__(
        self,
        cfg: TrainConfig,
        *,
        value_network=None,
        policy=None,
        loss=None,
        optimizer=None,
        replay_buffer=None,
        replay_buffer_factory: Callable | None = None,
        target_updater=None,
        homotopy=None,
        curriculum: Curriculum | None = None,
        logger=None,
        collector_factory: Callable | None = None,
    ) -> None:
        if not isinstance(cfg, TrainConfig):
            cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), cfg))
        self.cfg = cfg
        torch.manual_seed(cfg.seed)
        self.out_dir = Path(cfg.out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if value_network is None:
            value_network = builders.make_value_network(
                cfg.model, cfg.env.fov, precision=cfg.precision, device=cfg.device
            )
            log.info("precision=%s: %s", cfg.precision, get_precision(value_network))
        _check_device(value_network, cfg.device)
        self.value_network = value_network
        self.policy = policy or builders.make_policy(self.value_network, cfg.exploration)
        # with its buffers (zeta, the estimator's gamma) on the learner's device as well
        self.loss = (loss or builders.make_loss(self.value_network, cfg.loss)).to(cfg.device)
        #: the n-step fold of collected batches (``loss.n_step > 1``), else ``None``
        self.n_step = builders.make_n_step(self.loss, cfg.loss)
        self.optimizer = optimizer or builders.make_optimizer(self.loss, cfg.optim)
        self.replay_buffer_factory = replay_buffer_factory or (
            None if replay_buffer is not None else self._default_buffer
        )
        #: the buffer of the team size collected last (the one the updates sample)
        self.replay_buffer = replay_buffer or self.replay_buffer_factory()
        #: one replay buffer per team size of the current level (:meth:`_use_buffer`); the
        #: first buffer is taken by the first team size collected
        self.replay_buffers: dict[int, object] = {}
        self.target_updater = target_updater or builders.make_target_updater(self.loss, cfg.loss)
        self.homotopy = homotopy or builders.make_homotopy(self.loss, cfg.loss)
        self.curriculum = curriculum or Curriculum(
            cfg.curriculum.levels,
            cfg.curriculum.threshold,
            cfg.curriculum.window,
            judge=cfg.curriculum.judge,
        )
        for k, spec in enumerate(self.curriculum.specs):  # a bad instance set fails now
            try:
                builders.check_instance_sets(spec)
            except ValueError as err:
                raise ValueError(f"curriculum level {k}: {err}") from None
        self.logger = logger if logger is not None else make_logger(cfg, self.out_dir)
        self.collector_factory = collector_factory or self._default_collector
        self.hooks: dict[str, list[Callable]] = {e: [] for e in HOOK_EVENTS}
        self.writer = (
            TransitionWriter(cfg.buffer.write_dataset) if cfg.buffer.write_dataset else None
        )
        self.iteration = self.frames = self.updates = 0
        #: set by :meth:`request_stop` (e.g. from a signal handler): the loop ends after the
        #: current iteration and writes its checkpoint.
        self.stop_requested: str | None = None
        self._collectors_built = 0
        self._batch_agents: int | None = None  # M of the batch collected last
        self._resumed_agents: int | None = None  # ... before the checkpoint this run resumed
        self.demos = self.demo_loss = None
        if cfg.demo.stall_patience is not None and cfg.model.still_steps <= 0:
            raise ValueError(
                "demo.stall_patience reads the still counts of the rows: set model.still_steps "
                "(and write the demonstrations with it)"
            )
        if cfg.demo.dataset:  # DQfD: a never-evicted demo buffer and the margin loss
            self.demos = DemoReplay.from_config(
                cfg.demo, self._transition_keys(), cfg.seed, steps_key=self._steps_key()
            )
            self.demo_loss = make_demo_loss(
                self.value_network, cfg.demo, getattr(self.loss, "team_reduction", None)
            )
        self.heldout = _heldout_sets(cfg.eval.instances)  # name -> instances, read once
        self.best = _best_tracker(cfg, list(self.heldout))
        flags = [k for k in ("init_optimizer", "init_widen") if getattr(cfg, k)]
        if flags and not cfg.init_from:
            raise ValueError(f"{'=true and '.join(flags)}=true need init_from=CKPT to act on")
        if cfg.init_from and not cfg.resume:
            self.init_weights(cfg.init_from)
        if cfg.buffer.prefill_from:
            n = prefill_buffer(
                self.replay_buffer, cfg.buffer.prefill_from, steps_key=self._steps_key()
            )
            log.info("pre-filled the replay buffer with %d transitions", n)
        if self.logger is not None:
            self.logger.log_hparams(OmegaConf.to_container(OmegaConf.structured(cfg)))

    # ------------------------------------------------------------------ hooks
    def register_hook(self, event: str, fn: Callable) -> None:
        """Call ``fn(trainer, payload)`` at ``event`` (one of :data:`HOOK_EVENTS`)."""
        if event not in self.hooks:
            raise ValueError(f"unknown hook event {event!r}; events: {list(HOOK_EVENTS)}")
        self.hooks[event].append(fn)

    def _call(self, event: str, payload) -> None:
        for fn in self.hooks[event]:
            fn(self, payload)

    # ------------------------------------------------------------------ collection
    def _default_collector(self, policy, map_size, num_agents, seed, total_frames):
        level = self.curriculum.spec
        return builders.make_collector(
            self.cfg.env,
            self.cfg.collector,
            policy,
            map_size,
            num_agents,
            seed,
            total_frames,
            gamma=self.loss.gamma,
            layout=level.layout,
            start_frames=self.frames,  # the preference curriculum continues from here
            dynamic=level.dynamic,
            switch_step=level.switch_step,
            still=self.cfg.exploration.escape is not None or self.cfg.model.still_steps > 0,
            instances=level.instance_sets,
            instances_share=level.instances_share,
        )

    def _sync_weights(self, collector) -> None:
        """Push the learner's policy (weights and exploration buffers) to the collectors."""
        if isinstance(collector, Collector):
            collector.update_policy_weights_()  # in-process: the policy object is shared
        else:
            collector.update_policy_weights_(self.policy)  # worker processes / Ray actors

    def _steps_key(self):
        """The n-step rows' ``steps_to_next_obs`` key (``None`` for one-step TD)."""
        return None if self.n_step is None else self.n_step.steps_key

    def _transition_keys(self) -> list:
        keys = [*self.loss.in_keys, ("next", "truncated")]
        if self.n_step is not None:
            keys.append(self.n_step.steps_key)
        return list(dict.fromkeys(keys))

    # ------------------------------------------------------------------ one iteration
    def _sample(self) -> TensorDictBase:
        if self.demos is None:
            return self.replay_buffer.sample()
        online = self.updates - self.demos.pretrained
        return self.demos.batch(self.replay_buffer, self.cfg.buffer.batch_size, online)

    def _update(self) -> dict[str, float]:
        stats: dict[str, float] = {}
        for _ in range(self.cfg.optim.updates_per_batch):
            stats.update(self._gradient_step(self._sample()))
        return stats

    def _pretrain(self) -> None:
        """``demo.pretrain_updates`` updates on demonstrations only, before collecting."""
        todo = self.demos.pretrain_updates - self.demos.pretrained
        if todo <= 0:
            return
        M = self.curriculum.spec.team_sizes[0]
        if self.demos.use_agents(M) == 0:
            raise ValueError(
                f"demo.pretrain_updates={self.demos.pretrain_updates} but demo.dataset has no "
                f"rows with {M} agents (the first level's); rows per agent count: "
                f"{self.demos.counts}"
            )
        log.info("pre-training on demonstrations: %d updates", todo)
        for _ in range(todo):
            stats = self._gradient_step(self.demos.pretrain_batch(self.cfg.buffer.batch_size))
            self.demos.pretrained += 1
        if self.logger is not None:
            for k, v in stats.items():
                if v == v:
                    self.logger.log_scalar(k.replace("train/", "pretrain/"), v, step=0)

    def _gradient_step(self, sample: TensorDictBase) -> dict[str, float]:
        """One update: losses, clipping, optimizer, target and homotopy steps, priorities."""
        stats: dict[str, float] = {}
        sample = sample.to(self.cfg.device)
        out = self.loss(sample)
        if self.demo_loss is not None:
            out.update(self.demo_loss(sample))
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        total.backward()
        if self.cfg.optim.grad_clip > 0:
            grad_norm = torch.nn.utils.clip_grad_norm_(
                self.loss.value_network_params.values(True, True), self.cfg.optim.grad_clip
            )
            stats["train/grad_norm"] = float(grad_norm)
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        self.target_updater.step()
        self.homotopy.step()
        if self.cfg.buffer.prioritized:
            collected = sample if "demo" not in sample else sample[~sample["demo"].reshape(-1)]
            if collected.numel():  # the buffer's sampler keeps its priorities on the CPU
                self.replay_buffer.update_tensordict_priority(collected.to("cpu"))
        self.updates += 1
        stats.update(
            {
                "train/loss": float(total.detach()),
                "train/l_a": float(out["l_a"]),
                "train/l_b": float(out["l_b"]),
                "train/zeta": float(out["zeta"]),
            }
        )
        if self.demo_loss is not None:
            stats["train/loss_demo"] = float(out["loss_demo"].detach())
            stats["train/demo_accuracy"] = float(out["demo_accuracy"])
            stats["train/demo_fraction"] = float(out["demo_fraction"])
        self._call("post_update", out)
        return stats

    def _store(self, batch: TensorDictBase) -> TensorDictBase:
        """Store a collected batch; returns its one-step rows (for the curriculum and hooks).

        With ``loss.n_step > 1`` the buffer gets the batch's n-step rows (``NStepReturns``)
        and ``buffer.write_dataset`` the one-step rows, as collected.
        """
        keys = self._transition_keys()
        data = batch.reshape(-1).select(*keys, strict=False).cpu()
        M = data["agents"].shape[-1]
        self._use_buffer(M)
        self._batch_agents = M
        if self.demos is not None:
            self.demos.use_agents(M)
        if self.writer is not None:
            self.writer.write(data)
        if self.n_step is None:
            self.replay_buffer.extend(data)
        else:
            folded = self.n_step(batch.select(*keys, self.n_step.step_key, strict=False))
            self.replay_buffer.extend(folded.reshape(-1).select(*keys, strict=False).cpu())
        return data

    def _default_buffer(self, num_agents: int | None = None):
        """A buffer from ``cfg.buffer``; a memmap storage gets its own folder per team size."""
        scratch = self.out_dir / "buffer_storage"
        if num_agents is not None:
            scratch = scratch / f"agents_{num_agents}"
        return builders.make_replay_buffer(self.cfg.buffer, scratch)

    def _new_buffer(self, num_agents: int):
        if self.replay_buffer_factory is None:
            raise ValueError(
                f"no replay buffer for {num_agents} agents (buffers: "
                f"{sorted(self.replay_buffers) or 'none'}): pass replay_buffer_factory= so the "
                "trainer can build one for each team size"
            )
        if self.replay_buffer_factory == self._default_buffer:
            return self._default_buffer(num_agents)
        return self.replay_buffer_factory()

    def _use_buffer(self, num_agents: int) -> None:
        """Make the buffer of ``num_agents`` agents :attr:`replay_buffer` (built when new).

        Buffers of team sizes the current level does not have are dropped (a curriculum
        promotion that changes the agent count starts a new buffer, as before levels had
        several team sizes); the first buffer goes to the first team size collected."""
        buffers = self.replay_buffers
        level = set(self.curriculum.spec.team_sizes)
        for m in [m for m in buffers if m not in level]:
            log.info("agent count %d is not in this level: dropping its replay buffer", m)
            del buffers[m]
        if num_agents not in buffers:
            if not buffers and self._batch_agents is None:
                buffers[num_agents] = self.replay_buffer  # the first (maybe pre-filled) one
            else:
                log.info("agent count %d: starting a new replay buffer", num_agents)
                buffers[num_agents] = self._new_buffer(num_agents)
        self.replay_buffer = buffers[num_agents]

    def _step_exploration(self, frames: int) -> float | None:
        last = exploration_module(self.policy)
        if last is not None:
            last.step(frames)
            for name in ("beta", "epsilon"):
                if hasattr(last, name):
                    return float(getattr(last, name))
        return None

    def _make_collectors(self) -> list:
        """The current level's collectors: one per team size (seeds as with one, then apart)."""
        level = self.curriculum.spec  # its map_size may be a list (a mixed level)
        seed = self.cfg.seed + 1_000_003 * (self._collectors_built + 1) + self.iteration
        self._collectors_built += 1
        remaining = self.cfg.collector.total_frames - self.frames
        log.info(
            "collectors of curriculum level %d: %s",
            self.curriculum.level,
            self.curriculum.describe(),
        )
        return [
            self.collector_factory(self.policy, level.map_size, M, seed + 7_919 * k, remaining)
            for k, M in enumerate(level.team_sizes)
        ]

    def _first_turn(self) -> int:
        """Where the turns of the level's collectors start: after the team size collected last
        (in this run, or before the checkpoint it resumed), so a resumed run goes on with the
        next team size; at the first one on a new run or a level without that size."""
        sizes = list(self.curriculum.spec.team_sizes)
        last = self._batch_agents if self._batch_agents is not None else self._resumed_agents
        return (sizes.index(last) + 1) % len(sizes) if last in sizes else 0

    def _iteration(self, batch: TensorDictBase, collectors: list, timers: dict) -> bool:
        t0 = time.perf_counter()
        data = self._store(batch)
        self.frames += batch.numel()
        promoted = self.curriculum.record(data["next", "terminated"], data["next", "done"])
        self._call("post_collect", data)
        stats = {}
        if len(self.replay_buffer) >= self.cfg.collector.init_random_frames:
            stats = self._update()
        explore = self._step_exploration(batch.numel())
        for collector in collectors:
            self._sync_weights(collector)
        timers["update"] = time.perf_counter() - t0
        self.iteration += 1
        level_map = self.curriculum.current[0]
        stats.update(
            {
                "train/success_rate": self.curriculum.success_rate,
                "train/episodes": float(self.curriculum.episodes),
                "train/level": float(self.curriculum.level),
                "train/map_size": float(level_map),
                "train/num_agents": float(self._batch_agents),
                "train/updates": float(self.updates),
                "timers/collect_s": timers["collect"],
                "timers/update_s": timers["update"],
                "timers/frames_per_s": batch.numel() / max(timers["collect"], 1e-9),
            }
        )
        if explore is not None:
            stats["train/exploration"] = explore
        env = self.cfg.env
        if env.preference is None and env.preference_low > 0:  # the preference curriculum
            low = preference_low(self.frames, env.preference_low, 0.0, env.preference_widen_frames)
            stats["train/preference_low"] = low
        if self.logger is not None and self.iteration % self.cfg.logger.log_every == 0:
            for k, v in stats.items():
                if v == v:  # skip nan
                    self.logger.log_scalar(k, v, step=self.frames)
        every = self.cfg.eval.every
        if every and self.iteration % every == 0:
            metrics = self.evaluate()
            if "eval/success_rate" in metrics:  # the level's own evaluation ran
                promoted = self.curriculum.record_eval(metrics["eval/success_rate"]) or promoted
            self._judge_best(metrics)
        if self.cfg.checkpoint_every and self.iteration % self.cfg.checkpoint_every == 0:
            self.save()
        self._call("post_iteration", stats)
        self.last_stats = stats
        return promoted

    # ------------------------------------------------------------------ main loop
    def request_stop(self, reason: str = "stop requested") -> None:
        """End :meth:`train` after the current iteration (it then writes its checkpoint)."""
        self.stop_requested = reason

    def _done(self) -> bool:
        if self.stop_requested is not None:
            return True
        it = self.cfg.max_iterations
        return self.frames >= self.cfg.collector.total_frames or (
            it is not None and self.iteration >= it
        )

    def train(self) -> MFCEQTrainer:
        """Run until ``collector.total_frames`` (or ``max_iterations``); returns ``self``."""
        bar = tqdm(
            total=self.cfg.collector.total_frames,
            initial=self.frames,
            disable=not self.cfg.progress,
            unit="frames",
            dynamic_ncols=True,
        )
        try:
            if self.demos is not None:
                self._pretrain()
            while not self._done():
                collectors = self._make_collectors()
                try:
                    for collector in collectors:
                        for shaping in find_shaping(getattr(collector, "env", None)):
                            shaping.check_gamma(self.loss.gamma)
                        self._sync_weights(collector)
                    t = time.perf_counter()
                    for batch in _in_turn(collectors, self._first_turn()):
                        timers = {"collect": time.perf_counter() - t}
                        promoted = self._iteration(batch, collectors, timers)
                        bar.update(batch.numel())
                        bar.set_postfix(
                            success=f"{self.curriculum.success_rate:.2f}",
                            level=self.curriculum.level,
                        )  # one rate on the bar: tqdm's own frames/s
                        if promoted or self._done():
                            break
                        t = time.perf_counter()
                    else:
                        break  # a collector ran out of frames
                finally:
                    for collector in collectors:
                        collector.shutdown()
        except BaseException:
            finish_logger(self.logger, exit_code=1)  # a failed run is closed, not abandoned
            raise
        finally:
            bar.close()
        self.save()
        finish_logger(self.logger)
        return self

    # ------------------------------------------------------------------ evaluation
    def evaluate(self) -> dict[str, float]:
        """Rollouts on instances of the current level at ``eval.preference``: greedy, or the
        Boltzmann policy of ``solver=mfceq`` with ``eval.beta`` (seeded by the iteration).

        A mixed level is evaluated on its mixture (the generator its collectors sample), the
        same instances at every evaluation of the level. A level with several team sizes
        splits ``eval.num_episodes`` between them (the first sizes get the remainder) and also
        logs ``eval/success_rate_M{m}`` for each; a level with both layouts logs
        ``eval/success_rate_paper`` and ``eval/success_rate_scattered`` (each instance's
        layout read from the instance, :func:`~maif.trainers.calibration.start_layouts`)."""
        cfg = self.cfg
        metrics, first = self._evaluate_level() if cfg.eval.num_episodes > 0 else ({}, None)
        if self.heldout:
            metrics.update(self._evaluate_heldout())
        if self.logger is not None:
            for k, v in metrics.items():
                self.logger.log_scalar(k, v, step=self.frames)
        n_eval = self.iteration // max(cfg.eval.every, 1)
        if cfg.eval.gif_every and first is not None and n_eval % cfg.eval.gif_every == 0:
            self._write_gif(*first)
        self._call("post_eval", metrics)
        log.info("eval at %d frames: %s", self.frames, metrics)
        return metrics

    def _evaluate_level(self) -> tuple[dict[str, float], tuple | None]:
        """The level's sampled evaluation: its metrics, and its first instance and paths."""
        cfg = self.cfg
        level = self.curriculum.spec
        sizes = level.team_sizes
        rows, layouts, first = [], [], None
        metrics = {}
        for k, M in enumerate(sizes):
            n = cfg.eval.num_episodes // len(sizes) + (k < cfg.eval.num_episodes % len(sizes))
            if n == 0:
                continue
            insts, paths, part = self._eval_team(M, n, seed=7_919 * k)
            first = first or (insts[0], paths[0])
            rows += part
            layouts += start_layouts(insts)
            if len(sizes) > 1:
                metrics[f"eval/success_rate_M{M}"] = sum(r["success"] for r in part) / n
        metrics = {**_summary(rows, "eval/"), **metrics}
        if len(level.layouts) > 1:
            for layout in level.layouts:
                wins = [r["success"] for r, lay in zip(rows, layouts, strict=True) if lay == layout]
                if wins:
                    metrics[f"eval/success_rate_{layout}"] = sum(wins) / len(wins)
        return metrics, first

    def _evaluate_heldout(self) -> dict[str, float]:
        """Every held-out set (``eval.instances``): ``eval/heldout/...`` pooled, and per set."""
        metrics, pooled = {}, []
        for name, insts in self.heldout.items():
            _, rows = self._rollout_rows(insts)
            metrics.update(_summary(rows, f"eval/heldout/{name}/"))
            pooled += rows
        return {**_summary(pooled, "eval/heldout/"), **metrics}

    def _judge_best(self, metrics: dict[str, float]) -> None:
        """Write ``checkpoints/best.pt`` on a new best ``eval.best``; stop after ``patience``."""
        if self.best is None:
            return
        if self.best.update(metrics, self.frames):
            self.save(self.best_path, buffer=False)
            log.info("new best eval/%s = %.4g", self.best.metric, self.best.value)
        elif self.best.exhausted:
            self.request_stop(
                f"no new best eval/{self.best.metric} in {self.best.patience} evaluations "
                f"(the best: {self.best.value:.4g} at {self.best.frames} frames, {self.best_path})"
            )
            log.info("stopping: %s", self.stop_requested)

    def _eval_team(self, num_agents: int, num: int, seed: int):
        """``num`` evaluation rollouts with ``num_agents`` agents: instances, paths, metrics."""
        cfg = self.cfg
        level = self.curriculum.spec
        gen = builders.make_generator(
            cfg.env,
            level.map_size,
            num_agents,
            seed=cfg.seed + 99_991 + self.curriculum.level + seed,
            layout=level.layout,
            dynamic=level.dynamic,
            switch_step=level.switch_step,
        )
        insts = gen.sample(num)
        paths, rows = self._rollout_rows(insts)
        return insts, paths, rows

    def _rollout_rows(self, insts) -> tuple[list, list[dict]]:
        """The evaluation policy's paths on ``insts`` and each one's :func:`path_metrics`."""
        cfg = self.cfg
        self.value_network.eval()
        out = greedy_rollout(
            self.value_network,
            insts,
            lam=cfg.eval.preference,
            max_steps=cfg.env.max_steps,
            fov=cfg.env.fov,
            device=cfg.device,
            beta=cfg.eval.beta,
            seed=self.iteration,
        )
        self.value_network.train()
        switch = "goals_switch" in insts.keys()  # dynamic formations (switch_step 0: none)
        rows = [
            path_metrics(
                out["paths"][i],
                insts["goals"][i],
                insts["goals_switch"][i] if switch else None,
                int(insts["switch_step"][i]) if switch else None,
            )
            for i in range(insts.shape[0])
        ]
        return out["paths"], rows

    def _write_gif(self, instance, paths) -> Path:
        from maif.envs.render import replay_frames, write_gif

        path = self.out_dir / "eval" / f"iter_{self.iteration:06d}.gif"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_gif(replay_frames(instance, paths), path)
        log_gif = getattr(self.logger, "log_gif", None)
        if log_gif is not None:
            log_gif("eval/episode", path, step=self.frames)
        return path

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_path(self) -> Path:
        return self.out_dir / "checkpoints" / "last.pt"

    @property
    def best_path(self) -> Path:
        """Where ``eval.best`` keeps the best evaluation's checkpoint."""
        return self.out_dir / "checkpoints" / "best.pt"

    def state_dict(self) -> dict:
        last = exploration_module(self.policy)
        explore = last._scheduler.state_dict() if last is not None else None
        return {
            "config": asdict(self.cfg),
            "loss": self.loss.state_dict(),
            "policy_network": self.value_network.state_dict(),
            "exploration": {
                "module": last.state_dict() if last is not None else None,
                "schedule": explore,
            },
            "optimizer": self.optimizer.state_dict(),
            "homotopy": self.homotopy.state_dict(),
            "curriculum": self.curriculum.state_dict(),
            "counters": {
                "iteration": self.iteration,
                "frames": self.frames,
                "updates": self.updates,
                "collectors_built": self._collectors_built,
                "last_team_size": self._batch_agents,
            },
            "rng": rng_state(),
            # the demo rows are not saved (reloaded from demo.dataset): only their fingerprints
            "demo": self.demos.state_dict() if self.demos is not None else None,
            "best": self.best.state_dict() if self.best is not None else None,
        }

    def save(self, path: str | Path | None = None, buffer: bool = True) -> Path:
        """Write a checkpoint (default ``out_dir/checkpoints/last.pt``), with the replay buffer
        beside it when ``buffer.checkpoint`` is set (and ``buffer`` is)."""
        path = Path(path) if path is not None else self.checkpoint_path
        write_checkpoint(self.state_dict(), path)
        if self.cfg.buffer.checkpoint and buffer:
            folder = path.with_name(path.name + ".buffer")
            if len(self.replay_buffers) > 1:  # one sub-folder per team size
                shutil.rmtree(folder, ignore_errors=True)
                for M, buffer in self.replay_buffers.items():
                    (folder / f"agents_{M}").mkdir(parents=True)
                    buffer.dumps(folder / f"agents_{M}")
            else:
                self.replay_buffer.dumps(folder)
        log.info("checkpoint: %s (iteration %d, %d frames)", path, self.iteration, self.frames)
        return path

    def _check_networks(self, state: dict, source: str, accepted: str) -> None:
        """One ``ValueError`` when ``state`` lacks or mismatches the value network or the loss."""
        for key, module in (("policy_network", self.value_network), ("loss", self.loss)):
            if key not in state:
                raise ValueError(f"{source} lacks {key!r}. {accepted}")
            check_state_dict(module.state_dict(), state[key], f"{source}: {key}", accepted)

    def load_state_dict(self, state: dict, source: str = "checkpoint") -> None:
        accepted = (
            "Accepted: a checkpoint of the same model config (resume= uses the checkpoint's own "
            "config; drop model.* overrides)."
        )
        self._check_networks(state, source, accepted)
        try:
            self.loss.load_state_dict(state["loss"])
            self.value_network.load_state_dict(state["policy_network"])
            self.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, KeyError, ValueError) as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ValueError(
                f"{source} does not match this model or optimizer: {first}. {accepted}"
            ) from None
        ex = state["exploration"]
        last = exploration_module(self.policy)
        saved_kind = state.get("config", {}).get("exploration", {}).get("kind")
        if saved_kind is not None and saved_kind != self.cfg.exploration.kind:
            log.info(
                "%s: exploration.kind %s -> %s, its schedule starts afresh",
                source,
                saved_kind,
                self.cfg.exploration.kind,
            )
        elif ex["module"] is not None and last is not None:
            last.load_state_dict(ex["module"])
            if ex["schedule"] is not None:
                last._scheduler.load_state_dict(ex["schedule"])
        self.homotopy.load_state_dict(state["homotopy"])
        self.curriculum.load_state_dict(state["curriculum"])
        c = state["counters"]
        self.iteration, self.frames, self.updates = c["iteration"], c["frames"], c["updates"]
        if self.cfg.loss.target_update == "hard" and isinstance(self.target_updater, HardUpdate):
            # the copy's phase: a resumed run copies on the same updates as an unbroken one
            self.target_updater.counter = self.updates % self.cfg.loss.target_period
        self._collectors_built = c.get("collectors_built", 0)
        self._resumed_agents = c.get("last_team_size")
        set_rng_state(state["rng"])
        demo = state.get("demo")
        if demo is not None and self.demos is not None:
            self.demos.check_state(demo)  # the same sets, unchanged (a clear error otherwise)
        elif (demo is None) != (self.demos is None):
            log.info("%s: demonstrations %s on resume", source, "added" if demo is None else "off")
        best = state.get("best")
        if self.best is not None and best is not None and not self.best.load_state_dict(best):
            log.info(
                "%s: it kept its best by eval/%s, this run by eval/%s: the best starts afresh",
                source,
                best.get("metric"),
                self.best.metric,
            )

    def init_weights(self, path: str | Path) -> None:
        """Start from the online and target networks of a checkpoint (``init_from=``, fine-tuning).

        Only the weights are taken, and with ``init_optimizer`` Adam's moments: the schedules
        (exploration, homotopy), the curriculum, the counters, the lr and the weight decay stay
        those of this fresh run, so a fine-tune runs its own config from its first iteration.
        Raises ``ValueError`` naming the mismatching parameters when the checkpoint's model
        config differs from ``cfg.model``.
        """
        path, state = read_resumable(path)
        source = f"init_from checkpoint {str(path)!r}"
        accepted = (
            "Accepted: a maif train checkpoint of the same model config (model.*), or of the "
            "same config without the stall input when model.still_steps > 0, or of narrower "
            "widths with init_widen=true."
        )
        saved = (state.get("config") or {}).get("model") or {}
        add_still = self.cfg.model.still_steps > 0 and not saved.get("still_steps", 0)
        if add_still:
            state = with_still_input(state)
            log.info(
                "%s: the stall input added (model.still_steps=%d, zero weights: the same Q "
                "until trained)",
                source,
                self.cfg.model.still_steps,
            )
        if self.cfg.init_widen:
            if add_still:  # the saved network has the stall input now
                still = {**saved, "still_steps": self.cfg.model.still_steps}
                state = dict(state, config={**state["config"], "model": still})
            names = [".".join(k) for k in self.loss.value_network_params.keys(True, True)]
            state = with_widened_network(state, self.value_network, self.cfg.env.fov, names)
            log.info(
                "%s: widened to this run's model.* (the same Q until trained; Adam's moments "
                "zero for the new weights)",
                source,
            )
        self._check_networks(state, source, accepted)
        # the networks' weights only: zeta and gamma stay this run's (its homotopy, its loss)
        own = self.loss.state_dict()
        own.update({k: v for k, v in state["loss"].items() if k.split(".")[0].endswith("_params")})
        self.loss.load_state_dict(own)
        self.value_network.load_state_dict(state["policy_network"])
        log.info("initialised the online and target networks from %s", path)
        if self.cfg.init_optimizer:
            self._init_optimizer(state, source, added_still_input=add_still)

    def _init_optimizer(self, state: dict, source: str, added_still_input: bool) -> None:
        """Adam's moments from ``state`` (``init_optimizer``); this run's lr and weight decay."""
        if added_still_input:
            raise ValueError(
                f"{source}: init_optimizer=true, but the checkpoint's network has no stall input "
                "(model.still_steps) and its optimizer state no moments for it: drop "
                "init_optimizer or model.still_steps"
            )
        if "optimizer" not in state:
            raise ValueError(f"{source} holds no optimizer state for init_optimizer=true")
        try:
            self.optimizer.load_state_dict(state["optimizer"])
        except (ValueError, KeyError, RuntimeError) as err:
            raise ValueError(
                f"{source}: its optimizer state does not fit this run's optimizer ({err}); "
                "drop init_optimizer=true to start Adam afresh"
            ) from None
        for group in self.optimizer.param_groups:  # load_state_dict restored the saved ones
            group["lr"], group["weight_decay"] = self.cfg.optim.lr, self.cfg.optim.weight_decay
        log.info("took the optimizer state of %s (lr %g)", source, self.cfg.optim.lr)

    def _check_buffer_steps(self, source: Path) -> None:
        """A loaded buffer's rows must be of this run's ``loss.n_step`` kind (one-step or not)."""
        if not len(self.replay_buffer):
            return
        key = getattr(self.loss.tensor_keys, "steps_to_next_obs", "steps_to_next_obs")
        has_steps = self.replay_buffer[:1].get(key, None) is not None
        if has_steps != (self.n_step is not None):
            kind = "n-step rows (with" if has_steps else "one-step rows (without"
            raise ValueError(
                f"the replay buffer {str(source)!r} holds {kind} {key!r}) but this run has "
                f"loss.n_step={self.cfg.loss.n_step}: resume with the loss.n_step the buffer was "
                "collected with, or set buffer.checkpoint=false to start an empty buffer"
            )

    def load(self, path: str | Path) -> None:
        """Restore a checkpoint written by :meth:`save` (and its buffer, if saved)."""
        state = read_checkpoint(path)
        self.load_state_dict(state, source=f"checkpoint {str(path)!r}")
        buf = Path(path).with_name(Path(path).name + ".buffer")
        if self.cfg.buffer.checkpoint and buf.is_dir():
            sizes = self.curriculum.spec.team_sizes
            parts = {M: buf / f"agents_{M}" for M in sizes if (buf / f"agents_{M}").is_dir()}
            if not parts:  # the buffer of a level with one team size: keyed by its rows
                parts = {None: buf}
            for k, (M, folder) in enumerate(parts.items()):
                self.replay_buffer = self.replay_buffer if k == 0 else self._new_buffer(M)
                self.replay_buffer.loads(folder)
                if M is None:
                    rows = self.replay_buffer
                    M = rows[:1]["agents"].batch_size[-1] if len(rows) else sizes[0]
                self.replay_buffers[M] = self.replay_buffer
                self._check_buffer_steps(folder)
        log.info("resumed from %s at iteration %d (%d frames)", path, self.iteration, self.frames)


def _summary(rows: list[dict], prefix: str) -> dict[str, float]:
    """:func:`~maif.data.solutions.summarize`'s success rate over ``rows`` and its makespan,
    F_avg and MIX(0.5) means over the solved (absent when none was), keyed ``prefix + name``."""
    summary = summarize(rows)
    keys = ("success_rate", "makespan", "F_avg", "MIX(0.5)")
    return {prefix + k: summary[k] for k in keys if summary[k] is not None}


def _heldout_sets(paths) -> dict[str, TensorDictBase]:
    """``eval.instances`` read once: set name (its folder's) -> instances."""
    sets: dict[str, TensorDictBase] = {}
    for raw in paths or ():
        name = Path(raw).name
        if name in sets:
            raise ValueError(
                f"eval.instances names two sets {name!r}: the held-out metrics are keyed by the "
                "folder name, so give each set its own"
            )
        insts = load_instances(raw)
        if insts.shape[0] == 0:
            raise ValueError(f"eval.instances: the set {str(raw)!r} holds no instances")
        sets[name] = insts
    return sets


def _best_tracker(cfg: TrainConfig, heldout: list[str]) -> BestTracker | None:
    """The :class:`BestTracker` of ``eval.best`` (``None`` without), its config checked."""
    ev = cfg.eval
    if ev.best is None:
        if ev.patience:
            raise ValueError("eval.patience counts evaluations without a new eval.best: set it")
        return None
    if not ev.every:
        raise ValueError("eval.best needs evaluations: set eval.every > 0")
    return BestTracker(ev.best, ev.patience, heldout, level_metrics=ev.num_episodes > 0)
