"""Rotor-failure detection, isolation and reconfiguration, and the EKF baseline (spec 7)."""
