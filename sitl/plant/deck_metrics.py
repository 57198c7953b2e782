"""Touchdown on a deck, scored from the plant's truth (never from the companion's belief).

`landed_on_deck`: the vehicle's first contact with the deck happened, it never touched the
ground, and at the end it stands on the deck. The touchdown figures are the plant's at the
first contact (`sitl.plant.vehicle.SimulatedVehicle.deck_touchdown`): horizontal offset of
the centre of mass from the deck's centre, vertical and horizontal speed relative to the
deck, tilt. `deck_ok` applies the issue's limits (`companion.review.metrics.DECK_LIMITS`).
"""

from __future__ import annotations

from companion.review.metrics import deck_verdict
from sitl.plant.vehicle import SimulatedVehicle


def deck_metrics(plant: SimulatedVehicle, session=None) -> dict:
    """The deck keys of `companion sim --metrics` for a flight over a deck. `session`: the
    companion's flight session, for the landing manoeuvre's rejected-sample count."""
    touch = plant.deck_touchdown()
    on_ground = plant.touchdown_speed is not None
    landed = touch is not None and plant.on_deck and not on_ground
    out = {
        "landed_on_deck": landed,
        "touched_ground": on_ground,
        "touchdown_offset_m": touch["offset_m"] if touch else None,
        "touchdown_speed_m_s": touch["speed_m_s"] if touch else plant.touchdown_speed,
        "touchdown_horizontal_speed_m_s": touch["horizontal_speed_m_s"] if touch else None,
        "touchdown_tilt_deg": touch["tilt_deg"] if touch else None,
        "deck_touchdown_time_s": touch["time_s"] if touch else None,
    }
    out["deck_ok"] = deck_verdict(out)
    landing = getattr(session, "landing", None)
    if landing is not None:
        out["target_samples_rejected"] = landing.rejected_samples
        out["landing_phases"] = [[round(tau, 3), phase] for tau, phase in landing.history]
    return out
