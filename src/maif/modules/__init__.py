"""maif.modules."""
