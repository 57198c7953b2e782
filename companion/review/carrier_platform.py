"""`companion review` of a carrier-platform flight (docs/equations.md §10): its channels, metrics and summary.

A log whose `flight` metadata says `vehicle_kind = carrier-platform` (written by
`sitl.carrier_platform.log`) is reviewed with these instead of the multirotor's:

- the log's `/carrier_platform/*` channels (truth pose, reference, commands, estimates)
  matched on their tick times (`CarrierSeries`), and the vehicle file's input limits;
- metrics: `companion.flight.carrier_platform_metrics`, the simulator's definitions, on them;
- the summary lines; the report's sections are `companion.review.sections.carrier_platform`.

Frames: vertical plane, y up, angles counter-clockwise from the vertical (beta) and the
horizontal (alpha); q1 = [xP, yP, alpha] (m, m, rad).
"""

from __future__ import annotations

import math

import numpy as np

from companion.flight.carrier_platform_metrics import SETTLE_S, carrier_platform_metrics
from companion.review.metrics import match
from companion.review.reader import Channel, FlightData
from companion.review.views import FlightView

KIND = "carrier-platform"
TOPICS = ("/carrier_platform/truth", "/carrier_platform/reference", "/carrier_platform/command",
          "/carrier_platform/estimate", "/carrier_platform/measurement")
ANIMATION_FPS = 25.0
POSE_NAMES = ("xP (m)", "yP (m)", "alpha (deg)")


def is_carrier_platform(flight: FlightData) -> bool:
    return flight.flight.get("vehicle_kind") == KIND


def input_limits(flight: FlightData) -> tuple[float, float, float, float]:
    try:
        a, b, c, d = (float(x) for x in flight.flight["limits"].split(","))
        return a, b, c, d
    except (KeyError, ValueError):
        return 0.0, math.inf, math.inf, math.inf


class CarrierSeries:
    """The channels of one flight matched on their tick times."""

    def __init__(self, flight: FlightData) -> None:
        truth, ref, cmd, est = (flight.get(t) for t in TOPICS[:4])
        self.ok = truth is not None and ref is not None and cmd is not None
        if not self.ok:
            return
        chans: list[Channel] = [truth, ref, cmd] + ([est] if est is not None else [])
        _, idx = match(*(c.t for c in chans))
        it, ir, ic = idx[:3]
        self.t = truth.t[it]
        self.q = truth.num("q")[it]
        self.beta = truth.num("beta")[it]
        self.carrier = truth.num("carrier_position")[it]
        self.sigma_true = truth.num("sigma")[it]
        self.u_delivered = truth.num("u_delivered")[it] if truth.has("u_delivered") else None
        self.q_ref = ref.num("q")[ir]
        self.beta_c = ref.num("beta_c")[ir]
        self.u = cmd.num("u")[ic]
        self.u_demand = cmd.num("u_demand")[ic]
        self.sigma_hat = None
        if est is not None:
            ie = idx[3]
            self.sigma_hat = np.column_stack((est.num("sigma_q")[ie], est.num("sigma_beta")[ie]))


def review_metrics(flight: FlightData) -> dict:
    s = CarrierSeries(flight)
    if not s.ok:
        return {"ticks": 0}
    m = carrier_platform_metrics(s.t, s.q, s.q_ref, s.u, s.u_demand, input_limits(flight), s.sigma_hat, s.sigma_true,
                                 lost=any(k == "stopped" for k in _event_kinds(flight)))
    m.update({"scenario": flight.flight.get("scenario"), "vehicle": flight.flight.get("vehicle"),
              "seed": flight.flight.get("seed"), "zero_estimates": flight.flight.get("zero_estimates") == "True"})
    return m


def _event_kinds(flight: FlightData) -> list[str]:
    ev = flight.get("/event")
    if ev is None or "kind" not in ev.columns:
        return []
    return [str(k) for k in ev.columns["kind"]]


def summary_lines(v: FlightView, m: dict) -> list[str]:
    f = v.flight
    meta = f.flight
    lines = [f"{f.path.name}  {meta.get('vehicle', '?')} / {meta.get('scenario', '?')}  (carrier-platform, "
             f"{meta.get('runner', '')}, seed {meta.get('seed', '?')})" + ("  EHGO estimates zeroed" if m.get("zero_estimates") else "")]
    if not m.get("ticks"):
        lines.append("  tracking       not computable (needs /carrier_platform/truth, /reference and /command)")
        return lines
    lost = "   LOST CONTROL" if m.get("lost_control") else ""
    lines.append(f"  flown          {m['duration_s']:.1f} s, {m['ticks']} ticks{lost}")
    lines.append(f"  platform       position {100 * m['position_rms_m']:.2f} cm RMS ({100 * m['position_max_m']:.2f} max), "
                 f"angle {m['angle_rms_deg']:.3f} deg RMS ({m['angle_max_deg']:.3f} max), after {SETTLE_S:g} s")
    lines.append(f"  input peaks    u1 {m['u1_peak_n']:.1f} N, u2 {m['u2_peak_nm']:.2f} N m, u3 {m['u3_peak_n']:.2f} N; "
                 + ("within limits" if m["inputs_within_limits"] else f"demand over a limit in {m['demand_over_limits_ticks']} ticks"))
    if m.get("sigma_q_error_rms") is not None:
        lines.append(f"  disturbance    sigma_q^ error {m['sigma_q_error_rms']:.3f} RMS")
    return lines
