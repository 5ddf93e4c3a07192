"""Bad input raises a ValueError that names the problem, never a silently wrong episode."""

from __future__ import annotations

import pytest
import torch

from maif.data import load_instances, make_instance_set, save_instances
from maif.envs import InstanceGenerator, MAiFEnv, instances_from_maps, parse_actions, parse_map


def inst(text):
    return parse_map(text)


def test_start_on_obstacle():
    m = inst("a.A\n...")
    m["grid"][0, 0] = True
    with pytest.raises(ValueError, match=r"start of agent 0 at \(0, 0\) is on an obstacle"):
        make_instance_set(**m)


def test_goal_off_the_map():
    m = inst("a.A\n...")
    m["goals"][0] = torch.tensor([5, 1])
    with pytest.raises(ValueError, match=r"goal of agent 0 at \(5, 1\) is off the 2x3 map"):
        make_instance_set(**m)


def test_duplicate_starts_and_goals():
    m = inst("ab.\nAB.")
    m["starts"][1] = m["starts"][0]
    with pytest.raises(ValueError, match=r"agents \[0, 1\] share the start cell \(0, 0\)"):
        make_instance_set(**m)
    m = inst("ab.\nAB.")
    m["goals"][1] = m["goals"][0]
    with pytest.raises(ValueError, match="share the goal cell"):
        make_instance_set(**m)


def test_unreachable_goal():
    with pytest.raises(ValueError, match=r"goal \(0, 2\) of agent 0 is unreachable from \(0, 0\)"):
        instances_from_maps("a#A\n.#.")


def test_unreachable_switched_goal():
    with pytest.raises(ValueError, match="switched goal"):
        instances_from_maps("aA#.", goals_switch=torch.tensor([[[0, 3]]]))


def test_mismatched_shapes_and_dtypes():
    m = inst("ab.\nAB.")
    with pytest.raises(ValueError, match="goals must be"):
        make_instance_set(m["grid"], m["starts"], m["goals"][:1])
    with pytest.raises(ValueError, match="'starts' must be torch.int64"):
        make_instance_set(m["grid"], m["starts"].int(), m["goals"])
    with pytest.raises(ValueError, match="'grid' must be torch.bool"):
        make_instance_set(m["grid"].int(), m["starts"], m["goals"])


def test_too_many_agents_for_the_corner():
    with pytest.raises(ValueError, match="10 agents do not fit in the 9 free corner cells"):
        InstanceGenerator(map_size=12, formation_size=3, num_agents=10)


def test_formation_too_large_for_the_map():
    with pytest.raises(ValueError, match="would overlap"):
        InstanceGenerator(map_size=10, formation_size=6, num_agents=3)


@pytest.mark.parametrize("fov", [8, 1, 2])
def test_bad_field_of_view(fov):
    with pytest.raises(ValueError, match="odd int >= 3"):
        MAiFEnv(instances=instances_from_maps("aA"), fov=fov)


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_wrong_action_shape_and_not_one_hot(backend):
    env = MAiFEnv(
        instances=instances_from_maps("ab.\nAB."), batch_size=[1], max_steps=2, backend=backend
    )
    td = env.reset()
    td.set(("agents", "action"), torch.zeros(1, 2, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"one-hot of shape \[1, 2, 5\]"):
        env.step(td)
    a = parse_actions("RR")
    a[0, 1, 0] = True
    td.set(("agents", "action"), a)
    with pytest.raises(ValueError, match="action of agent 1 in env 0 is not one-hot"):
        env.step(td)
    # a rejected step changes nothing: the next valid step is the episode's first
    td.set(("agents", "action"), parse_actions("WW"))
    out = env.step(td)["next"]
    assert env.step_count.tolist() == [1] and not out["truncated"].any()
    assert out["agents", "position"].tolist() == td["agents", "position"].tolist()


def test_mode_arguments():
    with pytest.raises(ValueError, match="exactly one of"):
        MAiFEnv(batch_size=[1])
    with pytest.raises(ValueError, match="batch_size"):
        MAiFEnv(instances=instances_from_maps("aA"), batch_size=[2, 2])


def test_corrupt_dataset_directory(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_instances(tmp_path / "missing")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "meta.json").write_text("{not json")
    with pytest.raises(ValueError, match="is unreadable: .*meta.json' is not readable JSON"):
        load_instances(tmp_path / "junk")
    # a valid memmap whose contents are not an instance set
    good = save_instances(instances_from_maps("a.A"), tmp_path / "ok")
    (good / "goals.memmap").unlink()
    with pytest.raises(ValueError, match=str(good)):
        load_instances(good)
    with pytest.raises(ValueError):
        MAiFEnv(instances=tmp_path / "junk")


def test_string_map_errors():
    with pytest.raises(ValueError, match="row 1 has 2 cells"):
        parse_map("a.A\n..")
    with pytest.raises(ValueError, match="unknown map character"):
        parse_map("a?A")
    with pytest.raises(ValueError, match="has no agent"):
        parse_map("a.AB")
    with pytest.raises(ValueError, match="without gaps"):
        parse_map("a.c")
    with pytest.raises(ValueError, match="unknown action letter"):
        parse_actions("X")
