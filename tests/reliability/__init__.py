"""Reliability guarantees (issue 10): safe checkpoints, checked data, well-behaved runs."""
