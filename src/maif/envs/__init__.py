"""maif.envs."""
