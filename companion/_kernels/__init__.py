"""Performance helpers (internal): numba set-up and the structured records kernels take."""
