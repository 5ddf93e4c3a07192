"""maif.planners."""
