"""What the simulated world's sensors report: the measurement models (noise on position,
attitude, body rates) and the motion-capture stream built on them."""
