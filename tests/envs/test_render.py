"""Tests of frame rendering, rollouts, replays and ``maif render``."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import pytest
import torch
from PIL import Image
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from maif.cli import main
from maif.data import make_instance_set, save_instances
from maif.envs import InstanceGenerator, MAiFEnv, PreferenceTransform
from maif.envs.grid import parse_map
from maif.envs.render import (
    CAPTION_HEIGHT,
    agent_colors,
    render_env,
    render_frame,
    render_main,
    replay_frames,
    rollout_frames,
    write_gif,
)

CELL = 8


def _inst():
    return parse_map(
        """
        a.#.
        ..B.
        b..A
        """
    )


def test_frame_layout_and_colors():
    inst = _inst()
    img = render_frame(inst["grid"], inst["starts"], inst["goals"], 3.0, cell=CELL)
    assert img.shape == (3 * CELL + CAPTION_HEIGHT, 4 * CELL, 3) and img.dtype == np.uint8
    colors = agent_colors(2)
    c = CELL // 2
    # agents: filled discs at their cells' centres
    np.testing.assert_array_equal(img[c, c], colors[0])
    np.testing.assert_array_equal(img[2 * CELL + c, c], colors[1])
    # obstacle (0, 2) is dark, a free cell centre white
    np.testing.assert_array_equal(img[c, 2 * CELL + c], [64, 64, 64])
    np.testing.assert_array_equal(img[CELL + c, CELL + c], [255, 255, 255])
    # goals: outlined (border in the agent's colour, hollow centre)
    goal_a = img[2 * CELL : 3 * CELL, 3 * CELL : 4 * CELL]
    assert (goal_a[1] == colors[0]).all(-1).any()
    np.testing.assert_array_equal(goal_a[c, c], [255, 255, 255])
    goal_b = img[CELL : 2 * CELL, 2 * CELL : 3 * CELL]
    assert (goal_b[1] == colors[1]).all(-1).any()


def test_caption_text_drawn():
    inst = _inst()
    plain = render_frame(inst["grid"], inst["starts"], inst["goals"], None, cell=16)
    caption = render_frame(inst["grid"], inst["starts"], inst["goals"], 12.0, cell=16, step=3)
    np.testing.assert_array_equal(plain[: 3 * 16], caption[: 3 * 16])
    assert (plain[3 * 16 :] != caption[3 * 16 :]).any()


def test_frame_bad_input():
    g = np.zeros((2, 2), bool)
    with pytest.raises(ValueError, match="grid"):
        render_frame(np.zeros(4, bool), [[0, 0]], [[0, 0]])
    with pytest.raises(ValueError, match="differ"):
        render_frame(g, [[0, 0], [1, 1]], [[0, 0]])
    with pytest.raises(ValueError, match="cell"):
        render_frame(g, [[0, 0]], [[0, 0]], cell=2)


def test_render_env_and_transformed_rollout():
    env = MAiFEnv(generator=InstanceGenerator(8, 3, 2, seed=0), batch_size=[2])
    env.reset()
    assert render_env(env, index=1, cell=4).shape == (8 * 4 + CAPTION_HEIGHT, 32, 3)
    with pytest.raises(ValueError, match="out of range"):
        render_env(env, index=2)
    tenv = TransformedEnv(env, PreferenceTransform(lam=0.5))
    calls = []

    def wait(td):  # any callable td -> td plugs in (a TorchRL actor)
        calls.append(td["preference"].clone())
        a = torch.zeros(2, 2, 5, dtype=torch.bool)
        a[..., 4] = True
        td.set(("agents", "action"), a)
        return td

    frames = rollout_frames(tenv, wait, max_steps=3, cell=4)
    assert len(frames) == 4 and len(calls) == 3
    assert all(np.array_equal(f[: 8 * 4], frames[0][: 8 * 4]) for f in frames)


def test_rollout_stops_when_done():
    td = make_instance_set(**parse_map("aA"))
    env = MAiFEnv(td, batch_size=[1], max_steps=50)

    def right(td):
        td.set(("agents", "action"), torch.nn.functional.one_hot(torch.tensor([[3]]), 5).bool())
        return td

    assert len(rollout_frames(env, right, max_steps=50, cell=4)) == 2


def test_replay_frames_dynamic():
    inst = make_instance_set(
        **parse_map("a..A"), goals_switch=torch.tensor([[0, 0]]), switch_step=2
    )[0]
    paths = torch.tensor([[[0, 0], [0, 1], [0, 2], [0, 1], [0, 0]]])
    frames = replay_frames(inst, paths, cell=8)
    assert len(frames) == 5
    with pytest.raises(ValueError, match="paths"):
        replay_frames(inst, paths[0], cell=8)


@pytest.fixture
def instance_dir(tmp_path):
    return save_instances(InstanceGenerator(10, 3, 3, seed=1).sample(3), tmp_path / "inst")


def test_render_main_random(instance_dir, tmp_path):
    out = tmp_path / "ep.gif"
    args = [f"instances={instance_dir}", "index=2", f"out={out}", "max_steps=6", "seed=1"]
    assert render_main(args) == 0
    frames = imageio.mimread(out)
    assert len(frames) == 7
    assert frames[0].shape[:2] == (10 * 16 + CAPTION_HEIGHT, 160)
    # seeded: the same command writes the same GIF
    out2 = tmp_path / "ep2.gif"
    render_main([*args[:2], f"out={out2}", *args[3:]])
    assert out.read_bytes() == out2.read_bytes()


def test_render_main_solutions(instance_dir, tmp_path):
    inst = TensorDict.load_memmap(instance_dir)
    starts, goals = inst["starts"], inst["goals"]
    # a fake solution set: every agent teleports to its goal at t = 1 and stays there
    paths = torch.stack([starts, goals, goals], dim=2)  # [N, M, 3, 2]
    sol = TensorDict(
        {
            "paths": paths,
            "success": torch.ones(3, dtype=torch.bool),
            "makespan": torch.ones(3, dtype=torch.int64),
            "runtime_s": torch.zeros(3, dtype=torch.float64),
        },
        batch_size=[3],
    )
    sol.memmap(tmp_path / "sol")
    out = tmp_path / "replay.gif"
    assert (
        render_main([f"instances={instance_dir}", f"solutions={tmp_path / 'sol'}", f"out={out}"])
        == 0
    )
    assert len(imageio.mimread(out)) == 2  # t = 0 and the makespan t = 1, not the padding


def test_replay_stops_at_makespan_and_holds_last_frame(tmp_path):
    inst = make_instance_set(**parse_map("a..A"))[0]
    # solved at t = 3, padded to T = 8 as a solution set pads to its longest path
    paths = torch.tensor([[[0, 0], [0, 1], [0, 2]] + [[0, 3]] * 6])
    assert len(replay_frames(inst, paths, cell=4)) == 4
    assert len(replay_frames(inst, paths, cell=4, makespan=3)) == 4
    assert len(replay_frames(inst, paths, cell=4, makespan=8)) == 9
    with pytest.raises(ValueError, match="makespan 9"):
        replay_frames(inst, paths, cell=4, makespan=9)
    out = write_gif(replay_frames(inst, paths, cell=4), tmp_path / "r.gif", fps=4, hold_s=1.5)
    with Image.open(out) as im:
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info["duration"])
    assert durations == [250, 250, 250, 1500]  # ms: fps is honoured, the end is held
    # an instance solved at t = 0 replays as one held frame
    still = torch.tensor([[[0, 3]] * 4])
    out = write_gif(replay_frames(inst, still, cell=4), tmp_path / "s.gif", fps=4, hold_s=1.5)
    with Image.open(out) as im:
        assert im.n_frames == 1 and im.info["duration"] == 1500


def test_render_main_fps_sets_frame_delay(instance_dir, tmp_path):
    out = tmp_path / "fps.gif"
    args = [f"instances={instance_dir}", f"out={out}", "max_steps=3", "fps=20"]
    assert render_main(args) == 0
    with Image.open(out) as im:
        assert im.info["duration"] == 50


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ([], "instances=DIR"),
        (["instances=/nonexistent/dir"], "does not exist"),
        (["index=3"], "out of range"),
        (["index=-1"], "index must be >= 0"),
        (["solver=spp"], "unknown solver 'spp'"),
        (["solutions=/nonexistent/sol"], "does not exist"),
        (["max_steps=abc"], "max_steps must be an integer"),
        (["colour=red"], "unknown argument 'colour'"),
        (["index"], "key=value"),
    ],
)
def test_render_main_errors(instance_dir, tmp_path, args, match):
    base = [] if args and args[0].startswith("instances") else [f"instances={instance_dir}"]
    if not args:
        base = []
    with pytest.raises(ValueError, match=match):
        render_main([*base, *args, f"out={tmp_path / 'x.gif'}"])


def test_cli_dispatch(instance_dir, tmp_path, capsys):
    out = tmp_path / "cli.gif"
    assert main(["render", f"instances={instance_dir}", f"out={out}", "max_steps=2"]) == 0
    assert out.exists()
    assert main(["render", f"instances={instance_dir}", "solver=nope"]) == 2
    assert "unknown solver" in capsys.readouterr().err
