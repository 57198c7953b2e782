"""Pre-flight checks on measured facts: pure, whichever link measured them.

`companion doctor` gathers `Facts` (over MAVLink: `companion.preflight.mavlink_facts`; over
DDS: `companion.preflight.dds_facts`, which leaves `params` None unless a MAVLink link is
given beside it) and `host_facts`, then `run_checks` judges them against `Limits` and
the expected PX4 parameters. Each `Result` is one line; a failed one names the fix.

Units: rates Hz, times ms unless the name says otherwise, disk bytes.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from companion.config.px4_params import TYPE_NAMES, ParamEntry, values_equal
from companion.links.px4_modes import DDS_OUT_TOPIC_MAX_HZ

MIN_PX4_RELEASE = (1, 15)  # direct_actuator offboard and /fmu/in/actuator_motors (docs/deploy-pi.md)


@dataclass(frozen=True)
class Limits:
    """What passes. Rates Hz, times ms, disk bytes."""

    attitude_rate_hz: float  # the rate the companion asks for (the vehicle's control rate)
    attitude_rate_tolerance: float = 0.1  # fraction below the asked rate still accepted
    attitude_jitter_ms: float | None = None  # p95 - min of (arrival - sample time); None: one attitude period
    mocap_rate_hz: float = 40.0  # at least the vision forwarding rate (companion.flight.step.VISION_RATE_HZ)
    mocap_age_ms: float = 50.0  # p95 age of the newest frame at an attitude sample
    timesync_rtt_ms: float = 10.0  # a round trip on the FC link
    clock_rate_tolerance: float = 0.02  # |FC clock rate / wall clock rate - 1|
    min_free_bytes: int = 1 << 30  # free disk where the logs go
    px4_release: str | None = None  # "1.16": the release the companion's DDS messages are for; None: any >= 1.15


@dataclass
class Facts:
    """What was measured; None where it could not be (the check then says why)."""

    link: str  # the link's description (connection string)
    link_kind: str = "mavlink"  # "mavlink", "dds" or "dds+mavlink" (DDS with the attitude over MAVLink)
    link_error: str = ""  # the link could not be opened (why)
    mocap_error: str = ""  # the mocap port could not be opened (why)
    heartbeat: bool = False  # a HEARTBEAT (DDS: vehicle_status of the expected release) arrived
    other_release: str = ""  # DDS: only another release's vehicle_status arrived (that release)
    status_topic: str = ""  # DDS: the vehicle_status topic seen
    autopilot: int | None = None  # HEARTBEAT.autopilot (MAV_AUTOPILOT_PX4 = 12)
    armed: bool = False  # HEARTBEAT.base_mode SAFETY_ARMED
    px4_release: tuple[int, int, int] | None = None  # AUTOPILOT_VERSION.flight_sw_version
    window_s: float = 0.0  # how long the streams were watched (s)
    attitude_rate_hz: float | None = None
    attitude_jitter_ms: float | None = None
    fc_clock_rate: float | None = None  # FC sample clock advance / wall clock advance (1 = running)
    timesync_rtt_ms: float | None = None  # None: the FC did not answer TIMESYNC
    clock_offset_ms: float | None = None  # FC clock - companion clock (TIMESYNC, or the arrival floor)
    clock_offset_source: str = ""
    mocap_source: str = ""  # where mocap frames were expected
    mocap_rate_hz: float | None = None
    mocap_age_ms: float | None = None  # p95 age at attitude samples (ClockMap)
    target_body: int | None = None  # a second mocap body the flight lands on (doctor --target-body): checked too
    target_rate_hz: float | None = None
    target_age_ms: float | None = None  # p95 age at attitude samples, on the multirotor's clock map (as the runtime)
    params: dict[str, tuple[int | float, int]] | None = None  # name -> (value, MAV_PARAM_TYPE) read back
    params_note: str = ""  # why params is None or incomplete
    log_dir: str = ""
    free_bytes: int | None = None
    governors: dict[str, str] | None = None  # cpuN -> scaling_governor; None: not reported by the kernel


@dataclass(frozen=True)
class Result:
    """One line of the report."""

    name: str
    ok: bool  # False: a failure (exit code 1)
    detail: str
    fix: str = ""
    skipped: bool = False  # nothing to judge (e.g. no cpufreq); never a failure

    def line(self) -> str:
        status = "skip" if self.skipped else ("ok" if self.ok else "FAIL")
        text = f"{status:4s}  {self.name:9s} {self.detail}"
        return text + (f"; fix: {self.fix}" if not self.ok and self.fix else "")


@dataclass
class Expected:
    """The parameters the flight controller must have (from the vehicle's .params)."""

    params: dict[str, ParamEntry] = field(default_factory=dict)
    source: str = ""  # the file name (or "vehicle NAME") named in the fixes


def check_link(f: Facts, lim: Limits | None = None) -> list[Result]:
    if f.link_kind != "mavlink" and not f.link_error:
        return _check_dds_link(f, lim)
    if f.link_error:
        return [Result("link", False, f"cannot open {f.link}: {f.link_error}",
                       "check --fc: the device path (ls /dev/ttyACM* /dev/serial0), the user in group dialout, "
                       "or the UDP address")]
    if not f.heartbeat:
        return [Result("link", False, f"no HEARTBEAT from the flight controller on {f.link}",
                       "check the cable and --fc (port, baud), and that PX4 runs MAVLink on that port (MAV_n_CONFIG)")]
    if f.autopilot != 12:
        return [Result("link", False, f"the autopilot on {f.link} is not PX4 (MAV_AUTOPILOT {f.autopilot})",
                       "connect the companion to a PX4 flight controller")]
    out = [Result("link", True, f"PX4 heartbeat on {f.link}")]
    if f.armed:
        out.append(Result("armed", False, "the flight controller is armed",
                          "land and disarm first: the companion arms the vehicle itself when the flight starts"))
    if f.px4_release is None:
        out.append(Result("px4", False, "no AUTOPILOT_VERSION answer (MAV_CMD_REQUEST_MESSAGE 148)",
                          "update PX4 to v1.15 or later"))
    else:
        release = ".".join(map(str, f.px4_release))
        want = None if lim is None else lim.px4_release
        if f.px4_release[:2] < MIN_PX4_RELEASE:
            out.append(Result("px4", False, f"PX4 v{release}", "flash PX4 v1.15 or later (direct_actuator offboard)"))
        elif want is not None and ".".join(map(str, f.px4_release[:2])) != want:
            out.append(Result("px4", False, f"PX4 v{release}, the companion's DDS messages are for {want}",
                              f"set [px4] release = \"{f.px4_release[0]}.{f.px4_release[1]}\" in the vehicle file "
                              f"(or --px4), or flash PX4 {want}"))
        else:
            out.append(Result("px4", True, f"PX4 v{release}" + (f" (the DDS messages' release {want})" if want else "")))
    return out


def _check_dds_link(f: Facts, lim: Limits | None) -> list[Result]:
    """PX4's uXRCE-DDS topics: vehicle_status of the release the companion's messages are for."""
    want = None if lim is None else lim.px4_release
    if f.other_release:
        return [Result("px4", False, f"PX4 publishes {f.status_topic} (release {f.other_release}), the companion's "
                       f"DDS messages are for {want}",
                       f"set [px4] release = \"{f.other_release}\" in the vehicle file (or --px4 {f.other_release}), "
                       f"or flash PX4 {want}")]
    if not f.heartbeat:
        return [Result("link", False, f"no vehicle_status on {f.link}",
                       "start the Micro XRCE-DDS Agent (v2.x) and check PX4's client: `uxrce_dds_client status` in "
                       "the PX4 shell, UXRCE_DDS_CFG on the port wired to this computer, UXRCE_DDS_DOM_ID = the "
                       "domain of --fc dds:N")]
    out = [Result("link", True, f"PX4 {f.status_topic} on {f.link}")]
    if f.armed:
        out.append(Result("armed", False, "the flight controller is armed",
                          "land and disarm first: the companion arms the vehicle itself when the flight starts"))
    if f.link_kind == "dds+mavlink":  # AUTOPILOT_VERSION over the MAVLink side
        out += [r for r in check_link(replace(f, link_kind="mavlink"), lim) if r.name == "px4"]
    else:
        out.append(Result("px4", True, f"{f.status_topic}: the message versions of PX4 {want} (the DDS link has no "
                                       "version message; `ver all` in the PX4 shell tells the patch release)"))
    return out


def check_attitude(f: Facts, lim: Limits) -> list[Result]:
    if f.link_kind == "dds" and lim.attitude_rate_hz > DDS_OUT_TOPIC_MAX_HZ:
        return [Result("attitude", False, f"[control] rate_hz {lim.attitude_rate_hz:.0f} Hz: over DDS PX4 sends "
                       f"vehicle_attitude at {DDS_OUT_TOPIC_MAX_HZ:.0f} Hz at most",
                       "lower [control] rate_hz to 100, or take the attitude from MAVLink (--attitude CONN)")]
    if not f.heartbeat:
        return []
    if not f.attitude_rate_hz:
        if f.link_kind == "dds":
            return [Result("attitude", False, f"no vehicle_attitude in {f.window_s:.1f} s",
                           "PX4's client does not publish it: check its topic list (dds_topics.yaml) and "
                           "`uxrce_dds_client status`")]
        return [Result("attitude", False, f"no ATTITUDE in {f.window_s:.1f} s",
                       "PX4 refused the stream: check MAV_n_MODE / MAV_n_RATE of this link")]
    want = lim.attitude_rate_hz * (1.0 - lim.attitude_rate_tolerance)
    out = [Result("attitude", f.attitude_rate_hz >= want,
                  f"{f.attitude_rate_hz:.0f} Hz (asked {lim.attitude_rate_hz:.0f} Hz)"
                  + (f", arrival jitter {f.attitude_jitter_ms:.1f} ms p95" if f.attitude_jitter_ms is not None else ""),
                  "raise the link's bandwidth (baud, MAV_n_RATE) or lower [control] rate_hz")]
    jitter_limit = lim.attitude_jitter_ms if lim.attitude_jitter_ms is not None else 1e3 / lim.attitude_rate_hz
    if f.attitude_jitter_ms is not None and f.attitude_jitter_ms > jitter_limit:
        out.append(Result("latency", False, f"attitude arrival jitter {f.attitude_jitter_ms:.1f} ms p95 "
                          f"(limit {jitter_limit:g} ms: one control period)",
                          "a busy CPU or link: stop other load, set the CPU governor to performance"))
    return out


def check_clock(f: Facts, lim: Limits) -> list[Result]:
    if not f.attitude_rate_hz:
        return []
    out = []
    if f.fc_clock_rate is not None:
        running = abs(f.fc_clock_rate - 1.0) <= lim.clock_rate_tolerance
        out.append(Result("clock", running, f"FC clock runs at x{f.fc_clock_rate:.3f} of the wall clock",
                          "the flight controller's sample time does not follow the wall clock (a lockstep "
                          "SITL? run `sitl serve --realtime`)"))
    if f.timesync_rtt_ms is not None:
        out.append(Result("timesync", f.timesync_rtt_ms <= lim.timesync_rtt_ms,
                          f"round trip {f.timesync_rtt_ms:.1f} ms, FC clock - companion clock "
                          f"{_offset(f.clock_offset_ms)} ({f.clock_offset_source})",
                          "a slow or congested FC link: check baud and cabling"))
    elif f.clock_offset_ms is not None:
        out.append(Result("timesync", True, f"no TIMESYNC answer; FC clock - companion clock "
                          f"{_offset(f.clock_offset_ms)} ({f.clock_offset_source})", skipped=True))
    return out


def _offset(ms: float) -> str:
    """A clock offset: in ms when small, in s when the clocks have different epochs (PX4
    counts from boot, the companion from 1970)."""
    return f"{ms:+.1f} ms" if abs(ms) < 1e4 else f"{ms * 1e-3:+.3f} s (different epochs)"


def check_mocap(f: Facts, lim: Limits) -> list[Result]:
    if f.mocap_error:
        return [Result("mocap", False, f"cannot receive on {f.mocap_source}: {f.mocap_error}",
                       "another process holds the port (a companion already running?) or the address is not this "
                       "computer's")]
    if not f.mocap_rate_hz:
        return [Result("mocap", False, f"no motion-capture frames on {f.mocap_source} in {f.window_s:.1f} s",
                       "start the mocap relay and check it sends to this address (mocap network, docs/deploy-pi.md)")]
    return _stream("mocap", "", f.mocap_rate_hz, f.mocap_age_ms, f.mocap_source, lim,
                   "raise the mocap system's stream rate or fix frame loss on the mocap network",
                   "reduce mocap latency: wired network, relay on the Pi")


def _stream(name: str, prefix: str, rate_hz: float, age_ms: float | None, source: str, lim: Limits,
            rate_fix: str, age_fix: str) -> list[Result]:
    """A mocap body's stream that arrives: its rate, and its age when measured (`NAME-age`)."""
    out = [Result(name, rate_hz >= lim.mocap_rate_hz,
                  f"{prefix}{rate_hz:.0f} Hz on {source} (at least {lim.mocap_rate_hz:g} Hz)", rate_fix)]
    if age_ms is not None:
        out.append(Result(f"{name}-age", age_ms <= lim.mocap_age_ms,
                          f"{prefix}newest frame {age_ms:.1f} ms old p95 at attitude samples "
                          f"(limit {lim.mocap_age_ms:g} ms)", age_fix))
    return out


def check_params(f: Facts, expected: Expected) -> list[Result]:
    """One line per wrong or missing parameter; one line when all match."""
    if not expected.params:
        return [Result("params", True, "no expected parameters given (--params FILE or --vehicle)", skipped=True)]
    if f.params is None:
        return [Result("params", False, f"parameters not read: {f.params_note or 'no MAVLink parameter protocol'}",
                       "give a MAVLink link to the flight controller to read them (--attitude CONN with --fc dds), "
                       "or check them in QGroundControl and pass --no-params")]
    if expected.params and not f.params:
        return [Result("params", False, f"no parameter answered ({f.params_note})",
                       "the flight controller does not answer PARAM_REQUEST_READ on this link: check MAV_n_MODE")]
    load = f"load {expected.source} (QGroundControl: Parameters > Tools > Load from file) and reboot"
    out = []
    for name, e in expected.params.items():
        got = f.params.get(name)
        if got is None:
            out.append(Result("params", False, f"{name} missing on the flight controller (expected {e.value})",
                              f"a PX4 build without it? use a stock v1.15+ build, then {load}"))
        elif not values_equal(e.value, got[0], e.type):
            out.append(Result("params", False, f"{name} = {got[0]} on the flight controller, {e.value} expected "
                              f"({expected.source})", f"param set {name} {e.value}, or {load}"))
        elif got[1] != e.type:
            out.append(Result("params", False, f"{name} is {TYPE_NAMES.get(got[1], got[1])} on the flight "
                              f"controller, {TYPE_NAMES[e.type]} in {expected.source}",
                              "the file was written for another PX4 release: regenerate it (companion px4-params)"))
    if not out:
        note = f" ({f.params_note})" if f.params_note else ""
        out.append(Result("params", True, f"{len(expected.params)} parameters match {expected.source}{note}"))
    return out


def check_host(f: Facts, lim: Limits) -> list[Result]:
    out = []
    if f.free_bytes is None:
        out.append(Result("disk", False, f"cannot read free space of {f.log_dir}", "create the log directory"))
    else:
        out.append(Result("disk", f.free_bytes >= lim.min_free_bytes,
                          f"{f.free_bytes / 2**30:.1f} GiB free in {f.log_dir} (at least {lim.min_free_bytes / 2**30:.1f})",
                          f"free space in {f.log_dir} (old flight logs) or log elsewhere (--log)"))
    if f.governors is None:
        out.append(Result("governor", True, "CPU frequency governor not reported by this kernel "
                          "(no /sys/devices/system/cpu/cpu*/cpufreq): nothing to set", skipped=True))
    else:
        slow = {cpu: g for cpu, g in f.governors.items() if g != "performance"}
        detail = ("performance on " + ", ".join(sorted(f.governors)) if not slow else
                  ", ".join(f"{cpu} {g}" for cpu, g in sorted(slow.items())))
        out.append(Result("governor", not slow, f"CPU governor {detail}",
                          "sudo systemctl enable --now companion-governor (tools/pi/) or "
                          "echo performance | sudo tee /sys/devices/system/cpu/cpu*/cpufreq/scaling_governor"))
    return out


def check_target(f: Facts, lim: Limits) -> list[Result]:
    """The stream of the deck a landing mission lands on (mission [landing] target_body): as
    the multirotor's, at the mocap rate and age limits (the landing calls the target lost
    at 0.25 s)."""
    if f.target_body is None:
        return []
    b = f.target_body
    if f.mocap_error:
        return [Result("deck", True, f"body {b} not watched: the mocap input did not open", skipped=True)]
    if not f.target_rate_hz:
        return [Result("deck", False, f"no frames of mocap body {b} (the deck) on {f.mocap_source} in {f.window_s:.1f} s",
                       f"stream the deck as rigid body {b} (the mission's [landing] target_body); over MAVLink "
                       f"as LANDING_TARGET with target_num {b}, frame LOCAL_NED, position_valid 1 (docs/interfaces.md)")]
    return _stream("deck", f"body {b}: ", f.target_rate_hz, f.target_age_ms, f.mocap_source, lim,
                   "raise the deck's stream rate in the mocap system or fix frame loss on the mocap network",
                   "reduce the deck's latency: a wired network, the same relay as the multirotor's body")


def run_checks(f: Facts, lim: Limits, expected: Expected) -> list[Result]:
    """Every check, in report order."""
    out = check_link(f, lim)
    if f.heartbeat:
        out += check_attitude(f, lim) + check_clock(f, lim)
    if f.link_error:
        out.append(Result("mocap", True, "not watched: the flight-controller link did not open", skipped=True))
    else:
        out += check_mocap(f, lim) + check_target(f, lim)
    if f.heartbeat:
        out += check_params(f, expected)
    return out + check_host(f, lim)
