"""I/O to the outside: byte transports, the MAVLink link, motion-capture input."""
