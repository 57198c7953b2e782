"""The simulated vehicle (pure physics): its own airframe description, the rigid-body and
rotor dynamics, and the vehicle object the simulators step."""
