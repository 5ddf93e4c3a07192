"""Builders: one function per trainer piece, from its config dataclass.

Each returns a plain torchrl / maif object, so a caller can build any piece by hand and pass
it to :class:`~maif.trainers.MFCEQTrainer` instead.

Example:
    >>> from maif.trainers.config import TrainConfig
    >>> from maif.trainers.builders import make_loss, make_value_network
    >>> cfg = TrainConfig()
    >>> loss = make_loss(make_value_network(cfg.model, cfg.env.fov), cfg.loss)
    >>> round(loss.gamma, 4)
    0.95
"""

from __future__ import annotations

import functools
import logging
import os
from collections.abc import Sequence
from pathlib import Path

import torch
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import (
    LazyMemmapStorage,
    LazyTensorStorage,
    PrioritizedSampler,
    TensorDictReplayBuffer,
)
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.objectives import HardUpdate, SoftUpdate

from maif.envs import (
    InstanceGenerator,
    InstanceMixture,
    InstancePool,
    MAiFEnv,
    PreferenceTransform,
    ProgressBonus,
    ShortestPathShaping,
    StillCounter,
)
from maif.envs.mixture import component_seed
from maif.modules import (
    MFQNetwork,
    MFQStateEncoder,
    ObservationEncoder,
    PreferenceConditionedHead,
    RelativePositionEncoder,
    make_mfq_policy,
    make_mfq_value_network,
    resolve_precision,
    set_precision,
)
from maif.objectives import EnvelopeMeanFieldLoss, HomotopySchedule, NStepReturns
from maif.solvers.escape import make_escape
from maif.trainers.config import (
    BufferConfig,
    CollectorConfig,
    EnvConfig,
    ExplorationConfig,
    LevelConfig,
    LossConfig,
    ModelConfig,
    OptimConfig,
)

__all__ = [
    "make_collector",
    "make_env",
    "make_generator",
    "check_instance_sets",
    "make_homotopy",
    "make_loss",
    "make_n_step",
    "make_optimizer",
    "make_policy",
    "make_preference",
    "make_replay_buffer",
    "make_shaping",
    "make_target_updater",
    "make_value_network",
    "prefer_workqueue_threads",
]

logger = logging.getLogger(__name__)


def prefer_workqueue_threads() -> str | None:
    """Use numba's ``workqueue`` threading layer unless the user chose one.

    Measured (benchmarks/README.md, "Learner speed"): with the default ``omp`` layer, numba's
    idle worker threads spin between the env's ``prange`` kernels and steal the cores from
    torch in the same process. On the shared 2-core container (other jobs running) one envelope
    update at batch 64 x 5 took 3.2 s after an env rollout vs 0.15 s with ``workqueue`` (or
    ``OMP_WAIT_POLICY=passive``), and the in-process collector ran at ~50 vs ~800-1,800 frames/s.
    Must run before the first parallel kernel of the process (numba fixes the layer then);
    ``NUMBA_THREADING_LAYER`` in the environment wins.

    Returns:
        the layer asked for, or ``None`` when numba is missing or the user set one.
    """
    if "NUMBA_THREADING_LAYER" in os.environ:
        return None
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is optional
        return None
    numba.config.THREADING_LAYER = "workqueue"
    return "workqueue"


def make_generator(
    env: EnvConfig,
    map_size: int | Sequence[int],
    num_agents: int,
    seed: int,
    layout: str | Sequence[str] = "paper",
    dynamic: float = 0.0,
    switch_step: int = 30,
    instances: Sequence[str] = (),
    instances_share: float = 0.5,
) -> InstanceGenerator | InstanceMixture:
    """The instance generator of a curriculum level (the fields of
    :class:`~maif.trainers.config.LevelConfig`).

    ``env.formation_size`` is the ``f`` of the paper layout; a scattered level has none, so it
    is not passed there. A level of one component (one map size, one layout, ``dynamic`` 0 or
    1) is that :class:`~maif.envs.InstanceGenerator`, seeded with ``seed``: a plain level
    samples exactly the instances it sampled before mixtures existed. Otherwise it is an
    :class:`~maif.envs.InstanceMixture` of one generator per component
    (:meth:`LevelConfig.components <maif.trainers.config.LevelConfig.components>`: every
    ``(map_size, layout)`` pair equally often, split ``1 - dynamic : dynamic`` into static and
    dynamic formations) with those weights, seeded with ``seed``.

    ``instances`` (the level's stored sets, :class:`~maif.trainers.config.LevelConfig`) are
    loaded as :class:`~maif.envs.InstancePool` s; the ones of ``num_agents`` agents take
    ``instances_share`` of the weight (split equally) in a mixture with the generated part, whose
    components keep their proportions. A set of another team size serves another collector
    (:func:`check_instance_sets` checks that one of the level's team sizes takes each set).

    Raises:
        ValueError: a bad level (:class:`~maif.trainers.config.LevelConfig` names the field), or
            an instance set of this team size that is dynamic or has maps larger than the
            level's largest ``map_size`` (naming the set).

    Example:
        >>> from maif.trainers.config import EnvConfig
        >>> gen = make_generator(EnvConfig(), 32, 10, seed=0, layout="scattered")
        >>> gen.layout, gen.formation_size
        ('scattered', None)
        >>> mix = make_generator(EnvConfig(), [32, 48], 10, seed=0, dynamic=0.25)
        >>> mix.max_map_size, mix.dynamic, mix.weights.tolist()
        (48, True, [0.375, 0.125, 0.375, 0.125])
    """
    level = LevelConfig(
        map_size, num_agents, layout, dynamic, switch_step, instances, instances_share
    )
    if len(level.team_sizes) != 1:
        raise ValueError(
            f"a generator samples one team size, got num_agents={list(level.team_sizes)}: build "
            "one per team size (LevelConfig.team_sizes), as the trainer's collectors do"
        )
    parts = level.components()

    def one(size: int, lay: str, dyn: bool, gen_seed: int) -> InstanceGenerator:
        return InstanceGenerator(
            map_size=size,
            formation_size=env.formation_size if lay == "paper" else None,
            num_agents=level.team_sizes[0],
            density=env.density,
            dynamic=dyn,
            switch_step=switch_step,
            seed=gen_seed,
            layout=lay,
        )

    pools = _level_pools(level)
    if len(parts) == 1 and not pools:
        size, lay, dyn, _ = parts[0]
        return one(size, lay, dyn, seed)
    gens = [
        one(size, lay, dyn, component_seed(seed, k)) for k, (size, lay, dyn, _) in enumerate(parts)
    ]
    weights = [w for *_, w in parts]
    if pools:
        share = float(level.instances_share)
        weights = [w * (1.0 - share) for w in weights] + [share / len(pools)] * len(pools)
        gens += pools
    return InstanceMixture(gens, weights=weights, seed=seed)


def check_instance_sets(level: LevelConfig) -> None:
    """Raise ``ValueError`` for a level's instance set that no team size of the level takes,
    or that :func:`make_generator` refuses (naming the set).

    Example:
        >>> check_instance_sets(LevelConfig(32, [10, 20]))  # no sets: nothing to check
    """
    for path in level.instance_sets:
        pool = InstancePool(path)
        if pool.num_agents not in level.team_sizes:
            raise ValueError(
                f"curriculum instance set {path} holds instances of {pool.num_agents} agents, "
                f"but the level's team sizes are {list(level.team_sizes)}"
            )
        _check_pool(path, pool, level)


def _level_pools(level: LevelConfig) -> list[InstancePool]:
    """The level's instance sets of its (one) team size as pools; each set checked."""
    pools = []
    for path in level.instance_sets:
        pool = InstancePool(path)
        if pool.num_agents in level.team_sizes:
            _check_pool(path, pool, level)
            pools.append(pool)
    return pools


def _check_pool(path, pool: InstancePool, level: LevelConfig) -> None:
    if pool.dynamic:
        raise ValueError(
            f"curriculum instance set {path} is dynamic (goals_switch): a level draws its "
            "dynamic formations from the generator (dynamic=); give static sets"
        )
    if pool.map_size > level.max_map_size:
        raise ValueError(
            f"curriculum instance set {path} has {pool.map_size}x{pool.map_size} maps, larger "
            f"than the level's largest map_size {level.max_map_size}: the env's map is the "
            "level's largest, so add that size to map_size"
        )


def make_env(
    env: EnvConfig,
    map_size: int | Sequence[int],
    num_agents: int,
    seed: int,
    preference: float | None = None,
    device: str = "cpu",
    gamma: float | None = None,
    layout: str | Sequence[str] = "paper",
    start_frames: int = 0,
    frame_scale: int = 1,
    dynamic: float = 0.0,
    switch_step: int = 30,
    still: bool = False,
    instances: Sequence[str] = (),
    instances_share: float = 0.5,
) -> EnvBase:
    """A sampled-mode ``MAiFEnv`` with a ``PreferenceTransform`` (module level: picklable).

    Args:
        env: the environment config.
        map_size, num_agents: the curriculum level (``map_size`` may be a list of sizes).
        seed: seeds the instance generator and the preference sampler.
        preference: a fixed ``lam`` (default: ``env.preference``; ``None`` samples it).
        device: env device.
        gamma: the learner's discount, required by ``env.shaping > 0`` with
            ``env.shaping_kind="potential"`` (potential-based shaping must use it).
        start_frames, frame_scale: the preference curriculum's position and frames per frame
            this env steps (:func:`make_preference`).
        layout, dynamic, switch_step: the rest of the level (:func:`make_generator`): its
            instance layout (or layouts), share of dynamic formations and their switch step.
            The env's map is the level's largest; every batch mixes the level's components.
        still: add a :class:`~maif.envs.StillCounter` (its counts are read by the stall
            escape's behaviour policy, ``exploration.escape``, and by a network with
            ``model.still_steps > 0``).
        instances, instances_share: the level's stored instance sets and their share
            (:func:`make_generator`).
    """
    prefer_workqueue_threads()
    gen = make_generator(
        env,
        map_size,
        num_agents,
        seed,
        layout,
        dynamic=dynamic,
        switch_step=switch_step,
        instances=instances,
        instances_share=instances_share,
    )
    base = MAiFEnv(
        generator=gen,
        batch_size=[env.num_envs],
        fov=env.fov,
        max_steps=env.max_steps,
        device=device,
    )
    pref = make_preference(env, seed + 1, preference, start_frames, frame_scale)
    out = TransformedEnv(base, pref)
    if env.shaping > 0:
        out.append_transform(make_shaping(env, gamma))
    if still:
        out.append_transform(StillCounter())
    return out


def make_preference(
    env: EnvConfig,
    seed: int,
    preference: float | None = None,
    start_frames: int = 0,
    frame_scale: int = 1,
) -> PreferenceTransform:
    """The training env's ``PreferenceTransform``, with the preference curriculum of ``env``.

    A sampled ``lam`` is drawn in ``[low, 1)``, ``low`` going linearly from
    ``env.preference_low`` to 0 over ``env.preference_widen_frames`` trainer frames (the frames
    of ``collector.total_frames``). ``start_frames`` is the trainer's frame count when the env is
    built and ``frame_scale`` the number of collector workers (each steps an equal share of the
    frames), so every worker's schedule follows the trainer's frames exactly, across collector
    rebuilds and resumes, without state of its own.

    Args:
        env: the environment config.
        seed: seeds the preference sampler.
        preference: a fixed ``lam`` (default: ``env.preference``; ``None`` samples it).
        start_frames: the trainer's frames so far.
        frame_scale: collector workers sharing the schedule.

    Raises:
        ValueError: bad ``env.preference*`` values (a bound outside ``[0, 1)``, negative frames,
            a curriculum beside a fixed ``env.preference``), naming the keys.

    Example:
        >>> from maif.trainers.config import EnvConfig
        >>> cfg = EnvConfig(preference_low=0.8, preference_widen_frames=1000)
        >>> round(make_preference(cfg, seed=0, start_frames=250, frame_scale=2).low, 4)
        0.6
    """
    lam = env.preference if preference is None else preference
    try:
        return PreferenceTransform(
            lam=lam,
            seed=seed,
            low_start=env.preference_low,
            widen_frames=env.preference_widen_frames,
            start_frames=start_frames,
            frame_scale=frame_scale,
        )
    except ValueError as err:
        raise ValueError(
            f"bad preference config (env.preference={lam}, env.preference_low="
            f"{env.preference_low}, env.preference_widen_frames={env.preference_widen_frames}): "
            f"{err}"
        ) from None


def make_shaping(env: EnvConfig, gamma: float | None):
    """The path shaping of ``env.shaping_kind`` with ``kappa = env.shaping``."""
    if env.shaping_kind == "potential":
        if gamma is None:
            raise ValueError(
                "env.shaping_kind=potential needs the learner's gamma (make_env(..., gamma=))"
            )
        return ShortestPathShaping(env.shaping, gamma=gamma)
    if env.shaping_kind == "progress":
        return ProgressBonus(env.shaping)
    raise ValueError(
        f"env.shaping_kind must be 'potential' or 'progress', got {env.shaping_kind!r}"
    )


def make_value_network(
    model: ModelConfig, fov: int = 9, precision: str = "fp32", device: str = "cpu"
):
    """``MFQNetwork`` wrapped by :func:`maif.modules.make_mfq_value_network`.

    ``precision`` (``"fp32"`` | ``"bf16"`` | ``"auto"``, resolved for ``device`` by
    :func:`maif.modules.resolve_precision`) is the autocast dtype of its encoder and head
    (:func:`maif.modules.set_precision`); the parameters are float32 either way, on ``device``.
    """
    obs = ObservationEncoder(
        fov=fov, channels=tuple(model.obs_channels), out_features=model.obs_features
    )
    rel = RelativePositionEncoder(
        model.rel_radius,
        channels=tuple(model.rel_channels),
        out_features=model.rel_features,
        still_steps=model.still_steps,
    )
    encoder = MFQStateEncoder(obs, rel, out_features=model.state_features)
    head = PreferenceConditionedHead(model.state_features, hidden=model.hidden)
    net = make_mfq_value_network(MFQNetwork(encoder, head)).to(device)
    return set_precision(net, resolve_precision(precision, device))


def make_policy(value_network, exploration: ExplorationConfig):
    """The behaviour policy (value net -> scalarisation -> greedy -> exploration)."""
    return make_mfq_policy(
        value_network,
        exploration=exploration.kind,
        beta_init=exploration.beta_init,
        beta_end=exploration.beta_end,
        eps_init=exploration.eps_init,
        eps_end=exploration.eps_end,
        guide=exploration.guide,
        yield_prob=exploration.yield_prob,
        escape=make_escape(exploration.escape, exploration.escape_beta, "exploration.escape"),
        annealing_num_steps=exploration.annealing_frames,
    )


def make_loss(value_network, loss: LossConfig) -> EnvelopeMeanFieldLoss:
    """``EnvelopeMeanFieldLoss`` with its TD(0) value estimator carrying ``gamma``."""
    out = EnvelopeMeanFieldLoss(
        value_network,
        num_preferences=loss.num_preferences,
        double_q=loss.double_q,
        value_max=loss.value_max,
    )
    out.make_value_estimator(gamma=loss.gamma)
    return out


def make_n_step(loss_module: EnvelopeMeanFieldLoss, loss: LossConfig) -> NStepReturns | None:
    """The n-step fold of collected batches for ``loss.n_step`` (``None`` for 1: one-step TD).

    It sums the loss's reward key with the loss's ``gamma``, stops at ``("next", done)`` and
    writes the loss's ``steps_to_next_obs`` key.

    Raises:
        ValueError: ``loss.n_step`` is not an integer >= 1.
    """
    n = loss.n_step
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"loss.n_step must be an integer >= 1 (1 = one-step TD), got {n!r}")
    if n == 1:
        return None
    keys = loss_module.tensor_keys
    return NStepReturns(
        loss_module.gamma,
        n,
        reward_keys=[keys.reward],
        done_key=keys.done,
        steps_key=keys.steps_to_next_obs,
    )


def make_homotopy(loss_module: EnvelopeMeanFieldLoss, loss: LossConfig) -> HomotopySchedule:
    """The ``zeta: 0 -> 1`` schedule, stepped once per update."""
    return HomotopySchedule(
        loss_module, loss.homotopy_updates, end=loss.homotopy_end, kind=loss.homotopy_kind
    )


def make_target_updater(
    loss_module: EnvelopeMeanFieldLoss, loss: LossConfig
) -> SoftUpdate | HardUpdate:
    """The target network's updater, stepped once per update.

    ``loss.target_update="soft"``: Polyak averaging with ``loss.target_tau`` (paper Algorithm 1).
    ``"hard"``: the target parameters are copied from the online ones after every
    ``loss.target_period`` updates (DQN's periodic copy); its ``counter`` is the phase, which
    :meth:`MFCEQTrainer.load_state_dict` sets from the run's update count on ``resume=``.
    """
    if loss.target_update == "soft":
        if not 0.0 < loss.target_tau <= 1.0:
            raise ValueError(f"loss.target_tau must lie in (0, 1], got {loss.target_tau}")
        return SoftUpdate(loss_module, tau=loss.target_tau)
    if loss.target_update == "hard":
        period = loss.target_period
        if isinstance(period, bool) or not isinstance(period, int) or period < 1:
            raise ValueError(f"loss.target_period must be an int >= 1, got {period!r}")
        # torchrl's HardUpdate copies on the step its counter reaches the interval and then
        # restarts from 0: an interval of period - 1 copies every period steps
        return HardUpdate(loss_module, value_network_update_interval=period - 1)
    raise ValueError(f"loss.target_update must be 'soft' or 'hard', got {loss.target_update!r}")


def make_optimizer(loss_module: EnvelopeMeanFieldLoss, optim: OptimConfig):
    """Adam over the online parameters only.

    The fused implementation (one kernel over all parameters; float32 on CPU or CUDA) replaces
    the per-parameter loop, whose ~10 ops x 16 tensors were ~7 % of a bf16 learner step at
    batch 64 x 5 in the profile (benchmarks/README.md, "Learner speed").
    """
    params = list(loss_module.value_network_params.values(True, True))
    fused = all(p.dtype == torch.float32 and p.device.type in ("cpu", "cuda") for p in params)
    return torch.optim.Adam(
        params, lr=optim.lr, weight_decay=optim.weight_decay, fused=fused or None
    )


def make_replay_buffer(buffer: BufferConfig, scratch_dir: str | Path | None = None):
    """``TensorDictReplayBuffer`` on a lazy tensor or memmap storage."""
    if buffer.storage == "tensor":
        storage = LazyTensorStorage(buffer.size)
    elif buffer.storage == "memmap":
        storage = LazyMemmapStorage(buffer.size, scratch_dir=scratch_dir)
    else:
        raise ValueError(f"buffer.storage must be 'tensor' or 'memmap', got {buffer.storage!r}")
    sampler = PrioritizedSampler(buffer.size, alpha=0.6, beta=0.4) if buffer.prioritized else None
    return TensorDictReplayBuffer(
        storage=storage,
        sampler=sampler,
        batch_size=buffer.batch_size,
        priority_key="td_error",
    )


def make_collector(
    env: EnvConfig,
    collector: CollectorConfig,
    policy,
    map_size: int,
    num_agents: int,
    seed: int,
    total_frames: int,
    gamma: float | None = None,
    layout: str | Sequence[str] = "paper",
    start_frames: int = 0,
    dynamic: float = 0.0,
    switch_step: int = 30,
    still: bool = False,
    instances: Sequence[str] = (),
    instances_share: float = 0.5,
):
    """A torchrl collector over ``num_collectors`` workers (``backend`` local or ray).

    ``gamma`` (the learner's discount) goes to :func:`make_env` for potential-based shaping;
    the level (``map_size``, ``num_agents``, ``layout``, ``dynamic``, ``switch_step``,
    ``instances``, ``instances_share``: the fields of :class:`~maif.trainers.config.LevelConfig`)
    to :func:`make_generator`.
    ``start_frames`` (the trainer's frames so far) places every worker's preference curriculum
    (:func:`make_preference`). ``still`` adds the stall counters the stall escape's behaviour
    policy reads (:func:`make_env`).

    The envs, the policy's forward and the collected batches stay on the CPU (the numba env
    backend; 64 envs' observations per call). A policy whose parameters live elsewhere (a learner
    on ``TrainConfig.device="cuda"``) is copied to the CPU by torchrl's ``policy_device``, and
    ``update_policy_weights_`` copies the learner's weights into that copy.
    """
    n = collector.num_collectors
    # a bad env.preference* or level fails here, not inside a worker process
    make_preference(env, seed, start_frames=start_frames, frame_scale=n)
    _level_pools(
        LevelConfig(map_size, num_agents, layout, dynamic, switch_step, instances, instances_share)
    )
    fns = [
        functools.partial(
            make_env,
            env,
            map_size,
            num_agents,
            seed + 1000 * i,
            gamma=gamma,
            start_frames=start_frames,
            frame_scale=n,
            layout=layout,
            dynamic=dynamic,
            switch_step=switch_step,
            still=still,
            instances=instances,
            instances_share=instances_share,
        )
        for i in range(n)
    ]
    # frames_per_batch counts env-steps of the batched env: round to whole batched steps
    fpb = max(env.num_envs, collector.frames_per_batch // env.num_envs * env.num_envs)
    common = dict(
        frames_per_batch=fpb,
        total_frames=total_frames,
        env_device="cpu",
        policy_device="cpu",
        storing_device="cpu",
    )
    # the policy needs no env transform beyond the ones make_env adds
    local = dict(auto_register_policy_transforms=False)
    if collector.backend == "ray":
        from torchrl.collectors.distributed import RayCollector

        ray_init = {"address": collector.ray_address} if collector.ray_address else {}
        return RayCollector(
            fns,
            policy,
            sync=True,
            ray_init_config=ray_init,
            remote_configs={"num_cpus": 1},
            collector_kwargs=local,
            **common,
        )
    if collector.backend != "local":
        raise ValueError(f"collector.backend must be 'local' or 'ray', got {collector.backend!r}")
    if n == 1:
        return Collector(fns[0](), policy, **common, **local)
    return MultiSyncCollector(fns, policy, cat_results="stack", **common, **local)
