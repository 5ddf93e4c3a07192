"""Which network preference to run for the trade-off a user asks for: ``MIX(mu)`` -> ``lam``.

The network's preference ``omega = (lam, 1 - lam)`` weighs the reward vector ``(c, -F^i)``, not
the metrics: with the paper's reward the team return is about
``-M (c lam T + (1 - lam) F_avg)`` plus the goal bonus (``c = 0.075``, the cost of a move), so
``omega(lam)`` optimises ``MIX(mu)`` with ``mu = c lam / (c lam + 1 - lam)``: ``omega(0.5)`` aims
at ``MIX(0.07)``, and ``MIX(0.5)`` corresponds to ``lam = 0.93``. Two rules turn a requested
``mix_lambda = mu`` into the network's ``lam``:

- **calibrated** (used when the checkpoint carries a table, :func:`calibrate_preferences`): the
  policy is run on a validation set at a grid of preferences; for ``mu`` the rule keeps the
  preferences whose success rate is within ``success_tolerance`` (default 0.05) of the best one,
  and among them picks the lowest measured ``MIX(mu) = mu * makespan + (1 - mu) * F_avg``
  (means over the successful instances; ties go to the first preference of the grid);
- **analytic** (no table): ``lam = mu / (mu + c (1 - mu))``, the inverse of the map above.

``maif evaluate solver=mfceq solver.mix_lambda=0.5`` uses them; ``solver.preference`` stays the
raw network input. ``maif calibrate checkpoint=IN instances=DIR out=OUT.pt`` measures a table and
writes a copy of the checkpoint that carries it (the input is never modified).

**Per start layout.** The best preference depends on the instances: where the agents start in
the goal formation (the paper's protocol, ``F(0) = 0``) the formation term is a few cells per
agent, where they start scattered (MovingAI-style scenarios) it is ~20, so one table measured on
one kind misplaces the other. :func:`start_layouts` tells the two apart from the instance alone
(``"paper"``: every goal is its start shifted by one common offset; else ``"scattered"``).
``maif calibrate ... layout=scattered`` stores a table for that layout only (every validation
instance must be of it) beside the checkpoint's others, and the solver then runs each instance at
the preference of its layout's table, falling back to the general table, then to the analytic map.

**Per setting.** The team size and the map matter as well: on 64x64 maps with 30 agents the
shipped model solves 0.72 of a validation set at ``lam = 0.7`` but 0.62 at the ``0.65`` its
32x32 / 10 table picks (benchmarks/README.md, seventeenth session). ``maif calibrate ...
setting=true`` stores the table under the validation set's setting (:func:`instance_settings`:
map size, team size and start layout, e.g. ``"64x64/30/paper"``; dynamic instances, with a
formation switch, are settings of their own, ``"32x32/20/paper/dynamic"``), and the solver runs each
instance of that exact setting at its table's choice before it looks at the layout's and the
general tables.

Example:
    >>> from maif.trainers.calibration import PreferenceCalibration, analytic_network_preference
    >>> round(analytic_network_preference(0.5), 3)
    0.93
    >>> cal = PreferenceCalibration(
    ...     preferences=(0.5, 0.9, 0.97), success_rate=(0.87, 1.0, 1.0),
    ...     makespan=(60.0, 55.0, 50.0), f_avg=(30.0, 17.8, 66.4), num_instances=30)
    >>> cal.network_preference(0.5)  # 0.5 solves too few; MIX(0.5): 36.4 vs 58.2
    0.9
    >>> cal.network_preference(0.99)  # makespan dominates
    0.97
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from tensordict import TensorDictBase

__all__ = [
    "CALIBRATION_LAYOUTS",
    "DEFAULT_CALIBRATION_PREFERENCES",
    "MOVE_COST",
    "PreferenceCalibration",
    "analytic_network_preference",
    "calibrate_preferences",
    "calibrate_main",
    "calibration_of",
    "instance_settings",
    "setting_layout",
    "start_layouts",
    "HELP",
]

log = logging.getLogger(__name__)

#: ``|c|`` of a collision-free move in DESIGN §1's reward (the makespan term's weight).
MOVE_COST = 0.075

#: The grid of network preferences a calibration evaluates (0, 0.05, ..., 1).
DEFAULT_CALIBRATION_PREFERENCES = tuple(round(k / 20, 2) for k in range(21))

#: The start layouts a checkpoint may carry a table of its own for (:func:`start_layouts`).
CALIBRATION_LAYOUTS = ("paper", "scattered")

#: The checkpoint key of the per-layout tables (``{layout: table}``; ``"calibration"`` holds the
#: general one).
LAYOUT_TABLES_KEY = "calibration_by_layout"

#: The checkpoint key of the per-setting tables (``{"HxW/M/layout": table}``).
SETTING_TABLES_KEY = "calibration_by_setting"


def start_layouts(instances: TensorDictBase) -> list[str]:
    """Each instance's start layout: ``"paper"`` where the agents start in the goal formation
    (every goal is its start shifted by one common offset, so ``F(0) = 0``: DESIGN §1's
    protocol), else ``"scattered"``.

    Example:
        >>> from maif.envs import InstanceGenerator
        >>> start_layouts(InstanceGenerator(12, 3, 3, seed=0).sample(2))
        ['paper', 'paper']
        >>> start_layouts(InstanceGenerator(12, num_agents=3, seed=0, layout="scattered").sample(1))
        ['scattered']
    """
    offsets = instances["goals"] - instances["starts"]  # [N, M, 2]
    same = (offsets == offsets[:, :1]).all(-1).all(-1)
    return ["paper" if s else "scattered" for s in same.tolist()]


def instance_settings(instances: TensorDictBase) -> list[str]:
    """Each instance's setting, the key of a per-setting calibration table:
    ``"HxW/M/layout"`` (map height and width, team size, :func:`start_layouts`), with
    ``"/dynamic"`` appended for instances with a formation switch (``goals_switch``, DESIGN §2):
    their best preference is not the static setting's.

    Example:
        >>> from maif.envs import InstanceGenerator
        >>> instance_settings(InstanceGenerator(12, 3, 3, seed=0).sample(2))
        ['12x12/3/paper', '12x12/3/paper']
        >>> instance_settings(InstanceGenerator(12, 3, 3, seed=0, dynamic=True).sample(1))
        ['12x12/3/paper/dynamic']
    """
    H, W = instances["grid"].shape[-2:]
    M = instances["starts"].shape[-2]
    dynamic = "/dynamic" if "goals_switch" in instances.keys() else ""
    return [f"{H}x{W}/{M}/{layout}{dynamic}" for layout in start_layouts(instances)]


def setting_layout(setting: str) -> str:
    """The start layout of a setting key (:func:`instance_settings`).

    Example:
        >>> setting_layout("64x64/30/paper"), setting_layout("32x32/20/scattered/dynamic")
        ('paper', 'scattered')
    """
    return setting.split("/")[2]


def _check_mix_lambda(mix_lambda: float) -> float:
    mu = float(mix_lambda)
    if not 0.0 <= mu <= 1.0:
        raise ValueError(f"mix_lambda must lie in [0, 1], got {mix_lambda}")
    return mu


def analytic_network_preference(mix_lambda: float, move_cost: float = MOVE_COST) -> float:
    """The network ``lam`` whose return optimises ``MIX(mix_lambda)``: ``mu / (mu + c (1 - mu))``.

    Example:
        >>> analytic_network_preference(0.0), analytic_network_preference(1.0)
        (0.0, 1.0)
    """
    mu = _check_mix_lambda(mix_lambda)
    if not move_cost > 0:
        raise ValueError(f"move_cost must be > 0, got {move_cost}")
    return mu / (mu + move_cost * (1.0 - mu))


@dataclass(frozen=True)
class PreferenceCalibration:
    """A measured table: network preference -> success rate, mean makespan and mean F_avg.

    Attributes:
        preferences: the network preferences ``lam`` evaluated (increasing).
        success_rate: per preference, over all validation instances.
        makespan: per preference, mean over the successful instances (``None``: no success).
        f_avg: the same for ``F_avg``.
        num_instances: size of the validation set.
        source: what the validation set was (a path or a description).
        beta: the execution policy it was measured with (``None``: greedy; else Boltzmann).
        success_tolerance: preferences within this of the best success rate compete on MIX.

    Example:
        >>> cal = PreferenceCalibration((0.0, 1.0), (1.0, 1.0), (80.0, 50.0), (2.0, 30.0), 4)
        >>> cal.network_preference(0.1), cal.network_preference(0.9)
        (0.0, 1.0)
        >>> PreferenceCalibration.from_dict(cal.to_dict()) == cal
        True
    """

    preferences: tuple[float, ...]
    success_rate: tuple[float, ...]
    makespan: tuple[float | None, ...]
    f_avg: tuple[float | None, ...]
    num_instances: int
    source: str = ""
    beta: float | None = None
    success_tolerance: float = 0.05
    rule: str = field(default="calibrated", init=False)

    def __post_init__(self) -> None:
        n = len(self.preferences)
        for name in ("success_rate", "makespan", "f_avg"):
            if len(getattr(self, name)) != n:
                raise ValueError(
                    f"PreferenceCalibration.{name} has {len(getattr(self, name))} entries, "
                    f"preferences has {n}"
                )
        if n == 0:
            raise ValueError("PreferenceCalibration needs at least one preference")
        if any(not 0.0 <= p <= 1.0 for p in self.preferences):
            raise ValueError(f"preferences must lie in [0, 1], got {self.preferences}")

    def mix(self, mix_lambda: float) -> list[float | None]:
        """Measured ``MIX(mix_lambda)`` per preference (``None`` where nothing succeeded)."""
        mu = _check_mix_lambda(mix_lambda)
        return [
            None if t is None or f is None else mu * t + (1.0 - mu) * f
            for t, f in zip(self.makespan, self.f_avg, strict=True)
        ]

    def network_preference(self, mix_lambda: float) -> float:
        """The preference the calibrated rule (module docstring) picks for ``MIX(mix_lambda)``.

        Raises:
            ValueError: no preference of the table solved any validation instance.
        """
        mix = self.mix(mix_lambda)
        solved = [k for k, m in enumerate(mix) if m is not None]
        if not solved:
            raise ValueError(
                f"the calibration table ({self.source or 'no source'}) has no preference that "
                "solved a validation instance; recalibrate on a set the model can solve"
            )
        best = max(self.success_rate[k] for k in solved)
        keep = [k for k in solved if self.success_rate[k] >= best - self.success_tolerance]
        return self.preferences[min(keep, key=lambda k: (mix[k], k))]

    def pooled(self, other: PreferenceCalibration) -> PreferenceCalibration:
        """The table over both validation sets: success rates weighted by the sets' sizes,
        makespan and ``F_avg`` by their numbers of successes (the means over all successful
        instances of both). Both tables must have the same preferences and ``beta``.

        Example:
            >>> a = PreferenceCalibration((0.5, 0.9), (1.0, 0.5), (40.0, 50.0), (4.0, 2.0), 2)
            >>> b = PreferenceCalibration((0.5, 0.9), (0.5, 0.0), (46.0, None), (10.0, None), 2)
            >>> p = a.pooled(b)
            >>> p.success_rate, p.makespan, p.f_avg, p.num_instances
            ((0.75, 0.25), (42.0, 50.0), (6.0, 2.0), 4)
        """
        if self.preferences != other.preferences or self.beta != other.beta:
            raise ValueError(
                "pooled needs tables of the same preferences and beta, got "
                f"{self.preferences} (beta {self.beta}) and {other.preferences} "
                f"(beta {other.beta})"
            )
        n1, n2 = self.num_instances, other.num_instances
        success, makespan, f_avg = [], [], []
        for k in range(len(self.preferences)):
            w1, w2 = self.success_rate[k] * n1, other.success_rate[k] * n2  # solved instances
            success.append((w1 + w2) / (n1 + n2))
            for out, mine, theirs in (
                (makespan, self.makespan[k], other.makespan[k]),
                (f_avg, self.f_avg[k], other.f_avg[k]),
            ):
                parts = [(w, m) for w, m in ((w1, mine), (w2, theirs)) if m is not None and w > 0]
                total = sum(w for w, _ in parts)
                out.append(sum(w * m for w, m in parts) / total if parts else None)
        return PreferenceCalibration(
            self.preferences,
            tuple(success),
            tuple(makespan),
            tuple(f_avg),
            n1 + n2,
            source=f"{self.source} + {other.source}",
            beta=self.beta,
            success_tolerance=self.success_tolerance,
        )

    def to_dict(self) -> dict:
        """Plain Python (for a ``weights_only`` checkpoint)."""
        out = asdict(self)
        out.pop("rule")
        return out

    @classmethod
    def from_dict(cls, data: dict) -> PreferenceCalibration:
        """Inverse of :meth:`to_dict`; a clear error for a malformed table."""
        try:
            return cls(
                preferences=tuple(float(x) for x in data["preferences"]),
                success_rate=tuple(float(x) for x in data["success_rate"]),
                makespan=tuple(None if x is None else float(x) for x in data["makespan"]),
                f_avg=tuple(None if x is None else float(x) for x in data["f_avg"]),
                num_instances=int(data["num_instances"]),
                source=str(data.get("source", "")),
                beta=None if data.get("beta") is None else float(data["beta"]),
                success_tolerance=float(data.get("success_tolerance", 0.05)),
            )
        except (KeyError, TypeError) as err:
            raise ValueError(f"malformed preference calibration table: {err!r}") from err


def calibrate_preferences(
    value_network,
    instances: TensorDictBase,
    *,
    fov: int = 9,
    preferences: Sequence[float] = DEFAULT_CALIBRATION_PREFERENCES,
    beta: float | None = 50.0,
    seed: int = 0,
    max_steps: int = 256,
    batch_size: int = 256,
    device: str | torch.device = "cpu",
    source: str = "",
) -> PreferenceCalibration:
    """Run the policy on a validation set at each preference and tabulate its metrics.

    Args:
        value_network: the network (e.g. :func:`~maif.solvers.learned.load_policy_network`).
        instances: the validation instance set (DESIGN §2); keep it apart from test sets.
        fov: the network's field of view.
        preferences: network preferences to evaluate.
        beta: Boltzmann inverse temperature of the execution policy (``None``: greedy); use the
            one the solver will run with.
        seed, max_steps, batch_size, device: as :func:`~maif.solvers.rollout.policy_rollout`.
        source: recorded with the table.

    Example:
        >>> from maif.envs import InstanceGenerator
        >>> from maif.trainers.builders import make_value_network
        >>> from maif.trainers.config import ModelConfig
        >>> insts = InstanceGenerator(8, 2, 2, seed=0).sample(2)
        >>> cal = calibrate_preferences(make_value_network(ModelConfig()), insts,
        ...                             preferences=(0.5, 1.0), max_steps=8)
        >>> cal.preferences, cal.num_instances
        ((0.5, 1.0), 2)
    """
    from maif.metrics import path_metrics
    from maif.solvers.rollout import policy_rollout

    prefs = tuple(float(p) for p in preferences)
    if list(prefs) != sorted(set(prefs)):
        raise ValueError(f"preferences must be distinct and increasing, got {prefs}")
    n = instances.shape[0]
    if n == 0:
        raise ValueError("calibrate_preferences needs a non-empty validation set")
    switch = "goals_switch" in instances.keys()
    success, makespan, f_avg = [], [], []
    for lam in prefs:
        out = policy_rollout(
            value_network,
            instances,
            lam=lam,
            max_steps=max_steps,
            fov=fov,
            batch_size=batch_size,
            device=device,
            beta=beta,
            seed=seed,
        )
        ts, fs = [], []
        for i in out["success"].nonzero().flatten().tolist():
            T = int(out["makespan"][i])
            m = path_metrics(
                out["paths"][i, :, : T + 1],
                instances["goals"][i],
                instances["goals_switch"][i] if switch else None,
                int(instances["switch_step"][i]) if switch else None,
            )
            ts.append(m["makespan"])
            fs.append(m["F_avg"])
        success.append(len(ts) / n)
        makespan.append(sum(ts) / len(ts) if ts else None)
        f_avg.append(sum(fs) / len(fs) if fs else None)
        log.info(
            "calibration lam=%g: success %.2f, makespan %s, F_avg %s",
            lam,
            success[-1],
            "-" if not ts else f"{makespan[-1]:.2f}",
            "-" if not fs else f"{f_avg[-1]:.2f}",
        )
    return PreferenceCalibration(
        prefs, tuple(success), tuple(makespan), tuple(f_avg), n, source=source, beta=beta
    )


def _check_layout(layout: str) -> str:
    if layout not in CALIBRATION_LAYOUTS:
        raise ValueError(
            f"layout must be one of {', '.join(CALIBRATION_LAYOUTS)} (maif.trainers.calibration."
            f"start_layouts), got {layout!r}"
        )
    return layout


def _layout_tables(state: dict) -> dict:
    tables = state.get(LAYOUT_TABLES_KEY) or {}
    if not isinstance(tables, dict) or not set(tables) <= set(CALIBRATION_LAYOUTS):
        raise ValueError(
            f"malformed {LAYOUT_TABLES_KEY!r} in the checkpoint: expected a dict keyed by "
            f"{', '.join(CALIBRATION_LAYOUTS)}, got "
            f"{sorted(tables) if isinstance(tables, dict) else type(tables).__name__}"
        )
    return tables


def _setting_tables(state: dict) -> dict:
    tables = state.get(SETTING_TABLES_KEY) or {}
    key = re.compile(rf"\d+x\d+/\d+/({'|'.join(CALIBRATION_LAYOUTS)})(/dynamic)?")
    if isinstance(tables, dict):
        bad = [k for k in tables if not (isinstance(k, str) and key.fullmatch(k))]
    else:
        bad = [type(tables).__name__]
    if bad:
        raise ValueError(
            f"malformed {SETTING_TABLES_KEY!r} in the checkpoint: expected a dict keyed by "
            f"'HxW/M/layout' or 'HxW/M/layout/dynamic' (e.g. '64x64/30/paper'), got {bad[:3]}"
        )
    return tables


def calibration_of(
    state: dict, layout: str | None = None, setting: str | None = None
) -> PreferenceCalibration | None:
    """The table a checkpoint's state holds for instances of ``setting`` (the setting's own,
    ``maif calibrate setting=true``) or ``layout`` (the layout's own, ``maif calibrate
    layout=...``), else the general one; ``None`` without any.

    Example:
        >>> table = PreferenceCalibration((0.9,), (1.0,), (50.0,), (3.0,), 8).to_dict()
        >>> state = {"calibration": table, "calibration_by_layout": {
        ...     "scattered": {**table, "preferences": [0.8]}}}
        >>> calibration_of(state, "scattered").preferences, calibration_of(state).preferences
        ((0.8,), (0.9,))
        >>> calibration_of(state, "paper").preferences  # no table of its own: the general one
        (0.9,)
        >>> state["calibration_by_setting"] = {"64x64/30/paper": {**table, "preferences": [0.7]}}
        >>> calibration_of(state, "paper", "64x64/30/paper").preferences
        (0.7,)
    """
    if setting is not None:
        data = _setting_tables(state).get(setting)
        if data is not None:
            return PreferenceCalibration.from_dict(data)
    if layout is not None:
        data = _layout_tables(state).get(_check_layout(layout))
        if data is not None:
            return PreferenceCalibration.from_dict(data)
    data = state.get("calibration")
    return None if data is None else PreferenceCalibration.from_dict(data)


def HELP():  # noqa: N802 - the command's help, as maif.cli reads it
    from maif.cli import REQUIRED, CommandHelp

    return CommandHelp(
        usage="calibrate [checkpoint=IN] instances=DIR out=OUT.pt [layout=L | setting=true] "
        "[key=value ...]",
        purpose="Run a checkpoint's policy on a validation set at a grid of network preferences "
        "and write a copy of the checkpoint that carries the table (success, makespan, F_avg per "
        "preference); maif evaluate solver=mfceq solver.mix_lambda=MU then runs the preference "
        "that minimises MIX(MU) among the most successful ones. The input is never modified.",
        keys=[
            ("checkpoint", "the shipped model", "a maif train checkpoint or run directory"),
            ("instances", REQUIRED, "the validation instance set (keep it apart from test sets)"),
            ("out", REQUIRED, "the calibrated checkpoint to write"),
            ("preferences", "[0.0,0.05,...,1.0]", "network preferences to evaluate"),
            (
                "layout",
                "none (a general table)",
                "paper | scattered: a table for instances of that start layout only (the solver "
                "runs each instance at its layout's table, else the general one); every "
                "validation instance must be of it",
            ),
            (
                "setting",
                False,
                "true: a table for instances of the validation set's setting only (map size, "
                "team size and start layout, e.g. 64x64/30/paper; the solver runs each instance "
                "of it at this table's choice before the layout's and the general tables)",
            ),
            ("beta", 50, "Boltzmann inverse temperature of the execution (null: greedy)"),
            ("seed", 0, "seed of the Boltzmann sampling"),
            ("overwrite", False, "replace an existing out"),
        ],
        examples=[
            "maif calibrate instances=sets/val out=runs/calibrated.pt preferences=[0.5,0.9,1.0]",
            "maif calibrate checkpoint=runs/calibrated.pt instances=sets/valsc layout=scattered "
            "out=runs/calibrated2.pt",
            "maif calibrate checkpoint=runs/calibrated2.pt instances=sets/v64_m30 setting=true "
            "out=runs/calibrated3.pt",
        ],
    )


def calibrate_main(argv: Sequence[str]) -> int:
    """``maif calibrate [checkpoint=IN] instances=DIR out=OUT.pt [preferences=0,0.1,...]
    [layout=paper|scattered | setting=true] [beta=50|null] [seed=0] [overwrite=true]``: measure
    a preference table on a validation set and write a copy of the checkpoint that carries it
    (``solver.mix_lambda`` then uses it); with ``layout`` the table is that layout's, with
    ``setting=true`` the set's setting's (:func:`instance_settings`), kept beside the
    checkpoint's other tables.
    """
    from maif.cli import is_help, parse_key_values, print_help
    from maif.data import load_instances
    from maif.solvers.learned import PACKAGED_CHECKPOINT, load_policy_network
    from maif.trainers.checkpoint import read_checkpoint, resolve_checkpoint, write_checkpoint

    if is_help(argv):
        return print_help("calibrate")
    known = [
        "beta",
        "checkpoint",
        "instances",
        "layout",
        "out",
        "overwrite",
        "preferences",
        "seed",
        "setting",
    ]
    opts, _ = parse_key_values(argv, known, raw_keys=known, solver_options=False)
    missing = [k for k in ("instances", "out") if k not in opts]
    if missing:
        raise ValueError(f"missing {missing}: maif calibrate [checkpoint=IN] instances=DIR out=OUT")
    src = resolve_checkpoint(opts.get("checkpoint", PACKAGED_CHECKPOINT))
    out = Path(opts["out"])
    if out.exists() and opts.get("overwrite", "false").lower() != "true":
        raise ValueError(f"{str(out)!r} exists; pass overwrite=true to replace it")
    if out.resolve() == src.resolve():
        raise ValueError(f"out={str(out)!r} is the input checkpoint; write a new file")
    prefs = DEFAULT_CALIBRATION_PREFERENCES
    if "preferences" in opts:
        prefs = tuple(float(x) for x in opts["preferences"].strip("[]").split(","))
    beta_text = opts.get("beta", "50")
    beta = None if beta_text.lower() in ("null", "none") else float(beta_text)
    layout = None if "layout" not in opts else _check_layout(opts["layout"])
    flag = opts.get("setting", "false").lower()
    if flag not in ("true", "false"):
        raise ValueError(f"setting must be true or false, got {opts['setting']!r}")
    per_setting = flag == "true"
    if per_setting and layout is not None:
        raise ValueError(
            "give layout=... or setting=true, not both: a setting's table is of the layout of "
            "its validation set already"
        )
    instances = load_instances(opts["instances"])
    setting = None
    if per_setting:
        settings = instance_settings(instances)
        other = [i for i, key in enumerate(settings) if key != settings[0]]
        if other:
            raise ValueError(
                f"setting=true: instance {other[0]} of {opts['instances']!r} is of "
                f"{settings[other[0]]!r}, instance 0 of {settings[0]!r}; a setting's table is "
                "measured on instances of one map size, team size and start layout"
            )
        setting = settings[0]
    if layout is not None:
        other = [i for i, kind in enumerate(start_layouts(instances)) if kind != layout]
        if other:
            raise ValueError(
                f"layout={layout}: {len(other)} of the {instances.shape[0]} instances of "
                f"{opts['instances']!r} are not of that start layout (first: instance "
                f"{other[0]}); calibrate each layout on a set of its own"
            )
    network, fov = load_policy_network(src)
    cal = calibrate_preferences(
        network,
        instances,
        fov=fov,
        preferences=prefs,
        beta=beta,
        seed=int(opts.get("seed", 0)),
        source=str(opts["instances"]),
    )
    state = read_checkpoint(src)
    state.pop("maif_checkpoint", None)
    if setting is not None:
        state[SETTING_TABLES_KEY] = {**_setting_tables(state), setting: cal.to_dict()}
    elif layout is None:
        state["calibration"] = cal.to_dict()
    else:
        state[LAYOUT_TABLES_KEY] = {**_layout_tables(state), layout: cal.to_dict()}
    write_checkpoint(state, out)
    if all(m is None for m in cal.makespan):
        log.warning(
            "no preference solved a validation instance: the table is written, but "
            "solver.mix_lambda will refuse it; calibrate on instances the model can solve"
        )
        picks = "none"
    else:
        picks = ", ".join(
            f"MIX({mu:g}) -> lam {cal.network_preference(mu):g}" for mu in (0.1, 0.3, 0.5, 0.7, 0.9)
        )
    log.info(
        "wrote %s with a %s calibration table over %d instances: %s",
        out,
        f"{setting} setting" if setting else "general" if layout is None else f"{layout}-layout",
        cal.num_instances,
        picks,
    )
    return 0
