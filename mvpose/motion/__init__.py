"""Motion sources for synthetic sequences: BVH reading, retargeting, procedural motion."""
