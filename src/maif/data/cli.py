"""``maif generate``: write a seeded instance set (DESIGN §1 protocol, §2 format)."""

from __future__ import annotations

import argparse
import logging

from maif.data.instances import save_instances
from maif.envs.generator import InstanceGenerator

__all__ = ["generate_main"]

logger = logging.getLogger(__name__)


def generate_main(argv: list[str]) -> int:
    """Entry point of ``maif generate``.

    Example:
        >>> import tempfile
        >>> tmp = tempfile.TemporaryDirectory()  # removed with the test
        >>> generate_main(["--map-size", "12", "--formation-size", "3", "--agents", "4",
        ...                "--num", "2", "--seed", "0", "--out", tmp.name])
        0
    """
    p = argparse.ArgumentParser(prog="maif generate", description=__doc__)
    p.add_argument("--map-size", type=int, required=True, help="L of the L x L map")
    p.add_argument("--formation-size", type=int, required=True, help="f of the f x f squares")
    p.add_argument("--agents", type=int, required=True, help="number of agents M")
    p.add_argument("--num", type=int, required=True, help="number of instances N")
    p.add_argument("--density", type=float, default=0.1, help="obstacle density (0.1)")
    p.add_argument("--seed", type=int, default=0, help="RNG seed (0)")
    p.add_argument("--dynamic", action="store_true", help="add a formation switch")
    p.add_argument("--switch-step", type=int, default=30, help="step of the switch (30)")
    p.add_argument("--out", required=True, help="output directory")
    a = p.parse_args(argv)
    gen = InstanceGenerator(
        map_size=a.map_size,
        formation_size=a.formation_size,
        num_agents=a.agents,
        density=a.density,
        dynamic=a.dynamic,
        switch_step=a.switch_step,
        seed=a.seed,
    )
    path = save_instances(gen.sample(a.num), a.out)
    logger.info("wrote %d instances to %s", a.num, path)
    return 0
