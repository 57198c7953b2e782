"""The short text summary `companion review` prints (and puts at the top of the report)."""

from __future__ import annotations

import math

import numpy as np

from companion.flight.metrics import RECOVERY_BOUND_M
from companion.review.views import FlightView


def _ms(x: float) -> str:
    return f"{1e3 * x:.0f} ms"


def summary_lines(v: FlightView, m: dict) -> list[str]:
    """A few lines: what flew, how well it tracked, the failure, timing, link, what is missing."""
    f = v.flight
    meta = f.flight
    who = " / ".join(x for x in (meta.get("vehicle"), meta.get("scenario")) if x)
    extra = ", ".join(x for x in (meta.get("epoch") and f"{meta['epoch']} epoch", meta.get("runner"),
                                  "seed " + meta["seed"] if "seed" in meta else None) if x)
    lines = [f"{f.path.name}  {who}" + (f"  ({extra})" if extra else "")]
    if f.cut_off:
        lines.append(f"  CUT OFF        {f.cut_off}; {f.bytes_unread} bytes unreadable; reviewed the complete chunks "
                     f"(companion log recover {f.path.name} -o FIXED.mcap)")
    if m.get("ticks"):
        rate = f" @ {1 / v.tracking.period_s:.0f} Hz" if v.tracking and v.tracking.period_s > 0 else ""
        crash = f"   CRASHED at {m['crash_time_s']:.2f} s" if m.get("crashed") else ""
        lines.append(f"  flown          {m['duration_s']:.1f} s, {m['ticks']} ticks{rate}{crash}")
        lines.append(f"  position error {100 * m['position_rms_m']:.1f} cm RMS, {100 * m['position_max_m']:.1f} cm max "
                     f"(3-D, {v.scoring[1]}; from {v.tracking.position_source})")
        lines.append(f"  attitude error {math.degrees(m['attitude_rms_rad']):.2f} deg RMS (from {v.tracking.attitude_source})")
    else:
        lines.append("  tracking       not computable (needs position and attitude with their /reference)")
    tl = v.timeline
    if tl is not None:
        parts = []
        if tl.injected_at is not None:
            parts.append(f"rotor {tl.injected_rotor} failed at {tl.injected_at:.2f} s")
        if m.get("failure_detected_at_s") is not None:
            d = m.get("detection_delay_s")
            parts.append(f"detected at {m['failure_detected_at_s']:.2f} s" + (f" (+{_ms(d)})" if d is not None else ""))
        elif tl.injected_at is not None:
            parts.append("not detected" if tl.detector_logged else "detection not logged (no /detector, no detection events)")
        if m.get("isolated_rotor") is not None:
            d = m.get("isolation_delay_s")
            parts.append(f"rotor {m['isolated_rotor']} isolated" + (f" (+{_ms(d)})" if d is not None else ""))
        if m.get("max_deviation_after_failure_m") is not None:
            parts.append(f"max deviation {m['max_deviation_after_failure_m']:.2f} m")
        if m.get("recovered"):
            rt = m.get("recovery_time_s")
            parts.append(f"recovered: never {RECOVERY_BOUND_M:g} m off" if not rt else
                         f"recovered: within {RECOVERY_BOUND_M:g} m {rt:.1f} s after the failure")
        elif tl.injected_at is not None and "recovered" in m:
            parts.append("not recovered")
        if m.get("false_alarms"):
            parts.append(f"{m['false_alarms']} false alarm(s)")
        if m.get("baseline_detected_rotor") is not None:
            parts.append(f"EKF baseline declared rotor {m['baseline_detected_rotor']} at {m['baseline_detected_at_s']:.2f} s"
                         + (" (a false alarm)" if m.get("baseline_false_alarms") else ""))
        if not parts:
            parts = ["no failure, no detection"]
        lines.append("  failure        " + "; ".join(parts[:3]))
        if parts[3:]:
            lines.append("                 " + "; ".join(parts[3:]))
    timing = v.get("/timing")
    if timing is not None and timing.has("period_s"):
        per = timing.num("period_s") * 1e3
        txt = f"period {np.nanmedian(per):.2f} ms median, {np.nanpercentile(per, 99):.2f} ms p99"
        if timing.has("latency_s"):
            lat = timing.num("latency_s") * 1e3
            txt += f"; latency {np.nanmedian(lat):.2f} ms median, {np.nanpercentile(lat, 99):.2f} ms p99"
        if timing.has("overrun"):
            txt += f"; {int(timing.flag('overrun').sum())} overruns"
        lines.append(f"  timing         {txt}")
    if m.get("link_rx_msgs") is not None:
        link = v.get("/link")
        dropped = int(link.num("rx_dropped")[-1]) if link is not None and link.has("rx_dropped") else None
        parts = [f"{m['link_rx_msgs']} msgs received"]
        for value, what in ((m.get("link_rx_errors"), "errors"), (dropped, "dropped"),
                            (m.get("commands_sent"), "commands sent"), (m.get("watchdog_events"), "watchdog events")):
            if value is not None:
                parts.append(f"{value} {what}")
        lines.append("  link           " + ", ".join(parts))
    if v.events:
        kinds: dict[str, int] = {}
        for _, k, _ in v.events:
            kinds[k] = kinds.get(k, 0) + 1
        lines.append("  events         " + ", ".join(f"{k} x{n}" if n > 1 else k for k, n in kinds.items()))
    expected = ("/truth", "/detector", "/timing", "/link", "/bridge_status", "/mission", "/event", "/log")
    absent = [t for t in expected if f.get(t) is None]
    if absent:
        lines.append("  not in log     " + ", ".join(absent))
    return lines

