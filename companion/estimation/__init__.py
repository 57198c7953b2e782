"""Extended high-gain observers and their discretisation (docs/equations.md §5)."""
