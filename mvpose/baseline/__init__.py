"""Baselines the paper compares against (§4.3): the hierarchical partitioned annealed particle filter."""
