"""Config schemas of ``maif train`` (BenchMARL's split: a dataclass per piece + its builder).

The dataclasses hold the defaults, one comment per field; the YAML presets under ``configs/``
(``experiment=smoke|default|paper``) only override them. They are registered with hydra's
``ConfigStore`` so overrides are type-checked.

Example:
    >>> from maif.trainers.config import TrainConfig
    >>> cfg = TrainConfig()
    >>> cfg.curriculum.levels[0].map_size, cfg.loss.gamma
    (30, 0.95)
"""

from __future__ import annotations

import numbers
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "BufferConfig",
    "CollectorConfig",
    "CurriculumConfig",
    "DemoConfig",
    "EnvConfig",
    "EvalConfig",
    "ExplorationConfig",
    "LevelConfig",
    "LoggerConfig",
    "LossConfig",
    "ModelConfig",
    "OptimConfig",
    "TrainConfig",
    "check_keys",
    "level_keys",
    "register_configs",
    "schema_keys",
    "unknown_keys",
]


@dataclass
class LevelConfig:
    """One curriculum level: the distribution of instances the collectors sample.

    A plain level (one ``map_size``, one ``num_agents``, one ``layout``, ``dynamic=0``) is one
    :class:`maif.envs.InstanceGenerator`, exactly as before mixtures existed (the same seed
    gives the same instances). ``layout`` is the generator's: a curriculum may mix
    paper-protocol levels with scattered ones (``env.formation_size`` applies to the paper
    layout only).

    A mixed level is an :class:`maif.envs.InstanceMixture`, so every batch mixes its instances:
    ``map_size`` and ``layout`` may be lists, and the components are every
    ``(map_size, layout)`` pair, drawn equally often, each split by ``dynamic`` into a share of
    dynamic formations (goals switch at ``switch_step``, DESIGN §1; Table IV's setting) and
    static ones. A list of map sizes is a set of sizes, not a range. The env's map is the
    largest size (smaller maps are padded with obstacles), which :attr:`max_map_size` gives.

    ``num_agents`` may be a list of team sizes too (:attr:`team_sizes`). The instances of one
    env batch share their agent count, so the trainer runs one collector per team size, takes
    their batches in turn and keeps one replay buffer per team size: each update samples the
    buffer of the batch just collected, so every team size gets the same number of updates and
    none is forgotten while another trains. Every team size samples the same mixture of map
    sizes, layouts and dynamic formations.

    ``instances`` lists stored instance sets (directories of :func:`maif.data.save_instances`)
    to train on beside the generated ones, e.g. starts cut from a policy's failed rollouts: each
    set is an :class:`maif.envs.InstancePool` (uniform draws with replacement) serving the team
    size of its agents, and a team with sets draws ``instances_share`` of its instances from
    them (split equally), the rest from the generated mixture. Every set must hold one of the
    level's team sizes, on maps no larger than its largest ``map_size``
    (:func:`maif.trainers.builders.make_generator` checks when it loads them).

    Raises:
        ValueError: an empty or repeated ``map_size`` / ``num_agents`` / ``layout`` list, a size
            or team size < 1, an unknown layout, ``dynamic`` outside ``[0, 1]`` or
            ``switch_step < 1``, naming the field.

    Example:
        >>> lv = LevelConfig(map_size=[32, 48], num_agents=16, layout=["paper", "scattered"],
        ...                  dynamic=0.25)
        >>> lv.max_map_size, len(lv.components()), lv.components()[0]
        (48, 8, (32, 'paper', False, 0.1875))
        >>> lv.describe()
        'map 32|48, 16 agents, layout paper|scattered, 25% dynamic (switch at t=30)'
        >>> LevelConfig(32, 10).describe(), LevelConfig(32, 10).plain
        ('map 32, 10 agents, layout paper', True)
        >>> teams = LevelConfig(32, [10, 20, 30], layout=["paper", "scattered"])
        >>> teams.team_sizes, teams.plain, teams.describe()
        ((10, 20, 30), False, 'map 32, 10|20|30 agents, layout paper|scattered')
    """

    map_size: Any = 30  # L of the L x L maps, or a list of L: one of them per instance
    num_agents: Any = 5  # M agents per instance, or a list of M: one collector and buffer each
    layout: Any = "paper"  # paper: corners, F(0) = 0 | scattered: MovingAI-style | a list of both
    dynamic: float = 0.0  # share of dynamic-formation instances (goals switch), in [0, 1]
    switch_step: int = 30  # step of the goal switch of the dynamic instances
    # instance-set directories to draw from too (maif.envs.InstancePool), e.g. jam starts; each
    # serves the team size of its agents, with instances_share of that team's instances
    instances: Any = ()
    instances_share: float = 0.5  # share of a team's instances drawn from its sets, in (0, 1]

    def __post_init__(self) -> None:
        from maif.envs.generator import LAYOUTS  # here: the config module stays light

        sizes, teams, layouts = self.map_sizes, self._values(self.num_agents), self.layouts
        lists = (("map_size", sizes), ("num_agents", teams), ("layout", layouts))
        for name, values in lists:
            if not values:
                raise ValueError(f"{name} must be one value or a non-empty list, got []")
        for name, values in lists[:2]:
            for size in values:
                if isinstance(size, bool) or not isinstance(size, numbers.Integral) or size < 1:
                    raise ValueError(f"{name} must be ints >= 1 (or a list of them), got {size!r}")
        for layout in layouts:
            if layout not in LAYOUTS:
                raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
        for name, values in lists:
            twice = sorted({v for v in values if values.count(v) > 1})
            if twice:
                raise ValueError(
                    f"{name} lists {', '.join(map(str, twice))} more than once: each value is "
                    f"one equally likely component, got {list(values)}"
                )
        share = self.dynamic
        if isinstance(share, bool) or not isinstance(share, numbers.Real) or not 0 <= share <= 1:
            raise ValueError(
                f"dynamic is the share of dynamic-formation instances, in [0, 1]; got {share!r}"
            )
        step = self.switch_step
        if isinstance(step, bool) or not isinstance(step, numbers.Integral) or step < 1:
            raise ValueError(f"switch_step must be an int >= 1, got {step!r}")
        sets = self.instance_sets
        bad = [d for d in sets if not isinstance(d, (str, os.PathLike)) or not str(d)]
        if bad:
            raise ValueError(f"instances must be instance-set directories, got {bad[0]!r}")
        twice = sorted({str(d) for d in sets if sets.count(d) > 1})
        if twice:
            raise ValueError(f"instances lists {', '.join(twice)} more than once")
        share = self.instances_share
        if isinstance(share, bool) or not isinstance(share, numbers.Real) or not 0 < share <= 1:
            raise ValueError(
                "instances_share is the share of a team's instances drawn from its instance "
                f"sets, in (0, 1]; got {share!r}"
            )

    @staticmethod
    def _values(value) -> tuple:
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            return (value,)
        return tuple(value)  # a list, tuple or OmegaConf ListConfig

    @property
    def map_sizes(self) -> tuple:
        """The level's map sizes (one for a single ``map_size``)."""
        return self._values(self.map_size)

    @property
    def team_sizes(self) -> tuple[int, ...]:
        """The level's team sizes (one for a single ``num_agents``)."""
        return tuple(int(m) for m in self._values(self.num_agents))

    @property
    def layouts(self) -> tuple:
        """The level's layouts (one for a single ``layout``)."""
        return self._values(self.layout)

    @property
    def instance_sets(self) -> tuple:
        """The level's instance-set directories (none by default)."""
        return self._values(self.instances) if self.instances else ()

    @property
    def max_map_size(self) -> int:
        """The largest map size: the env's map (and ``train/map_size``)."""
        return max(self.map_sizes)

    @property
    def plain(self) -> bool:
        """One map size, team size and layout, no dynamic formations: one
        ``InstanceGenerator``."""
        one = len(self.map_sizes) == len(self.team_sizes) == len(self.layouts) == 1
        return one and self.dynamic == 0 and not self.instance_sets

    def components(self) -> list[tuple[int, str, bool, float]]:
        """``(map_size, layout, dynamic, weight)`` of every component with a weight > 0.

        Every ``(map_size, layout)`` pair has weight ``1 / pairs``, split into
        ``(1 - dynamic)`` static and ``dynamic`` dynamic instances.
        """
        pairs = [(size, layout) for size in self.map_sizes for layout in self.layouts]
        share = float(self.dynamic)
        out = []
        for size, layout in pairs:
            for dyn, weight in ((False, 1.0 - share), (True, share)):
                if weight > 0:
                    out.append((size, layout, dyn, weight / len(pairs)))
        return out

    def describe(self) -> str:
        """One line for logs, e.g. ``map 32|48, 16 agents, layout paper, 25% dynamic``."""
        text = (
            f"map {'|'.join(map(str, self.map_sizes))}, "
            f"{'|'.join(map(str, self.team_sizes))} agents, "
            f"layout {'|'.join(self.layouts)}"
        )
        if self.dynamic > 0:
            text += f", {self.dynamic:.0%} dynamic (switch at t={self.switch_step})"
        if self.instance_sets:
            text += f", {self.instances_share:.0%} from {len(self.instance_sets)} instance set(s)"
        return text


@dataclass
class EnvConfig:
    """The training environment (``MAiFEnv`` in sampled mode, per collector worker)."""

    formation_size: int = 9  # f of paper-layout levels (scattered levels have no f)
    density: float = 0.1  # obstacle density (paper levels: outside the corner squares)
    fov: int = 9  # field of view L (odd)
    max_steps: int = 256  # truncation horizon
    num_envs: int = 16  # B: envs batched in one MAiFEnv per collector worker
    preference: float | None = None  # fixed lam for training; None samples lam ~ U[low, 1)
    preference_low: float = 0.0  # lam's lower bound at the start (high: moving pays), in [0, 1)
    preference_widen_frames: int = 0  # frames for the bound to go linearly to 0 (0 = fixed)
    shaping: float = 0.0  # kappa of the path shaping (0 = the env's reward as is)
    # (potential: ShortestPathShaping with the loss's gamma, DESIGN §1; progress: ProgressBonus)
    shaping_kind: str = "potential"  # potential: k (d_t - gamma d_t+1) | progress: k (d_t - d_t+1)


@dataclass
class CurriculumConfig:
    """Grow the map or the team once the recent success rate is high enough (paper §V-B)."""

    levels: list[LevelConfig] = field(  # easiest first; each {map_size, num_agents, ...} below
        default_factory=lambda: [
            LevelConfig(30, 5),
            LevelConfig(32, 5),
            LevelConfig(32, 10),
            LevelConfig(40, 10),
            LevelConfig(48, 16),
        ]
    )
    threshold: float = 0.9  # promote when success over the last `window` episodes exceeds it
    window: int = 100  # K: episodes in the success-rate window
    judge: str = "train"  # train: collected episodes (paper) | eval: the periodic evaluations


@dataclass
class ModelConfig:
    """The preference-conditioned mean-field Q-network (``maif.modules.MFQNetwork``)."""

    obs_channels: list[int] = field(default_factory=lambda: [16, 32])  # FOV conv widths
    obs_features: int = 128  # FOV encoding size
    rel_radius: int = 5  # half-width of the raster of the other agents' relative positions
    rel_channels: list[int] = field(default_factory=lambda: [16, 32])  # raster conv widths
    rel_features: int = 64  # relative-position encoding size
    state_features: int = 128  # state embedding size
    hidden: int = 128  # width of the preference-conditioned head
    # > 0: the network also reads the stall counters ("agents", "still"; maif.envs.StillCounter),
    # saturating at this many steps (RelativePositionEncoder(still_steps=)); 0 = off
    still_steps: int = 0


@dataclass
class LossConfig:
    """``EnvelopeMeanFieldLoss`` and its schedules."""

    gamma: float = 0.95  # discount
    num_preferences: int = 8  # N_omega preferences per transition for the envelope
    double_q: bool = True  # choose with the online net, evaluate with the target
    homotopy_updates: int = 20_000  # updates for zeta to go 0 -> 1
    homotopy_kind: str = "linear"  # linear | exponential | cosine
    homotopy_end: float = 1.0  # final zeta (paper: 1; DST evidence is stabler at 0.5)
    target_update: str = "soft"  # soft (SoftUpdate, every update) | hard (HardUpdate)
    target_tau: float = 0.005  # soft: target <- tau * online + (1 - tau) * target
    target_period: int = 1_000  # hard: copy the online net into the target every this many updates
    n_step: int = 1  # n-step TD targets (NStepReturns before the buffer); 1 = one-step TD
    # per-objective upper bound of an agent's return, clipped in the envelope target; null =
    # unbounded. [null, 0.0]: the formation reward -F^i is never positive, so Q2 <= 0
    value_max: list[float | None] | None = None


@dataclass
class ExplorationConfig:
    """Behaviour policy of the collectors."""

    kind: str = "boltzmann"  # boltzmann | epsilon | greedy
    beta_init: float = 1.0  # Boltzmann inverse temperature at the start
    beta_end: float = 10.0  # ... after annealing
    eps_init: float = 0.3  # epsilon-greedy start
    eps_end: float = 0.02  # epsilon-greedy end
    guide: float = 0.0  # share of epsilon's random actions that follow the shortest path
    yield_prob: float = 0.0  # finished agents next to a stuck agent step aside (YieldExploration)
    # the stall escape in the behaviour policy (EscapeExploration): the agents of a stall (off
    # the goal and still for `escape` steps, and their seated neighbours) draw from
    # softmax(escape_beta * omega^T Q); null = off
    escape: int | None = None
    escape_beta: float = 2.0
    annealing_frames: int = 200_000  # frames over which beta / epsilon anneal


@dataclass
class CollectorConfig:
    """Data collection (torchrl collectors)."""

    frames_per_batch: int = 512  # env-steps (of B*M agent-steps / B) per collected batch
    total_frames: int = 2_000_000  # stop after this many frames
    num_collectors: int = 1  # worker processes (1 = in-process Collector)
    backend: str = "local"  # local | ray (for several machines)
    ray_address: str | None = None  # ray.init(address=...) for backend=ray; None starts one
    init_random_frames: int = 2_048  # frames before the first update


@dataclass
class BufferConfig:
    """Replay buffer (``TensorDictReplayBuffer``)."""

    size: int = 50_000  # transitions kept (one transition = one env step of all M agents)
    storage: str = "tensor"  # tensor (LazyTensorStorage) | memmap (LazyMemmapStorage)
    batch_size: int = 64  # transitions per update (paper: 192)
    prioritized: bool = False  # PrioritizedSampler on the loss's td_error
    checkpoint: bool = False  # save the buffer with each checkpoint
    prefill_from: str | None = None  # a dataset directory to pre-fill the buffer from
    write_dataset: str | None = None  # write every collected batch to this memmap dataset


@dataclass
class DemoConfig:
    """Demonstrations (DQfD): planner transitions in their own, never-evicted buffer.

    See :mod:`maif.trainers.demos` (sampling, agent counts, resume checks) and
    :class:`maif.objectives.DemonstrationMarginLoss` (the margin term).
    """

    dataset: Any = None  # demonstration-set DIR (maif demonstrate) or [DIR, ...]; None = off
    ratio: float = 0.25  # share of every batch drawn from the demonstrations (at the start)
    ratio_end: float | None = None  # the floor the ratio decays to (None = keep demo.ratio)
    decay_updates: int = 0  # online updates over which the ratio goes ratio -> ratio_end
    decay_kind: str = "linear"  # linear | exponential | cosine (maif.objectives.schedules)
    margin: float = 0.8  # DQfD's margin l(a_E, a) off the demonstrated action
    margin_weight: float = 1.0  # lambda_2: weight of loss_demo beside the envelope loss
    pretrain_updates: int = 0  # updates on demonstrations only (TD + margin) before collecting
    # the stall rule of the margin (DemonstrationMarginLoss(stall=)): agents in a stall by the
    # escape's rule with this patience (off the goal and still for K steps, or seated next to
    # such an agent) count only where the demonstration moves, weighted by stall_weight; their
    # waits count 0. Needs model.still_steps (the counts in the rows). null = off
    stall_patience: int | None = None
    stall_weight: float = 1.0
    # the margin of the agents on their goals (DemonstrationMarginLoss(goal_margin=)); the
    # teachers' seated agents always wait, so demo.margin makes every seated wait beat the
    # moves by that much. null = demo.margin for every agent
    goal_margin: float | None = None


@dataclass
class OptimConfig:
    """Optimizer and update rate."""

    lr: float = 3e-4  # Adam learning rate
    weight_decay: float = 0.0  # Adam weight decay
    grad_clip: float = 10.0  # max grad norm (0 = off)
    updates_per_batch: int = 8  # gradient steps per collected batch


@dataclass
class EvalConfig:
    """Periodic greedy evaluation."""

    every: int = 20  # evaluate every N iterations (0 = never)
    num_episodes: int = 16  # instances per evaluation (sampled at the current level; 0 = none)
    preference: float = 0.5  # lam of the evaluation preference
    beta: float | None = None  # None: greedy; else the solver's Boltzmann policy at this beta
    gif_every: int = 0  # write an evaluation GIF every N evaluations (0 = never)
    # held-out instance sets (maif generate folders), all of them at every evaluation, logged
    # as eval/heldout/{success_rate,makespan,F_avg,MIX(0.5)} pooled and eval/heldout/NAME/...
    instances: list[str] = field(default_factory=list)  # held-out sets, e.g. [sets/v32_m30]
    best: str | None = None  # keep checkpoints/best.pt by an eval metric: heldout/success_rate
    patience: int = 0  # stop after N evaluations without a new best (0 = never; needs best)


@dataclass
class LoggerConfig:
    """Logging through ``torchrl.record.loggers``."""

    backend: str = "csv"  # csv | wandb | none
    project: str = "maif"  # W&B project
    wandb_mode: str = "offline"  # offline unless the user configured an account
    log_every: int = 1  # log train metrics every N iterations


@dataclass
class TrainConfig:
    """Everything ``maif train`` needs; ``experiment=NAME`` presets override the defaults."""

    experiment: str = "default"  # preset name (informational)
    out_dir: str = "runs/default"  # checkpoints, logs and datasets go here
    resume: str | None = None  # a checkpoint file or run directory to resume from
    # (counters, optimizer, schedules and curriculum start anew; ignored by resume=)
    init_from: str | None = None  # fine-tune: a checkpoint whose online + target nets start the run
    # so that a fine-tune continues the optimisation instead of starting Adam afresh
    init_optimizer: bool = False  # init_from also takes Adam's moments (lr, decay: this run's)
    # init_from may be of a narrower model.*: its networks are grown into this run's widths with
    # the same Q-values (maif.modules.widen_mfq_network); Adam starts afresh
    init_widen: bool = False
    seed: int = 0  # seeds torch, the instance generators and the preferences
    # learner device: the network, the loss and its updates (the envs and the collectors'
    # policy stay on the CPU; torchrl's policy_device copies a CUDA learner's weights there)
    device: str = "cpu"
    # autocast dtype of the network's encoder and head, for the learner and the collectors'
    # policy: fp32 | bf16 | auto (bf16 where the device has bf16 units, else fp32; weights,
    # loss and TD targets stay float32). Measured (benchmarks/README.md, "Learner speed"): bf16
    # makes the learner 1.2-1.76x faster on a Xeon with AMX-BF16, keeps 99.8 % of the shipped
    # model's greedy actions and passes the deep-sea-treasure envelope test; on a CPU without
    # bf16 units it is 2.6-3.1x slower. fp32 stays the default so that a run is the same
    # computation on every machine; opt in with bf16 or auto.
    precision: str = "fp32"
    checkpoint_every: int = 10  # iterations between checkpoints (0 = only at the end)
    max_iterations: int | None = None  # stop after N iterations (None = total_frames)
    progress: bool = True  # show a progress bar
    env: EnvConfig = field(default_factory=EnvConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    demo: DemoConfig = field(default_factory=DemoConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)


def register_configs() -> None:
    """Register :class:`TrainConfig` as ``train_schema`` in hydra's ``ConfigStore``."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="train_schema", node=TrainConfig)


def _field_comments(cls) -> dict[str, str]:
    """``field -> its trailing comment`` read from the dataclass source (one per field)."""
    import inspect
    import re

    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):  # pragma: no cover - source not shipped
        return {}
    pattern = re.compile(r"^\s+(\w+):[^#\n]*(?:#\s*(.*))?$")
    return {m[1]: (m[2] or "").strip() for m in map(pattern.match, source.splitlines()) if m}


def schema_keys(cfg=None, prefix: str = "") -> list[tuple[str, object, str]]:
    """Every leaf key of the train config as ``(dotted key, default, comment)``, in order.

    A nested dataclass (a section such as ``optim``) is walked, a list of dataclasses
    (``curriculum.levels``) is one key. New sections and fields are picked up automatically.

    Example:
        >>> [k for k, _, _ in schema_keys() if k.startswith("optim.")][:2]
        ['optim.lr', 'optim.weight_decay']
    """
    import dataclasses

    cfg = TrainConfig() if cfg is None else cfg
    comments = _field_comments(type(cfg))
    out: list[tuple[str, object, str]] = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out += schema_keys(value, f"{prefix}{f.name}.")
        else:
            out.append((prefix + f.name, value, comments.get(f.name, "")))
    return out


def level_keys() -> list[tuple[str, object, str]]:
    """The fields of one ``curriculum.levels`` entry as ``(name, default, comment)``.

    Example:
        >>> [name for name, _, _ in level_keys()][:3]
        ['map_size', 'num_agents', 'layout']
    """
    import dataclasses

    comments = _field_comments(LevelConfig)
    return [(f.name, f.default, comments.get(f.name, "")) for f in dataclasses.fields(LevelConfig)]


def _valid_keys() -> tuple[set[str], set[str]]:
    leaves = {k for k, _, _ in schema_keys()}
    sections = {k.rsplit(".", i)[0] for k in leaves for i in range(1, k.count(".") + 1)}
    return leaves, sections


def check_keys(keys, what: str = "config key") -> None:
    """Raise ``ValueError`` for a key the train config does not have, naming the nearest one.

    Keys may carry hydra's ``+`` / ``++`` / ``~`` prefixes (they do not make a key valid);
    ``key.0.field`` below a list key and ``hydra.*`` keys are accepted.

    Example:
        >>> check_keys(["optim.lr", "curriculum.levels"])
        >>> check_keys(["+optim.lrr"])
        Traceback (most recent call last):
        ...
        ValueError: unknown config key 'optim.lrr' (did you mean optim.lr?); ...
    """
    import difflib

    leaves, sections = _valid_keys()
    for raw in keys:
        key = raw.lstrip("+~")
        parts = key.split(".")
        if key in leaves or key in sections or parts[0] == "hydra" or key == "logger":
            continue
        if any(".".join(parts[:i]) in leaves for i in range(1, len(parts))):
            continue  # an element of a list key, e.g. curriculum.levels.0.map_size
        # the same field name in another section (lr -> optim.lr), else the closest spelling
        near = [k for k in sorted(leaves) if k.endswith("." + parts[-1])]
        near = near or difflib.get_close_matches(key, sorted(leaves | sections), n=1, cutoff=0.6)
        hint = f" (did you mean {near[0]}?)" if near else ""
        section = parts[0] if parts[0] in sections else None
        if section:
            known = f"keys of {section}: " + ", ".join(
                k for k in sorted(leaves) if k.startswith(section + ".")
            )
        else:
            known = "sections: " + ", ".join(sorted(s for s in sections if "." not in s))
        raise ValueError(f"unknown {what} {key!r}{hint}; {known} (maif train --help lists all)")


def unknown_keys(node, prefix: str = "") -> list[str]:
    """Dotted keys of a composed config (a nested ``dict``) that the schema lacks.

    Example:
        >>> unknown_keys({"optim": {"lr": 0.1, "foo": 1}, "seed": 0})
        ['optim.foo']
    """
    leaves, sections = _valid_keys()
    out = []
    for key, value in node.items():
        name = f"{prefix}{key}"
        if name in leaves:
            continue
        if name in sections and isinstance(value, dict):
            out += unknown_keys(value, name + ".")
        else:
            out.append(name)
    return out
