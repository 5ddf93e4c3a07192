"""maif.evaluation."""
