"""The emulated PX4 flight controller (pure logic): arming, modes, failsafes, telemetry
streams, its own estimator and position controller."""
