"""A Zenoh router as a Python process (no ``zenohd`` binary needed)."""
