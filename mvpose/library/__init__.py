"""The offline half (§3.4.1–3.4.2): pose grid, 2D pose exemplars, the hybrid exemplar tree, the library file."""
