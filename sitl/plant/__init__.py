"""The simulated vehicle (pure physics): its own airframe description, the rigid-body and
rotor dynamics, the disturbances, a deck to land on (and a touchdown on it scored from the
truth, `deck_metrics`), and the vehicle object the simulators step."""
