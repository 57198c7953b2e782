"""Measuring the pre-flight facts over PX4's uXRCE-DDS interface (`companion doctor --fc dds[:D]`).

`gather(...)` joins the DDS domain as the flight's link does (`companion.links.dds`: the same
participant, types and QoS) and opens the mocap input, then for `window_s` seconds watches:

- `vehicle_status` of the release the companion's messages are for: the link is up, PX4's
  arming state; the status topic of every other supported release too, so that a PX4 of
  another release is named (the topic names carry the message versions);
- `vehicle_attitude`: each sample's `timestamp_sample` against its arrival, giving the rate,
  the arrival jitter, the FC clock rate and the clock offset (the arrival floor, as the
  runtime estimates it; with UXRCE_DDS_SYNCT = 1 PX4 stamps in the agent's clock);
- mocap frames released at attitude samples, and their age, as the runtime does.

PX4 has no parameter topics on DDS and no version message: with `attitude_conn` (a MAVLink
link to the same PX4, as `companion run --attitude` uses) those facts, and the attitude the
ticks would come from, are measured there (`companion.preflight.mavlink_facts`), and the DDS
side adds the link, release and arming facts. Nothing here judges: `companion.preflight.checks` does.
"""

from __future__ import annotations

import time

import numpy as np

from companion.links.dds import px4_msgs as msgs
from companion.links.dds.participant import QOS_QUEUE, Inbox, delete_participant, participant
from companion.links.mocap_input import MocapInput
from companion.preflight import mavlink_facts
from companion.preflight.checks import Facts

STATUS_WAIT_S = 3.0  # discovery on loopback takes a fraction of this
SETTLE_S = 0.25


def gather(domain: int, mocap: str | None, *, release: str, rate_hz: float, window_s: float = 2.0,
           attitude_conn: str | None = None, param_names: list[str] | None = None,
           target_body: int | None = None) -> Facts:
    """Measure the facts (see the module docstring). `mocap`: HOST:PORT to receive datagrams
    on (None: over `attitude_conn`'s MAVLink); `release`: the PX4 release of the companion's
    messages; `target_body`: a deck's mocap body to measure too."""
    rel = msgs.release(release)
    if attitude_conn is not None:
        facts = mavlink_facts.gather(attitude_conn, mocap, rate_hz=rate_hz, window_s=window_s,
                                     param_names=param_names, target_body=target_body)
        if facts.link_error or facts.mocap_error:
            return facts
        facts.link = f"dds:{domain} + attitude from MAVLink {attitude_conn}"
        facts.link_kind = "dds+mavlink"
    else:
        facts = Facts(link=f"dds:{domain}", link_kind="dds", mocap_source=mocap or "", window_s=window_s,
                      params_note="PX4 has no parameter topics on DDS", target_body=target_body)
    try:
        dp = participant(domain)
    except Exception as exc:  # a domain out of range, no network interface
        facts.link_error = str(exc)
        return facts
    inbox = Inbox(dp)
    statuses: dict[str, tuple[float, int]] = {}  # release -> (arrival, arming_state)
    attitude: list[tuple[float, float]] = []  # (sample time s, arrival s)
    for other in msgs.RELEASES.values():
        topic = other.topic("vehicle_status", "out")
        if other is rel or topic != rel.topic("vehicle_status", "out"):
            inbox.subscribe(topic, other.types["VehicleStatus"],
                            lambda s, t, name=other.name: statuses.__setitem__(name, (t, s.arming_state)))
    mocap_input = None
    if attitude_conn is None:
        try:
            mocap_input = MocapInput(mocap, target_body)
        except OSError as exc:
            facts.mocap_error = exc.strerror or str(exc)
            inbox.close()
            return facts
        ages: list[float] = []
        target_ages: list[float] = []

        def on_attitude(s, arrival: float) -> None:
            t = s.timestamp_sample * 1e-6
            mocap_input.poll()
            mocap_input.note_attitude(t, arrival)
            if measuring:
                attitude.append((t, arrival))
                if mocap_input.newest is not None:
                    ages.append(mocap_input.age(t))
                if mocap_input.target is not None and mocap_input.target.newest is not None:
                    target_ages.append(mocap_input.target.age_on(mocap_input.clock, t))

        # queued: every sample counts for the rate (kept last, two arriving before a drain count as one)
        inbox.subscribe(rel.topic("vehicle_attitude", "out"), rel.types["VehicleAttitude"], on_attitude, QOS_QUEUE)
    measuring = False
    try:
        deadline = time.monotonic() + STATUS_WAIT_S
        while not statuses and time.monotonic() < deadline:
            inbox.wait(0.05)
            inbox.drain()
        if not statuses:
            return facts
        _pump(inbox, SETTLE_S)
        measuring = True
        rx0 = mocap_input.stats.rx if mocap_input is not None else 0
        target = mocap_input.target if mocap_input is not None else None
        target_rx0 = target.stats.rx if target is not None else 0
        start = time.monotonic()
        _pump(inbox, window_s)
        measuring = False
        if mocap_input is not None:
            mocap_input.poll()
            facts.window_s = time.monotonic() - start
            facts.mocap_rate_hz = (mocap_input.stats.rx - rx0) / facts.window_s
            if ages:
                facts.mocap_age_ms = float(1e3 * np.percentile(ages, 95))
            if target is not None:
                facts.target_rate_hz = (target.stats.rx - target_rx0) / facts.window_s
                if target_ages:
                    facts.target_age_ms = float(1e3 * np.percentile(target_ages, 95))
    finally:
        inbox.close()
        delete_participant(dp)
        if mocap_input is not None:
            mocap_input.close()
    own = statuses.get(rel.name)
    facts.heartbeat = own is not None
    facts.autopilot = 12  # PX4's topics: only PX4 publishes them
    facts.armed = own is not None and own[1] == msgs.ARMING_STATE_ARMED
    facts.other_release = "" if own is not None else next(iter(statuses))
    facts.status_topic = rel.topic("vehicle_status", "out") if own is not None else \
        msgs.RELEASES[facts.other_release].topic("vehicle_status", "out")
    if attitude_conn is None:
        mavlink_facts.attitude_facts(facts, attitude, "vehicle_attitude")
    return facts


def _pump(inbox: Inbox, seconds: float) -> None:
    end = time.monotonic() + seconds
    while (now := time.monotonic()) < end:
        inbox.wait(min(0.02, end - now))
        inbox.drain()
