"""Extended high-gain observers and their discretisation (spec 5)."""
