"""Image pre-processing (§3.3): background models, volume carving, 3D blobs and foreground features."""
