"""maif.trainers."""
