"""The emulated flight controller's ports to the companion: MAVLink, PX4's uXRCE-DDS
topics, both at once, a serial line without hardware (a PTY pair), and the mocap stream
relayed onto the MAVLink link."""
