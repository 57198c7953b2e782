"""The flight-controller link the companion flies through: one module per implementation."""
