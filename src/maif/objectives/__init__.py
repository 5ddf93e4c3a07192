"""maif.objectives."""
