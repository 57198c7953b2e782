"""Flight metrics from a log alone: the simulator's keys, by the simulator's definitions.

`review_metrics(flight)` calls `companion.flight.metrics.tracking_metrics` and
`failure_metrics` (the functions `sitl.inprocess.simulate` calls) on what the log holds,
so a real flight gets the same numbers a simulated one does:
- position: `/truth` when the log has it (simulation), else `/measurement`;
  reference position: `/reference`;
- attitude (Euler): `/truth` else `/measurement`; attitude reference: `/reference` euler;
- tilt: from the true quaternion, else from the measured roll and pitch;
- samples are matched by their `t` (the control-tick time, to the nanosecond);
- a mission (its `/mission` phases include "takeoff") is scored over its track phase;
- failure: the `rotor_failure_injected` event (else the first `/truth` failed_rotor);
  detection, isolation, the seed's argmin, the EKF baseline: the `failure_detected`,
  `rotor_isolated`, `baseline_failure_declared` events (else `/detector`).
Times (`crash_time_s`, `failure_detected_at_s`, ...) are on the log's clock (simulation
time, or the flight controller's boot clock); on the Unix epoch, seconds since the first
tick.

Failure keys appear when the failure detector ran (a `/detector` channel, detection
events, or the attached mission file says so), baseline keys when the EKF baseline ran,
mission keys (`landed`, `touchdown_speed_m_s`) for a mission, link keys when the log has
`/link`; deck keys (`deck_metrics_from_log`, limits `DECK_LIMITS`) for a flight over a deck.

The figures the report's sections print beside these keys (detection latency, estimate
errors, recovery, attitude-recovery and timing figures, channel rates) are computed here
too: the sections (`companion.review.sections`) take them and only draw and format.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.fault.detector import DetectorConfig, armed_at
from companion.flight.attitude_metrics import geometric_metrics
from companion.flight.plan import Phase
from companion.flight.metrics import CRASH_TILT_RAD, SETTLE_S, failure_metrics, score_touchdown, tracking_metrics
from companion.review.reader import Channel, FlightData

TRACKING_KEYS = ("position_rms_m", "position_max_m", "attitude_rms_rad", "crashed", "crash_time_s", "duration_s", "ticks")
LINK_KEYS = {"link_rx_msgs": "rx_msgs", "link_rx_errors": "rx_errors", "commands_sent": "commands_sent",
             "watchdog_events": "watchdog_events"}


def ns(t: np.ndarray) -> np.ndarray:
    """Sample times (s) -> integer nanoseconds, the key samples are matched on."""
    return np.round(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


def match(*times: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The sample times common to all arrays, and each array's indices of them."""
    keys = [ns(t) for t in times]
    common = keys[0]
    for k in keys[1:]:
        common = np.intersect1d(common, k)
    idx = []
    for k in keys:
        order = np.argsort(k, kind="stable")
        pos = np.searchsorted(k[order], common)
        idx.append(order[pos])
    return common, idx


def tilt_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Angle between body z and NED z (rad) for quaternions w, x, y, z (n, 4)."""
    c = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    return np.arccos(np.clip(c, -1.0, 1.0))


def tilt_from_euler(e: np.ndarray) -> np.ndarray:
    """Tilt (rad) from Z-Y-X roll and pitch."""
    return np.arccos(np.clip(np.cos(e[:, 0]) * np.cos(e[:, 1]), -1.0, 1.0))


def _usable(ch: Channel | None, name: str, width: int) -> bool:
    if ch is None or not ch.has(name):
        return False
    col = ch.columns[name]
    return col.dtype != object and col.ndim == 2 and col.shape[1] >= width


@dataclass
class Tracking:
    """The tick-matched series the tracking metrics are computed on."""

    t: np.ndarray  # s, on the metrics clock (see module doc)
    position: np.ndarray
    position_ref: np.ndarray
    euler: np.ndarray
    euler_ref: np.ndarray
    tilt: np.ndarray
    position_source: str
    attitude_source: str
    period_s: float
    yaw_ref: np.ndarray | None = None  # the trajectory's yaw reference (/reference yaw), rad

    @property
    def error(self) -> np.ndarray:
        return np.linalg.norm(self.position - self.position_ref, axis=1)


def time_origin(flight: FlightData) -> float:
    """Seconds subtracted from log times: 0 on the simulation and flight-controller
    clocks, the first tick on the Unix epoch (or when the log does not say)."""
    if flight.epoch in ("sim", "fc-boot"):
        return 0.0
    firsts = [float(ch.t[0]) for topic, ch in flight.channels.items() if len(ch) and topic in
              ("/measurement", "/reference", "/command", "/truth")]
    if not firsts:
        firsts = [float(ch.t[0]) for ch in flight.channels.values() if len(ch)]
    return min(firsts) if firsts else 0.0


def tracking(flight: FlightData) -> Tracking | None:
    """Tick-matched position/attitude and their references, or None if the log lacks them."""
    truth, meas, ref = flight.get("/truth"), flight.get("/measurement"), flight.get("/reference")
    pos_ch = truth if _usable(truth, "position", 3) else meas if _usable(meas, "position", 3) else None
    att_ch = truth if _usable(truth, "euler", 3) else meas if _usable(meas, "euler", 3) else None
    if pos_ch is None or att_ch is None or not _usable(ref, "position", 3) or not _usable(ref, "euler", 3):
        return None
    tilt_ch = truth if _usable(truth, "quaternion", 4) else None
    chans = [pos_ch, ref, att_ch] + ([tilt_ch] if tilt_ch is not None and tilt_ch is not pos_ch else [])
    unique = list({id(c): c for c in chans}.values())
    common, idx = match(*[c.t for c in unique])
    at = {id(c): i for c, i in zip(unique, idx)}
    if len(common) == 0:
        return None
    euler = att_ch.num("euler")[at[id(att_ch)], :3]
    tilt = tilt_from_quaternion(tilt_ch.num("quaternion")[at[id(tilt_ch)], :4]) if tilt_ch is not None else tilt_from_euler(euler)
    t = common * 1e-9 - time_origin(flight)
    rate = flight.flight.get("control_rate_hz")
    try:
        period = 1.0 / float(rate)
    except (TypeError, ValueError, ZeroDivisionError):
        period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return Tracking(
        t=t, position=pos_ch.num("position")[at[id(pos_ch)], :3], position_ref=ref.num("position")[at[id(ref)], :3],
        euler=euler, euler_ref=ref.num("euler")[at[id(ref)], :3], tilt=tilt,
        yaw_ref=ref.num("yaw")[at[id(ref)]] if ref.has("yaw") else None,
        position_source=pos_ch.topic, attitude_source=att_ch.topic, period_s=period,
    )


@dataclass
class FailureTimeline:
    """When the failure happened and what the detector did (times on the metrics clock)."""

    injected_at: float | None
    injected_rotor: int | None
    detections: list[float]
    isolations: list[tuple[float, int]]
    detector_logged: bool = True  # a /detector channel or detection events are in the log


def events(flight: FlightData) -> list[tuple[float, str, dict]]:
    """(time on the metrics clock, kind, detail) of every `/event`, in time order."""
    ch = flight.get("/event")
    if ch is None:
        return []
    t0 = time_origin(flight)
    kinds, details = ch.text("kind"), ch.text("detail")
    return [(float(t) - t0, str(k), d if isinstance(d, dict) else {}) for t, k, d in zip(ch.t, kinds, details)]


def _rising(t: np.ndarray, flag: np.ndarray) -> list[float]:
    f = np.asarray(flag, bool)
    edges = np.flatnonzero(f & ~np.concatenate([[False], f[:-1]]))
    return [float(t[i]) for i in edges]


def failure_timeline(flight: FlightData) -> FailureTimeline | None:
    """None when the log has neither a detector nor failure events nor a failed rotor."""
    ev = events(flight)
    t0 = time_origin(flight)
    det, truth = flight.get("/detector"), flight.get("/truth")
    injected = [(t, d) for t, k, d in ev if k == "rotor_failure_injected"]
    detected = [t for t, k, _ in ev if k == "failure_detected"]
    isolated = [(t, d) for t, k, d in ev if k == "rotor_isolated"]
    failed_truth = None
    if truth is not None and truth.has("failed_rotor"):
        fr = np.nan_to_num(truth.num("failed_rotor"))
        if (fr > 0).any():
            i = int(np.argmax(fr > 0))
            failed_truth = (float(truth.t[i]) - t0, int(fr[i]))
    if det is None and not injected and not detected and not isolated and failed_truth is None:
        return None
    if injected:
        at, d = injected[0]
        rotor = _int(d.get("rotor"))
    elif failed_truth is not None:
        at, rotor = failed_truth
    else:
        at, rotor = None, None
    if not detected and det is not None and det.has("detected"):
        detected = _rising(det.t - t0, det.flag("detected"))
    isolations = [(t, _int(d.get("rotor"))) for t, d in isolated]
    if not isolations and det is not None and det.has("isolated_rotor"):
        iso = np.nan_to_num(det.num("isolated_rotor"))
        isolations = [(t, int(iso[i])) for t, i in zip(_rising(det.t - t0, iso > 0), np.flatnonzero(
            (iso > 0) & ~np.concatenate([[False], iso[:-1] > 0])))]
    logged = det is not None or bool(detected) or bool(isolated)
    return FailureTimeline(at, rotor, detected, isolations, logged)


def _int(v) -> int | None:
    try:
        return int(v)
    except (TypeError, ValueError):
        return None



def attached_mission(flight: FlightData):
    """The mission file attached to the log, parsed (None if absent or unreadable)."""
    from companion.config.mission import MISSION_DIR, parse_mission
    from companion.config.validated_toml import with_base

    name = flight.flight.get("mission")
    candidates = sorted(flight.attachments, key=lambda a: (not a.name.startswith("mission/"), Path(a.name).stem != name))
    for a in candidates:
        if not a.name.endswith(".toml"):
            continue
        try:
            data = tomllib.loads(a.data.decode("utf-8"))
            if "trajectory" not in data and "extends" not in data:
                continue
            return parse_mission(with_base(data, MISSION_DIR / Path(a.name).name, MISSION_DIR, "mission"), source=a.name)
        except Exception:  # a vehicle or scenario file, or a mission of another version
            continue
    return None


def phases(flight: FlightData) -> list[tuple[float, str]]:
    """(time on the metrics clock, phase) of every `/mission` message, in flight order (`flight_order`)."""
    ch = flight.get("/mission")
    if ch is None:
        return []
    t0 = time_origin(flight)
    return flight_order([(float(t) - t0, str(p)) for t, p in zip(ch.t, ch.text("phase"))])


PRE_CONTROL_PHASES = ("preflight", "arming", "entering_control")
_PHASE_RANK = {p.value: i for i, p in enumerate(Phase)}


def flight_order(ph: list[tuple[float, str]]) -> list[tuple[float, str]]:
    """Phase records in the order they were flown, whatever order they were written or
    merged in: by time, a phase before control (preflight, arming, entering_control) no
    later than the first phase in control, and at equal times in `Phase`'s order. Before
    control the companion stamps a phase on the flight controller's clock extrapolated
    on the wall clock; in real time that can run a few ms past the sample control starts
    on, which put "entering_control" after "track" of a flight that starts in the air and
    left its track phase a few ms long: not scored (issue 29). In lockstep both share
    one instant and only the records' order told them apart."""
    control = [t for t, p in ph if p not in PRE_CONTROL_PHASES]
    start = min(control) if control else math.inf
    keyed = [(min(t, start) if p in PRE_CONTROL_PHASES else t, _PHASE_RANK.get(p, len(_PHASE_RANK)), p) for t, p in ph]
    return [(t, p) for t, _, p in sorted(keyed)]


def scored_samples(ph: list[tuple[float, str]], t: np.ndarray) -> tuple[np.ndarray, str]:
    """The samples at times `t` whose tracking errors count, and that window in words: the
    track phase, without the first SETTLE_S of the flight (the start-up transient of a
    flight that starts in the air; `companion.flight.session.mission_metrics_mask`). A log
    without phases (a bare simulator's) is scored after its first SETTLE_S."""
    if not len(t):
        return np.zeros(0, bool), "over the track phase"
    settled = t >= t[0] + SETTLE_S - 1e-9
    if not ph:
        return settled, f"after the first {SETTLE_S:g} s"
    start = next((i for i, (_, p) in enumerate(ph) if p == "track"), None)
    if start is None:
        return np.zeros(len(t), bool), "over the track phase (this flight has none)"
    end = ph[start + 1][0] if start + 1 < len(ph) else math.inf
    return settled & (t >= ph[start][0] - 1e-9) & (t < end - 1e-9), "over the track phase"


def _first_event(ev: list[tuple[float, str, dict]], kind: str) -> tuple[float, dict] | None:
    return next(((t, d) for t, k, d in ev if k == kind), None)


def _companion_logged(flight: FlightData) -> bool:
    """The log holds the companion's own channels (not only a simulator's or the SITL's)."""
    return flight.get("/command") is not None or flight.get("/measurement") is not None


def _detector_ran(flight: FlightData, ev, mission) -> bool:
    if flight.get("/detector") is not None or any(k in ("failure_detected", "rotor_isolated") for _, k, _ in ev):
        return True
    return bool(_companion_logged(flight) and mission is not None and mission.failure.detection)


def _baseline_ran(flight: FlightData, ev, mission) -> bool:
    if any(k == "baseline_failure_declared" for _, k, _ in ev):
        return True
    det = flight.get("/detector")
    if det is not None and det.has("health") and det.columns["health"].ndim == 2 and det.columns["health"].shape[1] > 0:
        return True
    return bool(_companion_logged(flight) and mission is not None and mission.failure.baseline)


def lyapunov_exceeded_at(flight: FlightData, detected_at: float | None) -> float | None:
    """The first armed tick with the Lyapunov statistic over its threshold, up to the
    detection (the detector's `lyapunov_detected_at`), from `/detector`."""
    det = flight.get("/detector")
    if det is None or not det.has("lyapunov") or not det.has("lyapunov_threshold"):
        return None
    t = det.t - time_origin(flight)
    cmd = flight.get("/command")  # control began with the first command
    began = float(cmd.t[0]) - time_origin(flight) if cmd is not None and len(cmd) else float(t[0])
    armed = t - began >= armed_at(float(t[0]) - began, DetectorConfig().arming_s) - 1e-9
    over = armed & (det.num("lyapunov") > det.num("lyapunov_threshold"))
    if detected_at is not None:
        over &= t <= detected_at + 1e-9
    return float(t[np.argmax(over)]) if over.any() else None


def _landed(ph: list[tuple[float, str]], ev, tr: Tracking | None) -> bool:
    """The mission ended by disarming on the ground (phase "done", or "landed" held for
    the idle time before disarm)."""
    from companion.flight.session import IDLE_BEFORE_DISARM_S

    if any(p == "done" for _, p in ph):
        return True
    if not ph or ph[-1][1] != "landed" or any(k in ("crash", "stopped") for _, k, _ in ev) or tr is None:
        return False
    return float(tr.t[-1]) - ph[-1][0] >= IDLE_BEFORE_DISARM_S - 1e-6


def touchdown_speed(flight: FlightData, ev) -> float | None:
    """The vertical speed at touchdown: the `touchdown` event's, else (approximately) the
    true vertical speed on the last tick before the vehicle reached the ground."""
    hit = _first_event(ev, "touchdown")
    if hit is not None and _float(hit[1].get("speed_m_s")) is not None:
        return _float(hit[1]["speed_m_s"])
    truth = flight.get("/truth")
    if truth is None or not truth.has("position") or not truth.has("velocity"):
        return None
    z, vz = truth.num("position")[:, 2], truth.num("velocity")[:, 2]
    airborne = np.flatnonzero(z < -0.05)
    if len(airborne) == 0:
        return None
    after = np.flatnonzero((np.arange(len(z)) > airborne[0]) & (z >= -1e-3))
    if len(after) == 0:
        return None
    k = after[0] - 1  # the last tick in the air: carry its speed and deceleration to the ground
    v = float(vz[k])
    if k >= 1 and v > 0:
        dt = float(truth.t[k] - truth.t[k - 1])
        a = (v - float(vz[k - 1])) / dt if dt > 0 else 0.0
        gap = -float(z[k])  # m above the ground
        tau = gap / v
        if abs(a) > 1e-9 and v * v + 2 * a * gap > 0:
            tau = (-v + math.sqrt(v * v + 2 * a * gap)) / a
        v = v + a * min(max(tau, 0.0), dt)
    return max(v, 0.0)


def _float(v) -> float | None:
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def review_metrics(flight: FlightData) -> dict:
    """The metrics `sitl.inprocess.simulate` reports, computed from the log (plus link keys
    when the log has `/link`). Tracking keys are None when the log lacks position,
    attitude or reference; `wall_s` and `realtime_factor` (the simulator's own speed) are
    not in a log."""
    tr = tracking(flight)
    ev = events(flight)
    ph = phases(flight)
    mission = attached_mission(flight)
    m: dict = {}
    geo = flight.get("/attitude/geometric")
    geometric = geo is not None and geo.has("psi") and len(geo.t) > 0  # flown on SO(3): any tilt is flyable
    if tr is not None and len(tr.t):
        scored = scored_samples(ph, tr.t)[0]
        m.update(tracking_metrics(tr.t, tr.position, tr.position_ref, tr.euler, tr.euler_ref, tr.tilt,
                                  scored=scored, crash_tilt_rad=math.pi + 1.0 if geometric else CRASH_TILT_RAD))
        if geometric:
            psi = np.interp(tr.t, geo.t - time_origin(flight), geo.num("psi"))
            ground_z = mission.phases.ground_z_m if mission is not None else 0.0
            m.update(geometric_metrics(tr.t, psi, tr.position, tr.position_ref, scored, ground_z))
    else:
        m.update(dict.fromkeys(TRACKING_KEYS[:5]))
    meta = flight.flight
    for key in ("scenario", "mission", "vehicle"):
        if key in meta:
            m[key] = meta[key]
    if "seed" in meta:
        m["seed"] = _int(meta["seed"]) if _int(meta["seed"]) is not None else meta["seed"]
    if tr is not None and len(tr.t):
        span = float(tr.t[-1] - tr.t[0] + tr.period_s)
        uniform = tr.period_s > 0 and abs(span - len(tr.t) * tr.period_s) < 0.5 * tr.period_s
        m["duration_s"] = len(tr.t) * tr.period_s if uniform else span  # the simulator's ticks x T
        m["ticks"] = int(len(tr.t))
    else:
        m["duration_s"] = m["ticks"] = None
    if ph:
        m["landed"] = _landed(ph, ev, tr)
        m["touchdown_speed_m_s"] = touchdown_speed(flight, ev)
        score_touchdown(m)
    stopped = _first_event(ev, "stopped")
    if stopped is not None:
        m["stop_reason"] = stopped[1].get("reason")
    m.update(deck_landing_metrics(flight, ev, tr, mission))
    injected = _first_event(ev, "rotor_failure_injected")
    tl = failure_timeline(flight)
    failure_time = injected[0] if injected else (tl.injected_at if tl is not None else None)
    failure_rotor = _int(injected[1].get("rotor")) if injected else (tl.injected_rotor if tl is not None else None)
    if not geometric and _detector_ran(flight, ev, mission):  # (the geometric mode has no detector)
        det = _first_event(ev, "failure_detected")
        iso = _first_event(ev, "rotor_isolated")
        detected_at = det[0] if det else (tl.detections[0] if tl is not None and tl.detections else None)
        if iso:
            isolated_at, isolated_rotor = iso[0], _int(iso[1].get("rotor")) or 0
        elif tl is not None and tl.isolations:
            isolated_at, isolated_rotor = tl.isolations[0][0], tl.isolations[0][1] or 0
        else:
            isolated_at, isolated_rotor = None, 0
        if tr is not None and len(tr.t):
            m.update(failure_metrics(tr.t, tr.error, failure_time, detected_at, isolated_at, isolated_rotor,
                                     bool(m["crashed"]), position=tr.position, yaw=tr.euler[:, 2], yaw_ref=tr.yaw_ref))
        argmin = _int(det[1].get("argmin_rotor")) if det else None
        m["seed_isolated_rotor"] = argmin or None
        m["lyapunov_detected_at_s"] = lyapunov_exceeded_at(flight, detected_at)
    if _baseline_ran(flight, ev, mission):
        b = _first_event(ev, "baseline_failure_declared")
        rotor, at = (_int(b[1].get("rotor")), b[0]) if b else (None, None)
        m["baseline_detected_rotor"] = rotor or None
        m["baseline_detected_at_s"] = at
        m["baseline_false_alarms"] = int(at is not None and (failure_time is None or at < failure_time
                                                             or rotor != failure_rotor))
    link = flight.get("/link")
    if link is not None:
        for key, name in LINK_KEYS.items():
            v = link.columns.get(name)
            m[key] = int(v[-1]) if v is not None and v.dtype != object and not math.isnan(float(v[-1])) else None
    return m


def deck_landing_metrics(flight: FlightData, ev, tr: Tracking | None, mission) -> dict:
    """A landing on a moving target (mission [landing]): the deck keys (`deck_metrics_from_log`),
    and the crash rule of a landing (`companion.flight.metrics.landing_crash`, as the simulator's)."""
    from companion.flight.metrics import landing_crash

    m = deck_metrics_from_log(flight, ev)
    if mission is not None and mission.landing is not None and tr is not None and len(tr.t):
        m.update(landing_crash(tr.t, tr.error, tr.tilt))
    if m.get("touchdown_speed_m_s") is None:
        m.pop("touchdown_speed_m_s", None)  # (the ground touchdown's, when there was no deck contact)
    return m


# a landing on a moving deck (docs/deck-landing.md): the targets (`deck_ok`)
DECK_LIMITS = {"touchdown_offset_m": 0.05, "touchdown_speed_m_s": 0.3, "touchdown_tilt_deg": 5.0}


def deck_verdict(m: dict) -> bool:
    """Landed on the deck within `DECK_LIMITS`."""
    return bool(m.get("landed_on_deck") and all(m.get(k) is not None and abs(m[k]) <= v for k, v in DECK_LIMITS.items()))


def deck_metrics_from_log(flight: FlightData, ev: list[tuple[float, str, dict]]) -> dict:
    """The deck keys of `companion sim --metrics`, from a log with a deck (else {}): the
    plant's touchdown figures ride on `/deck` (in a merged two-process log the SITL's events
    are not on `/event`)."""
    deck = flight.get("/deck")
    touch = deck_touchdown(deck)
    if touch is None and deck is None:
        return {}
    on_ground = touchdown_speed(flight, ev) is not None  # the ground's touchdown event, or the truth reaching z = 0
    on_deck_at_end = bool(deck.text("on_deck")[-1]) if deck is not None and len(deck) else touch is not None
    m = {
        "landed_on_deck": touch is not None and not on_ground and on_deck_at_end,
        "touched_ground": on_ground,
        "touchdown_offset_m": touch.get("offset_m") if touch else None,
        "touchdown_speed_m_s": touch.get("speed_m_s") if touch else None,
        "touchdown_horizontal_speed_m_s": touch.get("horizontal_speed_m_s") if touch else None,
        "touchdown_tilt_deg": touch.get("tilt_deg") if touch else None,
        "deck_touchdown_time_s": touch.get("time_s") if touch else None,
    }
    m["deck_ok"] = deck_verdict(m)
    # the manoeuvre's phases and rejected samples from the companion's events, as the
    # in-process runner reports them from its session (times: the log's, not mission time)
    from companion.flight.deck_landing import LandingPhase

    kinds = {f"landing_{p.value}": p.value for p in LandingPhase}
    phases = [[round(t, 3), kinds[k]] for t, k, _ in ev if k in kinds]
    if phases:
        m["landing_phases"] = phases
        m["target_samples_rejected"] = sum(k == "landing_target_jump" for _, k, _ in ev)
    return m


def deck_touchdown(deck: Channel | None) -> dict | None:
    """The plant's figures at the first contact with the deck (the last `/deck` touchdown record), or None."""
    if deck is None or not len(deck) or not deck.has("touchdown"):
        return None
    last = deck.text("touchdown")[-1]
    return last if isinstance(last, dict) and last else None


def deck_offset_at_end_m(position: np.ndarray, deck_position: np.ndarray) -> float:
    """Horizontal distance (m) of the multirotor from the deck's centre at the last sample (NED rows)."""
    return math.hypot(*(position[-1, :2] - deck_position[-1, :2]))


# -- the figures the review's sections print (companion.review.sections) --------------

def channel_rate_hz(ch: Channel) -> float | None:
    """A channel's mean message rate (Hz) over its span; None under 10 messages or over no time."""
    if len(ch) < 10:
        return None
    span = float(ch.t[-1] - ch.t[0])
    return (len(ch) - 1) / span if span > 0 else None


def percentile(x: np.ndarray, q: float) -> float:
    """The `q` percentile of `x` ignoring NaN; NaN for no samples."""
    return float(np.nanpercentile(x, q)) if len(x) else math.nan


def tick_periods(t: np.ndarray) -> np.ndarray:
    """Tick periods (s) from sample times (s) when the log has no `/timing`."""
    return np.round(np.diff(t), 7)  # sample times are exact to well under 0.1 us


def estimate_error_rms(t: np.ndarray, estimate: np.ndarray, matched: np.ndarray, truth: np.ndarray) -> np.ndarray | None:
    """Per-axis RMS of an estimate against the truth: `estimate` (rows at times `t`, s) at the
    samples `matched` (indices) against `truth` (one row per matched sample), after the first
    `SETTLE_S` s; None when no matched sample is that late."""
    scored = t[matched] >= t[0] + SETTLE_S
    if not scored.any():
        return None
    d = estimate[matched][scored] - truth[scored]
    return np.sqrt(np.nanmean(d ** 2, axis=0))


@dataclass
class DetectionLatency:
    """The first detection at or after the failure and the first isolation (times on the
    metrics clock, s), and how long after the failure each came (s; None without one)."""

    detected_at: float | None
    detection_s: float | None
    isolated_at: float | None
    isolated_rotor: int | None
    isolation_s: float | None


def detection_latencies(tl: FailureTimeline) -> DetectionLatency:
    """Detection and isolation latency of a failure timeline (docs/fault-tolerance.md)."""
    after = [t for t in tl.detections if tl.injected_at is None or t >= tl.injected_at - 1e-9]
    detected_at = after[0] if after else None
    isolated_at, rotor = tl.isolations[0] if tl.isolations else (None, None)
    known = tl.injected_at is not None
    return DetectionLatency(detected_at, detected_at - tl.injected_at if known and detected_at is not None else None,
                            isolated_at, rotor, isolated_at - tl.injected_at if known and isolated_at is not None else None)


def recovery_figures(ch: Channel) -> dict:
    """After a rotor failure, from `/recovery`: the rotor lost (the failure mode), whether yaw
    was given up at the end (None: not logged), the largest spin rate (rad/s) and the median
    and largest thrust-direction error (deg)."""
    spin = ch.num("spin_rate_rad_s")
    err = np.degrees(ch.num("tilt_error_rad"))
    return {"rotor_lost": int(ch.num("mode")[0]), "yaw_free": bool(ch.flag("yaw_free")[-1]) if ch.has("yaw_free") else None,
            "spin_max_rad_s": float(np.max(np.abs(spin))), "tilt_error_median_deg": float(np.percentile(err, 50)),
            "tilt_error_max_deg": float(np.max(err))}


PSI_SETTLED = 0.01  # the geometric attitude error Psi counted as recovered below this


def psi_settled_after(t: np.ndarray, psi: np.ndarray) -> float | None:
    """Seconds from the first sample (times `t`, s) until the attitude error Psi
    (docs/geometric-flight.md) stays below `PSI_SETTLED` for good; None when the last sample
    is still above it."""
    above = np.flatnonzero(psi >= PSI_SETTLED)
    if len(above) and above[-1] == len(psi) - 1:
        return None
    return float((t[above[-1] + 1] if len(above) else t[0]) - t[0])
