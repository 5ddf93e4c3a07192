"""Demonstration sets: rows like the trainer's, the labelling rule, exact replay, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile

import pytest
import torch

from maif.cli import main
from maif.data.demonstrate_cli import parse_arguments
from maif.data.demonstrations import (
    DEFAULT_PREFERENCES,
    default_transition_keys,
    label_preferences,
    make_demonstrations,
    parse_solver_specs,
    replay_plans,
)
from maif.data.instances import make_instance_set, save_instances
from maif.data.solutions import make_solution_set
from maif.data.trajectories import load_transitions
from maif.envs import InstanceGenerator
from maif.envs.grid import parse_map

GAMMA = 0.95

# Two agents side by side must reach the two cells below them; an obstacle blocks b's column.
TRADE_OFF = """
ab..
.#..
AB..
"""
# keeps the formation (F = 0 throughout): both right, right, down, down, left, left
KEEP = torch.tensor(
    [
        [[0, 0], [0, 1], [0, 2], [1, 2], [2, 2], [2, 1], [2, 0]],
        [[0, 1], [0, 2], [0, 3], [1, 3], [2, 3], [2, 2], [2, 1]],
    ]
)
# shorter but loose: a goes straight down, b around the obstacle
FAST = torch.tensor(
    [
        [[0, 0], [1, 0], [2, 0], [2, 0], [2, 0]],
        [[0, 1], [0, 2], [1, 2], [2, 2], [2, 1]],
    ]
)
# team rewards (sum_j c^j, -sum_j F^j) per step, worked out by hand from DESIGN §1:
# KEEP: five collision-free moves of both agents (-0.075 each, F = 0), then both on goal (+3 each)
KEEP_TEAM = [(-0.15, 0.0)] * 5 + [(6.0, 0.0)]
# FAST: t1 a (1,0) b (0,2): offsets (-1,0), (-2,1), lower medians (-2, 0) -> F^a = 1, F^b = 1;
#       t2 a (2,0) b (1,2): offsets (0,0), (-1,1), medians (-1, 0) -> F = 1 + 1;
#       t3 a waits on its goal (c = 0), b (2,2): offsets (0,0), (0,1), medians (0,0) -> F = 0 + 1;
#       t4 b reaches its goal: everyone on goal, +3 each, F = 0.
FAST_TEAM = [(-0.15, -2.0), (-0.15, -2.0), (-0.075, -1.0), (6.0, 0.0)]


def _discounted(team):
    return [sum(GAMMA**t * r[k] for t, r in enumerate(team)) for k in range(2)]


def _trade_off():
    inst = make_instance_set(**parse_map(TRADE_OFF))
    keep = make_solution_set([KEEP], 2, [6], [0.0])
    fast = make_solution_set([FAST], 2, [4], [0.0])
    return inst, keep, fast


def _tiny_instances(n=4, seed=0):
    return InstanceGenerator(12, 3, 3, seed=seed).sample(n)


# ------------------------------------------------------------------------------ replay
def test_replay_reproduces_hand_computed_rewards_and_returns():
    inst, _, _ = _trade_off()
    rep = replay_plans(
        inst, FAST[None], torch.tensor([4]), keys=[("next", "agents", "reward")], gamma=GAMMA
    )
    team = rep.transitions["next", "agents", "reward"].sum(-2)[0]
    assert torch.allclose(team, torch.tensor(FAST_TEAM))
    assert rep.returns[0].tolist() == pytest.approx(_discounted(FAST_TEAM))


def test_labels_follow_the_rule_on_a_hand_made_case(tmp_path):
    inst, keep, fast = _trade_off()
    G_keep, G_fast = _discounted(KEEP_TEAM), _discounted(FAST_TEAM)
    # by hand (gamma = 0.95): G_keep = (3.964, 0), G_fast = (4.784, -4.8025); FAST wins where
    # lam * 4.784 - (1 - lam) * 4.8025 > lam * 3.964, i.e. lam > 4.8025 / 5.6225 = 0.854
    assert G_keep == pytest.approx([3.9640, 0.0], abs=1e-4)
    assert G_fast == pytest.approx([4.7841, -4.8025], abs=1e-4)
    expected = ["keep"] * 9 + ["fast"] * 2  # lam = 0.0 .. 0.8 | 0.9, 1.0
    info = make_demonstrations(
        inst, tmp_path / "demos", solutions=[("keep", keep), ("fast", fast)], gamma=GAMMA
    )
    wins = [max(row, key=row.get) for row in info["wins"].values()]
    assert list(info["wins"]) == [f"{lam:g}" for lam in DEFAULT_PREFERENCES]
    assert wins == expected
    assert all(row["none"] == 0 and sum(row.values()) == 1 for row in info["wins"].values())
    assert [s["preferences_won"] for s in info["sources"]] == [9, 2]
    assert info["counts"]["transitions"] == 9 * 6 + 2 * 4  # once per preference won
    assert info["counts"]["distinct_plan_transitions"] == 6 + 4
    on_disk = json.loads((tmp_path / "demos" / "demos.json").read_text())
    assert on_disk["wins"] == info["wins"] and on_disk["labelling"]["gamma"] == GAMMA
    rows = load_transitions(tmp_path / "demos")
    lam = rows["preference"][:, 0]
    assert torch.allclose(rows["preference"].sum(-1), torch.ones(len(rows)))
    for p in DEFAULT_PREFERENCES:
        sel = torch.isclose(lam, torch.tensor(p))
        team = rows["next", "agents", "reward"][sel].sum(-2)
        want = FAST_TEAM if p > 0.85 else KEEP_TEAM
        assert torch.allclose(team, torch.tensor(want)), p
    # the stored actions are the plans' moves: KEEP starts with two "right" moves
    first = rows[torch.isclose(lam, torch.tensor(0.0))][0]
    assert first["agents", "action"].argmax(-1).tolist() == [3, 3]


def test_copies_once_stores_each_winner_once_at_its_middle_preference(tmp_path):
    inst, keep, fast = _trade_off()
    info = make_demonstrations(
        inst, tmp_path / "d", solutions=[("keep", keep), ("fast", fast)], copies="once"
    )
    assert info["counts"]["transitions"] == info["counts"]["distinct_plan_transitions"] == 10
    rows = load_transitions(tmp_path / "d")
    # keep wins lam 0.0..0.8 (middle 0.4), fast wins 0.9 and 1.0 (lower middle 0.9)
    lam = rows["preference"][:, 0]
    assert torch.allclose(lam, torch.tensor([0.4] * 6 + [0.9] * 4))
    assert info["wins"]["0.9"] == {"keep": 0, "fast": 1, "none": 0}  # the labels are unchanged
    with pytest.raises(ValueError, match="copies must be one of"):
        make_demonstrations(inst, tmp_path / "e", solutions=[keep], copies="twice")


def test_label_preferences_ties_and_missing_candidates():
    G = torch.tensor([[[1.0, 1.0], [0.0, 0.0]], [[1.0, 1.0], [5.0, 5.0]]])  # [S=2, N=2, 2]
    valid = torch.tensor([[True, False], [True, False]])
    win = label_preferences(G, valid, [0.0, 0.5, 1.0])
    assert win.tolist() == [[0, -1], [0, -1], [0, -1]]  # exact tie -> first; none -> -1
    with pytest.raises(ValueError, match=r"lie in \[0, 1\]"):
        label_preferences(G, valid, [1.5])


# ------------------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    "agent_b, makespan, match",
    [
        # b steps onto the obstacle (1, 1): the env keeps it at (0, 1)
        (
            [[0, 1], [1, 1], [2, 1], [2, 1], [2, 1]],
            2,
            r"instance 0 \(source 'bad'\): agent 1 at step 0: .* MAiFEnv puts it at \[0, 1\]",
        ),
        # b jumps two cells
        (
            [[0, 1], [0, 3], [1, 3], [2, 3], [2, 1]],
            4,
            r"instance 0 \(source 'bad'\): agent 1 at step 0 moves \[0, 1\] -> \[0, 3\]",
        ),
    ],
)
def test_a_diverging_plan_raises_naming_instance_agent_and_step(tmp_path, agent_b, makespan, match):
    inst, _, _ = _trade_off()
    paths = torch.stack([FAST[0], torch.tensor(agent_b)])
    bad = make_solution_set([paths[:, : makespan + 1]], 2, [makespan], [0.0])
    out = tmp_path / "demos"
    with pytest.raises(ValueError, match=match):
        make_demonstrations(inst, out, solutions=[("bad", bad)])
    assert not out.exists() and not (tmp_path / "demos.tmp").exists()  # no half dataset


def test_a_wrong_makespan_raises(tmp_path):
    inst, _, _ = _trade_off()
    padded = torch.cat([FAST, FAST[:, -1:]], 1)
    late = make_solution_set([padded], 2, [5], [0.0])  # the env terminates after step 3
    with pytest.raises(ValueError, match=r"instance 0 .*terminates after step 3 .*makespan is 5"):
        make_demonstrations(inst, tmp_path / "d", solutions=[("late", late)])
    short = make_solution_set([FAST[:, :4]], 2, [3], [0.0])  # stops before b is on its goal
    with pytest.raises(ValueError, match=r"does not terminate after step 2 .*makespan is 3"):
        make_demonstrations(inst, tmp_path / "d", solutions=[("short", short)])


def test_bad_sources_and_outputs_raise(tmp_path):
    inst, keep, _ = _trade_off()
    with pytest.raises(ValueError, match="no source"):
        make_demonstrations(inst, tmp_path / "a")
    two = make_instance_set(**parse_map(TRADE_OFF))
    with pytest.raises(ValueError, match="has 1 plans for 2 instances"):
        make_demonstrations(torch.cat([two, two]), tmp_path / "b", solutions=[keep])
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "x").write_text("")
    with pytest.raises(ValueError, match="not an empty directory"):
        make_demonstrations(inst, tmp_path / "c", solutions=[keep])
    # plans longer than max_steps are no candidates: nothing usable is an error
    with pytest.raises(ValueError, match="no source has a usable plan .*1 too long"):
        make_demonstrations(inst, tmp_path / "d", solutions=[keep], max_steps=5)


# ------------------------------------------------------------------------------ buffer rows
@pytest.mark.slow
def test_rows_have_the_buffer_keys_and_stack_with_a_collected_row(tmp_path):
    from maif.trainers import MFCEQTrainer, load_config
    from maif.trainers.builders import make_replay_buffer

    cfg = load_config(
        [
            "experiment=smoke",
            f"out_dir={tmp_path / 'run'}",
            "progress=false",
            "eval.every=0",
            "logger.backend=none",
        ]
    )
    trainer = MFCEQTrainer(cfg)
    map_size, num_agents = trainer.curriculum.current
    collector = trainer.collector_factory(trainer.policy, map_size, num_agents, 0, 64)
    try:
        collected = trainer._store(next(iter(collector)))
    finally:
        collector.shutdown()
    inst = InstanceGenerator(map_size, cfg.env.formation_size, num_agents, seed=1).sample(3)
    make_demonstrations(
        inst,
        tmp_path / "demos",
        solvers=["swarm"],
        fov=cfg.env.fov,
        max_steps=cfg.env.max_steps,
        keys=default_transition_keys(cfg),
        preferences=[0.5],
    )
    demo = load_transitions(tmp_path / "demos")

    def layout(td):
        return {k: (tuple(v.shape[1:]), v.dtype) for k, v in td.items(True, True)}

    want = layout(collected)
    got = layout(demo)
    assert got.pop("demo") == ((1,), torch.bool)
    assert got == want  # same keys, per-row shapes, dtypes and "next" layout
    assert demo["demo"].all() and torch.allclose(demo["preference"], torch.tensor([0.5, 0.5]))
    assert demo["agents"].batch_size[1:] == collected["agents"].batch_size[1:]
    # one storage for both: a collected row only needs demo = False
    collected["demo"] = torch.zeros(collected.shape[0], 1, dtype=torch.bool)
    buffer = make_replay_buffer(cfg.buffer)
    buffer.extend(collected)
    buffer.extend(demo)
    assert len(buffer) == collected.shape[0] + demo.shape[0]
    sample = buffer.sample(256)
    assert sample["demo"].any() and not sample["demo"].all()
    out = trainer.loss(sample)  # the envelope loss reads a mixed batch
    assert torch.isfinite(out["loss_a"]) and torch.isfinite(out["loss_b"])


_NO_MAIF = """
import pathlib, sys
sys.modules["maif"] = None  # any import of maif now fails
try:
    import maif
except ImportError:
    pass
else:
    raise SystemExit("maif is importable")
from tensordict import TensorDict
n = 0
for shard in sorted(pathlib.Path(sys.argv[1]).glob("shard_*")):
    td = TensorDict.load_memmap(shard)
    assert td["demo"].all()
    n += td.shape[0]
print(n)
"""


@pytest.mark.slow
def test_shards_open_with_tensordict_alone(tmp_path):
    inst, keep, fast = _trade_off()
    info = make_demonstrations(
        torch.cat([inst, inst, inst]),
        tmp_path / "demos",
        solutions=[("k", torch.cat([keep] * 3)), ("f", torch.cat([fast] * 3))],
        batch_size=2,  # two shards
    )
    assert info["counts"]["shards"] == 2
    env = {"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}  # no PYTHONPATH to src
    res = subprocess.run(
        [sys.executable, "-I", "-c", _NO_MAIF, str(tmp_path / "demos")],
        capture_output=True,
        text=True,
        env=env,
        cwd=tempfile.gettempdir(),
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert int(res.stdout.split()[-1]) == info["counts"]["transitions"]


# ------------------------------------------------------------------------------ CLI
def test_parse_solver_specs_and_arguments():
    assert parse_solver_specs("swarm(w=1.0),swarm(w=1.2, time_limit_s=60),spp") == [
        ("swarm", {"w": 1.0}),
        ("swarm", {"w": 1.2, "time_limit_s": 60}),
        ("spp", {}),
    ]
    assert parse_solver_specs("[jsa(epsilon=1.5)]") == [("jsa", {"epsilon": 1.5})]
    for bad in ("swarm(w=1.0", "swarm(w)", "sw arm", "swarm(w=1))"):
        with pytest.raises(ValueError):
            parse_solver_specs(bad)
    top, shared = parse_arguments(["solvers=spp(lam=0.5)", "solver.time_limit_s=5", "limit=3"])
    assert top == {"solvers": "spp(lam=0.5)", "limit": 3} and shared == {"time_limit_s": 5}
    with pytest.raises(ValueError, match="unknown key 'solver'"):
        parse_arguments(["solver=spp"])


@pytest.mark.slow
def test_cli_end_to_end_with_spp_and_swarm(tmp_path, capsys):
    inst_dir, sol_dir, out = tmp_path / "inst", tmp_path / "spp", tmp_path / "demos"
    save_instances(_tiny_instances(5), inst_dir)
    argv = [f"instances={inst_dir}", "progress=false"]
    assert main(["evaluate", "solver=spp", f"out={sol_dir}", *argv]) == 0
    rc = main(
        [
            "demonstrate",
            *argv,
            f"out={out}",
            f"solutions={sol_dir}",
            "solvers=swarm(w=1.0),spp(lam=1.0)",
            "solver.time_limit_s=30",
            "experiment=smoke",
            "preferences=[0.0,0.5,1.0]",
        ]
    )
    assert rc == 0
    info = json.loads((out / "demos.json").read_text())
    labels = [s["label"] for s in info["sources"]]
    assert labels == [str(sol_dir), "swarm(w=1.0,time_limit_s=30)", "spp(lam=1.0,time_limit_s=30)"]
    assert info["sources"][0]["solver"] == "spp" and info["sources"][1]["options"] == {
        "w": 1.0,
        "time_limit_s": 30,
    }
    assert info["env"] == {"fov": 9, "max_steps": 32, "transform": None}  # the smoke preset
    assert info["instances"]["path"] == str(inst_dir.resolve())
    assert list(info["wins"]) == ["0", "0.5", "1"]
    for row in info["wins"].values():
        assert sum(row.values()) == 5
    rows = load_transitions(out)
    assert rows.shape[0] == info["counts"]["transitions"] > 0
    assert rows["agents", "observation"].shape[1:] == (3, 6, 9, 9)
    # errors are exit code 2 with a message
    assert main(["demonstrate", f"instances={inst_dir}", f"out={tmp_path / 'x'}"]) == 2
    assert "solutions= or solvers=" in capsys.readouterr().err
    bad = ["demonstrate", *argv, f"out={tmp_path / 'y'}", "solvers=spp", "solver.w=1.2"]
    assert main(bad) == 2
    assert "has no option(s) ['w']" in capsys.readouterr().err


def test_cli_limit_and_help(tmp_path, capsys):
    inst_dir = tmp_path / "inst"
    save_instances(_tiny_instances(4, seed=3), inst_dir)
    out = tmp_path / "demos"
    rc = main(
        [
            "demonstrate",
            f"instances={inst_dir}",
            f"out={out}",
            "solvers=spp",
            "limit=2",
            "preferences=[0.5]",
            "copies=once",
            "max_steps=64",
            "progress=false",
        ]
    )
    assert rc == 0
    info = json.loads((out / "demos.json").read_text())
    assert info["instances"]["num_instances"] == 2 and info["instances"]["limit"] == 2
    assert info["env"]["max_steps"] == 64 and info["labelling"]["copies"] == "once"
    assert main(["demonstrate", "--help"]) == 0
    assert "solvers=" in capsys.readouterr().out


def test_transition_keys_follow_the_loss():
    keys = default_transition_keys()
    assert ("next", "agents", "reward") in keys and ("next", "truncated") in keys
    assert "preference" in keys and ("agents", "action") in keys
    # a key the loss does not read is not stored
    assert ("agents", "position") not in keys
