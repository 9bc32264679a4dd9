"""VLA Lens dashboard (viser), a thin layer over `core`."""
