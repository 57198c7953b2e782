"""Control laws, allocation and the per-tick composition (spec 4, 5.5, 6)."""
