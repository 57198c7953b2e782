"""The physics the controller believes (pure): rotation, rigid-body dynamics, mixer, rotor force, ESC model and map (docs/equations.md §1-3)."""
