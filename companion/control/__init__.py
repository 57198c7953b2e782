"""Control laws, allocation and the per-tick composition (docs/equations.md §4, §5.5, §6)."""
