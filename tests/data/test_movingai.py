"""Tests of the MovingAI ``.map`` / ``.scen`` import."""

from __future__ import annotations

import pytest
import torch

from maif.data.instances import load_instances, save_instances
from maif.data.movingai import load_movingai, read_map, read_scen
from maif.envs import MAiFEnv

MAP = """type octile
height 4
width 6
map
..@...
.T..G.
..O.S.
W.....
"""

# bucket map width height start_x start_y goal_x goal_y optimal   (x = col, y = row)
SCEN = """version 1
0\tsmall.map\t6\t4\t0\t0\t5\t3\t8
0\tsmall.map\t6\t4\t1\t0\t5\t2\t6.5
1\tsmall.map\t6\t4\t0\t1\t4\t3\t6
1\tsmall.map\t6\t4\t3\t0\t3\t3\t3
"""


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture
def files(tmp_path):
    return _write(tmp_path, "small.map", MAP), _write(tmp_path, "a.scen", SCEN)


def test_read_map(files):
    grid = read_map(files[0])
    assert grid.shape == (4, 6) and grid.dtype == torch.bool
    expected = torch.zeros(4, 6, dtype=torch.bool)
    for r, c in [(0, 2), (1, 1), (2, 2), (3, 0)]:  # @ T O W
        expected[r, c] = True
    assert torch.equal(grid, expected)  # G and S are passable


def test_read_scen(files):
    s = read_scen(files[1])
    assert len(s) == 4
    assert s.starts.tolist() == [[0, 0], [0, 1], [1, 0], [0, 3]]  # (row, col) = (y, x)
    assert s.goals.tolist() == [[3, 5], [2, 5], [3, 4], [3, 3]]
    assert s.map_sizes.tolist() == [[4, 6]] * 4  # (height, width)
    assert s.buckets.tolist() == [0, 0, 1, 1]
    assert s.optimal.dtype == torch.float64 and s.optimal[1] == 6.5
    assert s.map_names[0] == "small.map"


def test_load_one_and_several(tmp_path, files):
    td = load_movingai(*files, num_agents=3)
    assert td.batch_size == (1,)
    assert td["grid"].shape == (1, 4, 6)
    assert td["starts"][0].tolist() == [[0, 0], [0, 1], [1, 0]]
    assert td["goals"][0].tolist() == [[3, 5], [2, 5], [3, 4]]
    # a second scenario with the agents in another order
    lines = SCEN.splitlines()
    other = _write(tmp_path, "b.scen", "\n".join([lines[0], lines[4], lines[2], lines[1]]) + "\n")
    td2 = load_movingai(files[0], [files[1], other], num_agents=2)
    assert td2.batch_size == (2,)
    assert td2["starts"][1].tolist() == [[0, 3], [0, 1]]
    td3 = load_movingai(files[0], files[1], num_agents=2, first_agent=2)
    assert td3["starts"][0].tolist() == [[1, 0], [0, 3]]
    # round-trips through an instance directory and plays in MAiFEnv
    save_instances(td2, tmp_path / "set")
    env = MAiFEnv(load_instances(tmp_path / "set"), batch_size=[2])
    out = env.rollout(2)
    assert out["agents", "position"][:, 0].tolist() == td2["starts"].tolist()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("type octile\nheight 2\nwidth 3\n..@\n...\n", r"unexpected header line '\.\.@'"),
        ("type octile\nheight 2\nwidth 3\n", "no 'map' line"),
        ("type octile\nwidth 3\nmap\n...\n", "no 'height'"),
        ("type octile\nheight x\nwidth 3\nmap\n...\n", "height must be a positive integer"),
        ("type octile\nheight 2\nwidth 3\nmap\n...\n", "only 1 map rows"),
        ("type octile\nheight 2\nwidth 3\nmap\n...\n..\n", r":6: map row 1 has 2 cells"),
        ("type octile\nheight 2\nwidth 3\nmap\n...\n.#.\n", r":6: unknown terrain '#' at row 1"),
        ("type octile\nheight 1\nwidth 3\nmap\n...\n...\n", r":6: text after the 1 map rows"),
    ],
)
def test_malformed_map(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        read_map(_write(tmp_path, "bad.map", text))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty scenario"),
        ("version 2\n0\ta.map\t3\t1\t0\t0\t2\t0\t2\n", r":1: expected 'version 1'"),
        ("version 1\n0\ta.map\t3\t1\t0\t0\t2\t0\n", r":2: expected 9 fields"),
        (
            "version 1\n0\ta.map\t3\t1\t0\t0\t2\t0\t2\n0\ta.map\t3\t1\tx\t0\t2\t0\t2\n",
            r":3: non-numeric",
        ),
        ("version 1\n", "no agents"),
    ],
)
def test_malformed_scen(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        read_scen(_write(tmp_path, "bad.scen", text))


def test_missing_files(tmp_path, files):
    with pytest.raises(ValueError, match="map file .* does not exist"):
        read_map(tmp_path / "nope.map")
    with pytest.raises(ValueError, match="scenario file .* does not exist"):
        load_movingai(files[0], tmp_path / "nope.scen", num_agents=1)
    with pytest.raises(ValueError, match="at least one scenario"):
        load_movingai(files[0], [], num_agents=1)


def test_wrong_map_size(tmp_path, files):
    scen = _write(tmp_path, "w.scen", SCEN.replace("\t6\t4\t1\t0", "\t8\t4\t1\t0"))
    with pytest.raises(ValueError, match=r"agent 1 names a 4x8 .* small.map is 4x6"):
        load_movingai(files[0], scen, num_agents=2)
    # agents beyond the first M are not checked
    assert load_movingai(files[0], scen, num_agents=1).batch_size == (1,)


def test_too_few_agents(files):
    with pytest.raises(ValueError, match="4 agents, fewer than the 5 needed"):
        load_movingai(*files, num_agents=5)
    with pytest.raises(ValueError, match="fewer than the 5 needed"):
        load_movingai(*files, num_agents=2, first_agent=3)
    with pytest.raises(ValueError, match="num_agents must be >= 1"):
        load_movingai(*files, num_agents=0)


def test_invalid_instance_reported(tmp_path, files):
    # agent 1's start is on the 'T' obstacle at (row 1, col 1)
    scen = _write(tmp_path, "o.scen", SCEN.replace("\t1\t0\t5\t2", "\t1\t1\t5\t2"))
    with pytest.raises(ValueError, match="start of agent 1 at \\(1, 1\\) is on an obstacle"):
        load_movingai(files[0], scen, num_agents=2)
    assert load_movingai(files[0], scen, num_agents=2, validate=False).batch_size == (1,)


def test_other_map_name_warns(tmp_path, files, caplog):
    scen = _write(tmp_path, "n.scen", SCEN.replace("small.map", "maps/other.map"))
    with caplog.at_level("WARNING"):
        load_movingai(files[0], scen, num_agents=1)
    assert "other.map" in caplog.text
