"""Rotor-failure detection, isolation and reconfiguration, and the EKF baseline (docs/equations.md §7)."""
