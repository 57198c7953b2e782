"""PX4's uXRCE-DDS interface: the px4_msgs types per release (`px4_msgs`) and the process's
participant with the QoS PX4 uses (`participant`). The companion's flight-controller link over
them is `companion.links.fc.dds`. Needs Eclipse Cyclone DDS's Python binding
(`pip install 'ehgo-companion[dds]'`); the rest of the companion does not.
"""

from __future__ import annotations


def require_cyclonedds() -> None:
    """Raise a clear error when the optional DDS binding is missing."""
    try:
        import cyclonedds  # noqa: F401
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ImportError(
            "the DDS link needs Eclipse Cyclone DDS's Python binding: pip install 'ehgo-companion[dds]' "
            "(on a Raspberry Pi see docs/deploy-pi.md: there is no aarch64 wheel)") from e
