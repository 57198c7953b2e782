"""The physics the controller believes (pure): rotation, rigid-body dynamics, mixer, rotor force, ESC model and map (spec 1-3)."""
