"""The report's sections: one module per section, each a function `views -> Section` that
draws (matplotlib, Agg) and formats what `companion.review.metrics` computed, for one flight
or two overlaid (`companion.review.views`).

`build_sections(views)` returns the multirotor's sections in reading order (a carrier-platform
flight has its own: `carrier_platform.build_sections`). Each section says what is missing when
the log lacks its channels instead of disappearing. Time axes show mission phases (`/mission`)
as shaded bands and events (`/event`) as vertical lines; long series are reduced for display
(`companion.review.decimate`). Nothing here computes a metric.
"""

from __future__ import annotations

from companion.review.sections.attitude import section_attitude
from companion.review.sections.channels import section_channels
from companion.review.sections.content import Section
from companion.review.sections.deck import section_deck
from companion.review.sections.detector import section_detector
from companion.review.sections.disturbances import section_disturbances
from companion.review.sections.events import section_events
from companion.review.sections.geometric import section_geometric
from companion.review.sections.link import section_link
from companion.review.sections.recovery import section_recovery
from companion.review.sections.rotors import section_rotors
from companion.review.sections.timing import section_timing
from companion.review.sections.trajectory import section_trajectory
from companion.review.views import FlightView

SECTIONS = (section_trajectory, section_deck, section_attitude, section_disturbances, section_rotors, section_detector,
            section_recovery, section_geometric, section_timing, section_link, section_events, section_channels)


def build_sections(views: list[FlightView]) -> list[Section]:
    """Every section, in reading order."""
    return [build(views) for build in SECTIONS]
