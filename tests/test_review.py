"""`companion review` and `companion log`: metrics agree with the simulator's, the report is
self-contained and shows what a log has (and says what it lacks), cut-off logs are
recovered to every complete chunk, bad files give one line and no traceback."""

from __future__ import annotations

import base64
import dataclasses
import importlib.util
import json
import math
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import orjson
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer

from companion.cli import main as cli
from companion.flightlog.writer import FlightLog
from companion.flightlog.schema import CHANNELS, LOG_TOPIC
from companion.review.decimate import envelope
from companion.review.reader import read_flight
from companion.review.recover import recover
from sitl.scenario import SCENARIO_DIR, load_scenario, parse_scenario
from sitl.inprocess import simulate

ROOT = Path(__file__).resolve().parent.parent
SECTIONS = ("trajectory", "attitude", "disturbances", "rotors", "detector", "timing", "link", "events", "channels")
NOT_IN_LOG = ("wall_s", "realtime_factor")  # wall-clock figures of the simulator run, not in a log


def _bench():
    spec = importlib.util.spec_from_file_location("bench_review", ROOT / "benchmarks" / "bench_review.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    """In-process simulator logs with the simulator's own metrics."""
    d = tmp_path_factory.mktemp("logs")
    out = {}
    for name in ("hover", "seed-ch2", "seed-ch3", "rotor-failure", "mission-ch3"):
        r = simulate(load_scenario(name), log_path=d / f"{name}.mcap")
        out[name] = (d / f"{name}.mcap", r.metrics)
    # a failure flight that crashes: the quadrotor with detection only ([failure_handling]
    # recovery = "none"), so its nominal controller flies on three rotors (with the recovery it
    # lands: docs/fault-tolerance.md, section 4.3)
    data = tomllib.loads((SCENARIO_DIR / "seed-ch2.toml").read_text())
    data["name"] = "seed-ch2-quad-rotor4"
    data["vehicle"] = "quad-x"
    data["failure"] = [{"rotor": 4, "time_s": 14.0}]
    scenario = parse_scenario(data)
    mission = scenario.mission
    scenario = scenario.with_overrides(mission=mission.with_overrides(
        failure=dataclasses.replace(mission.failure, recovery="none")))
    r = simulate(scenario, log_path=d / "rotor4.mcap")
    out["rotor4"] = (d / "rotor4.mcap", r.metrics)
    path = d / "full.mcap"
    _bench().generate_log(path, duration_s=20.0, rate_hz=100.0)
    out["full"] = (path, {})
    return out


def _close(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None or isinstance(a, str):
        return a == b
    if isinstance(b, float) and math.isnan(b):
        return a is None or math.isnan(a)  # the review writes NaN as null
    return math.isclose(a, b, rel_tol=0.01, abs_tol=1e-9)


def _run(capsys, *argv) -> tuple[int, str, str]:
    rc = cli(list(map(str, argv)))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# -- metrics -------------------------------------------------------------------------

# The in-process simulator does not log the plant's touchdown speed (sitl/simulator.py logs a
# `touchdown` event); the review estimates it from /truth, to about 2 %.
APPROXIMATE = {"touchdown_speed_m_s": 0.05}


@pytest.mark.parametrize("name", ["hover", "seed-ch2", "seed-ch3", "rotor4", "rotor-failure", "mission-ch3"])
def test_review_metrics_agree_with_the_simulator(logs, name, tmp_path, capsys):
    path, sim = logs[name]
    out = tmp_path / "m.json"
    rc, _, err = _run(capsys, "review", path, "--metrics", out, "--no-report", "--quiet")
    assert rc == 0, err
    got = json.loads(out.read_text())
    expected = {k: v for k, v in sim.items() if k not in NOT_IN_LOG}
    assert set(got) == set(expected)
    for k, v in expected.items():
        if k in APPROXIMATE and v is not None:
            assert got[k] == pytest.approx(v, rel=APPROXIMATE[k]), k
        else:
            assert _close(got[k], v), (k, got[k], v)
    if name == "rotor4":  # rotor 4 of the quadrotor fails and it crashes
        assert got["crashed"] and got["recovered"] is False and got["failure_time_s"] == pytest.approx(14.0)


FULL_FAILURE_S = 12.0  # the bench log of 20 s: rotor 4 fails at 0.6 x 20 s


def _failure_figures_from_the_signals(m: dict) -> None:
    """What the review computes from the logged signals, not from any event: the recovery
    from the position error (/truth against /reference: the bench's bump of
    FAILURE_BUMP_M decaying with 1.5 s), the Lyapunov exceedance from /detector."""
    bench = _bench()
    peak = bench.FAILURE_BUMP_M * float(np.linalg.norm(bench.FAILURE_BUMP_DIRECTION))
    # the bump ramps in over 0.3 s, then decays: its peak is peak * exp(-0.3 / 1.5), and it
    # falls under the 0.6 m recovery bound at 1.5 ln(peak / 0.6) (the small tracking error
    # and noise on top move that by a few ticks)
    assert m["max_deviation_after_failure_m"] == pytest.approx(peak * math.exp(-0.2), abs=0.04)
    assert m["recovered"] is True
    assert m["recovery_time_s"] == pytest.approx(1.5 * math.log(peak / 0.6), abs=0.1)
    # the Lyapunov statistic jumps over its threshold on the first tick of the failure
    assert FULL_FAILURE_S - 1e-6 <= m["lyapunov_detected_at_s"] <= FULL_FAILURE_S + 0.0101


def test_failure_and_link_metrics_from_a_log_with_every_channel(logs, tmp_path, capsys):
    out = tmp_path / "m.json"
    rc, _, err = _run(capsys, "review", logs["full"][0], "--metrics", out, "--no-report", "--quiet")
    assert rc == 0, err
    m = json.loads(out.read_text())
    assert m["isolated_rotor"] == 4 and m["false_alarms"] == 0 and m["seed_isolated_rotor"] == 4
    assert m["failure_time_s"] == pytest.approx(FULL_FAILURE_S, abs=1e-6)
    assert m["detection_delay_s"] == pytest.approx(0.05, abs=0.011)
    assert m["isolation_delay_s"] == pytest.approx(0.12, abs=0.011)
    _failure_figures_from_the_signals(m)
    assert m["link_rx_msgs"] > 0 and m["commands_sent"] > 0 and m["watchdog_events"] == 0


def test_failure_timeline_from_the_channels_of_a_log_without_failure_events(tmp_path, capsys):
    """No rotor_failure_injected, failure_detected or rotor_isolated event: the review finds
    the failure in /truth (failed_rotor), the detection and the isolation in /detector
    (the rising edges of `detected` and `isolated_rotor`)."""
    path, out = tmp_path / "no-events.mcap", tmp_path / "m.json"
    _bench().generate_log(path, duration_s=20.0, rate_hz=100.0, events=False)
    rc, _, err = _run(capsys, "review", path, "--metrics", out, "--no-report", "--quiet")
    assert rc == 0, err
    m = json.loads(out.read_text())
    assert m["failure_time_s"] == pytest.approx(FULL_FAILURE_S, abs=1e-6)
    assert m["isolated_rotor"] == 4 and m["false_alarms"] == 0
    assert m["detection_delay_s"] == pytest.approx(0.05, abs=0.011)
    assert m["isolation_delay_s"] == pytest.approx(0.12, abs=0.011)
    _failure_figures_from_the_signals(m)


# -- report --------------------------------------------------------------------------

def _html_checks(html: str) -> None:
    without_data = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", html)
    assert not re.search(r"https?:", without_data), "the report refers to the network"
    assert "<script" not in html and "<link" not in html and "@import" not in html
    imgs = re.findall(r'<img [^>]*src="([^"]+)"', html)
    assert imgs and all(src.startswith("data:image/png;base64,") for src in imgs)
    for src in imgs[:2]:
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def ch3_report(logs, tmp_path_factory) -> tuple[Path, Path, str]:
    """The report of seed-ch3 (HTML, PNG directory, stdout)."""
    d = tmp_path_factory.mktemp("report")
    html, pngs = d / "r.html", d / "png"
    import io
    from contextlib import redirect_stdout
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert cli(["review", str(logs["seed-ch3"][0]), "-o", str(html), "--png", str(pngs)]) == 0
    return html, pngs, buf.getvalue()


def test_report_is_self_contained_and_has_every_section(ch3_report):
    html, pngs, out = ch3_report
    assert "position error" in out and "33." in out  # the summary (33 cm RMS on seed-ch3)
    text = html.read_text()
    _html_checks(text)
    for sid in SECTIONS:
        assert f'<section id="{sid}">' in text
    for fig in ("trajectory-views", "trajectory-position", "attitude-euler", "disturbances-translation",
                "disturbances-rotation", "rotors-speeds", "rotors-pwm", "detector-detector", "timing-timing"):
        assert f'id="{fig}"' in text and (pngs / f"{fig}.png").read_bytes()[:4] == b"\x89PNG"
    # the in-process simulator logs no timing or link statistics (it has no link): the report says so
    for topic in ("/timing", "/link"):
        assert f"no {topic} channel" in text
    assert "hex550.toml" in text and "seed-ch3.toml" in text  # the attached files


def test_report_of_every_channel_shows_every_section_with_data(logs, tmp_path, capsys):
    html = tmp_path / "r.html"
    rc, out, err = _run(capsys, "review", logs["full"][0], "-o", html)
    assert rc == 0, err
    text = html.read_text()
    _html_checks(text)
    for fig in ("detector-detector", "link-link", "timing-timing", "rotors-speeds"):
        assert f'id="{fig}"' in text
    assert "channel in this log" not in text  # nothing missing
    assert "rotor_isolated" in text and "mission phase land" in text  # events and the text log
    assert "detected at" in out and "latency" in out


def test_summary_of_the_failure_logs(logs, capsys):
    rc, out, err = _run(capsys, "review", logs["rotor4"][0], "--no-report")
    assert rc == 0, err
    assert "CRASHED" in out and "rotor 4 failed at 14.00 s" in out and "not recovered" in out
    rc, out, err = _run(capsys, "review", logs["rotor-failure"][0], "--no-report")
    assert rc == 0, err
    assert "rotor 4 failed at 14.00 s; detected at" in out and "rotor 4 isolated" in out


def test_a_real_flight_without_truth_or_most_channels(tmp_path, capsys):
    """A log with only measurement, reference and a text line: what it can, and what is missing."""
    path = tmp_path / "real.mcap"
    with FlightLog(path, epoch="unix") as log:
        t0 = 1_700_000_000.0
        for k in range(300):
            t = t0 + k * 0.01
            tn = round(t * 1e9)
            p = np.array([0.01 * np.sin(k / 30), 0.0, -1.0])
            log.write("/measurement", tn, {"t": t, "position": p, "euler": np.array([0.01, 0.0, 0.1]), "quaternion": [],
                                           "mocap_age_s": 0.0, "attitude_age_s": 0.0})
            log.write("/reference", tn, {"t": t, "position": np.array([0.0, 0.0, -1.0]), "velocity": np.zeros(3),
                                         "acceleration": np.zeros(3), "jerk": np.zeros(3), "yaw": 0.1,
                                         "euler": np.array([0.0, 0.0, 0.1]), "euler_rate": np.zeros(3), "thrust_n": 18.0})
        log.text(round(t0 * 1e9), 30, "battery low")
    html, out_json = tmp_path / "r.html", tmp_path / "m.json"
    rc, out, err = _run(capsys, "review", path, "-o", html, "--metrics", out_json)
    assert rc == 0, err
    m = json.loads(out_json.read_text())
    assert m["ticks"] == 300 and m["duration_s"] == pytest.approx(3.0)
    assert m["position_rms_m"] == pytest.approx(0.0071, rel=0.05) and m["crashed"] is False
    text = html.read_text()
    for topic in ("/truth", "/rotor_speed/model", "/command", "/detector", "/timing", "/link", "/estimate/translation"):
        assert f"no {topic} channel" in text
    assert "position from /measurement" in text and "battery low" in text


def test_two_flights_side_by_side(logs, tmp_path, capsys):
    html, out_json = tmp_path / "cmp.html", tmp_path / "m.json"
    rc, out, err = _run(capsys, "review", logs["seed-ch2"][0], logs["seed-ch3"][0], "-o", html, "--metrics", out_json)
    assert rc == 0, err
    text = html.read_text()
    _html_checks(text)
    assert "seed-ch2 vs seed-ch3" in text and "<th>B - A</th>" in text
    both = json.loads(out_json.read_text())
    assert len(both) == 2
    assert {round(m["position_rms_m"], 2) for m in both.values()} == {0.10, 0.33}


# -- recovery ------------------------------------------------------------------------

def _small_chunk_log(path: Path) -> None:
    """A log with many small chunks (as a real-time flight's 1 s flushes make)."""
    log = FlightLog(path, epoch="sim", metadata={"vehicle": "hex550", "scenario": "cut", "control_rate_hz": 100},
                    chunk_size=16 << 10)
    log.attach(0, "hex550.toml", (ROOT / "companion" / "vehicles" / "hex550.toml").read_bytes(), "application/toml")
    rng = np.random.default_rng(0)
    for k in range(1500):
        t = k * 0.01
        tn = round(t * 1e9)
        log.write("/measurement", tn, {"t": t, "position": rng.normal(size=3), "euler": rng.normal(size=3), "quaternion": [],
                                       "mocap_age_s": 0.0, "attitude_age_s": 0.0})
        log.write("/reference", tn, {"t": t, "position": np.zeros(3), "velocity": np.zeros(3), "acceleration": np.zeros(3),
                                     "jerk": np.zeros(3), "yaw": 0.0, "euler": np.zeros(3), "euler_rate": np.zeros(3),
                                     "thrust_n": 18.0})
        if k % 100 == 0:
            log.write("/mission", tn, {"t": t, "phase": "track"})
    log.close()


def _nonseeking_counts(path: Path) -> dict[str, int]:
    """Messages per topic that the mcap library's streaming reader gets from a cut log
    before it meets the cut. Only the end of the data may stop it (EndOfFile, or
    struct.error for a cut inside the last record's header); the log must be cut (a
    complete file here means the test cut nothing), and any other error is raised."""
    counts: dict[str, int] = {}
    with open(path, "rb") as fh:
        try:
            for _, ch, _ in NonSeekingReader(fh).iter_messages(log_time_order=False):
                counts[ch.topic] = counts.get(ch.topic, 0) + 1
        except (EndOfFile, struct.error):
            return counts
    raise AssertionError(f"{path} is not cut: the streaming reader read it to its end")


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cut") / "full.mcap"
    _small_chunk_log(path)
    return path


@pytest.mark.parametrize("fraction", [0.02, 0.13, 0.31, 0.5, 0.618, 0.77, 0.9, 0.97, 0.9995, 1.0])
def test_recover_a_log_cut_at_any_byte(small_log, fraction, tmp_path, capsys):
    data = small_log.read_bytes()
    cut = max(int(len(data) * fraction) - (1 if fraction == 1.0 else 0), 600)
    broken, fixed = tmp_path / "broken.mcap", tmp_path / "fixed.mcap"
    broken.write_bytes(data[:cut])
    expected = _nonseeking_counts(broken)
    rc, out, err = _run(capsys, "log", "recover", broken, "-o", fixed)
    assert rc == 0, err
    assert "recovered" in out and "not recovered" in out
    with open(fixed, "rb") as fh:
        reader = make_reader(fh)  # the seeking reader: needs a finished file
        summary = reader.get_summary()
        got = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items() if n}
        assert got == {t: n for t, n in expected.items() if n}
        assert [m.name for m in reader.iter_metadata()] == ["flight"]
        assert [a.name for a in reader.iter_attachments()] == ["hex550.toml"]
    # review of the broken log: a warning and a report of what was readable, never a traceback
    rc, out, err = _run(capsys, "review", broken, "--no-report", "--metrics", tmp_path / "m.json")
    assert "Traceback" not in out + err
    if sum(expected.get(t, 0) for t in ("/measurement", "/reference")):
        assert rc == 0 and "cut off" in err and "companion log recover" in err
        assert json.loads((tmp_path / "m.json").read_text())["ticks"] == min(expected["/measurement"], expected["/reference"])
    else:
        assert rc == 1 and len(err.strip().splitlines()) == 1


def test_recover_reports_what_was_lost(small_log, tmp_path):
    data = small_log.read_bytes()
    broken = tmp_path / "b.mcap"
    broken.write_bytes(data[: len(data) * 2 // 3])
    r = recover(broken, tmp_path / "f.mcap")
    assert not r.was_finished and r.bytes_lost > 0 and r.chunks > 5
    assert r.messages["/measurement"] == _nonseeking_counts(broken)["/measurement"]
    assert r.last_time_ns is not None and 5e9 < r.last_time_ns < 15e9
    assert "ends at byte" in r.report()


# -- bad files -----------------------------------------------------------------------

def _writer_log(path: Path, topic: str, messages: list[bytes]) -> None:
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start()
        schema = CHANNELS.get(topic, {"title": "x"})
        sid = w.register_schema(name=schema["title"], encoding="jsonschema", data=orjson.dumps(schema))
        cid = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        for i, m in enumerate(messages):
            w.add_message(channel_id=cid, log_time=i * 10_000_000, publish_time=i * 10_000_000, data=m)
        w.finish()


def _bad_files(d: Path) -> dict[str, Path]:
    files = {}
    (d / "text.mcap").write_text("this is not a flight log\n")
    files["not mcap"] = d / "text.mcap"
    (d / "empty.mcap").write_bytes(b"")
    files["empty"] = d / "empty.mcap"
    (d / "magic.mcap").write_bytes(b"\x89MCAP0\r")
    files["magic only"] = d / "magic.mcap"
    good = [orjson.dumps({"t": i * 0.01, "position": [0.0, 0.0, -1.0], "euler": [0.0, 0.0, 0.0]}) for i in range(50)]
    _writer_log(d / "garbage.mcap", "/measurement", good[:20] + [b'{"t": 0.2, "position": [0.0, 0.0'] + good[21:])
    files["garbage json"] = d / "garbage.mcap"
    _writer_log(d / "schema.mcap", "/measurement", good[:10] + [orjson.dumps({"t": 0.1, "position": "north", "euler": [0, 0, 0]})])
    files["wrong type"] = d / "schema.mcap"
    _writer_log(d / "not; object.mcap", "/truth", [b"[1, 2, 3]"])
    files["array message"] = d / "not; object.mcap"
    _writer_log(d / "no_t.mcap", "/reference", [orjson.dumps({"position": [0, 0, 0]})] * 5)
    files["no t"] = d / "no_t.mcap"
    files["missing"] = d / "does-not-exist.mcap"
    files["directory"] = d
    return files


def test_bad_files_give_one_line_and_no_traceback(tmp_path, capsys):
    for what, path in _bad_files(tmp_path).items():
        rc, out, err = _run(capsys, "review", path, "-o", tmp_path / "r.html")
        assert rc == 1, (what, out, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err + out, (what, err)
        assert lines[0].startswith("companion review: "), (what, err)
    assert "not valid JSON" in _run(capsys, "review", tmp_path / "garbage.mcap")[2]
    assert "wrong schema" in _run(capsys, "review", tmp_path / "schema.mcap")[2]
    assert "not an MCAP file" in _run(capsys, "review", tmp_path / "text.mcap")[2]
    assert "empty file" in _run(capsys, "review", tmp_path / "empty.mcap")[2]


def test_bad_file_from_the_shell_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x06" + (10**6).to_bytes(8, "little") + b"\x00" * 100)
    p = subprocess.run([sys.executable, "-m", "companion", "review", str(bad)], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert p.returncode == 1 and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


# -- reader details ------------------------------------------------------------------

def test_decoder_handles_messages_that_do_not_fit_the_template(tmp_path):
    """Most messages share a shape; the odd ones (shorter array, extra key, null, spaces,
    a string with escapes, tiny numbers) must decode as orjson decodes them."""
    rng = np.random.default_rng(3)
    msgs = []
    for i in range(400):
        m = {"t": i * 0.01, "rad_s": [float(x) for x in rng.normal(400, 10, 6)]}
        if i % 37 == 5:
            m["rad_s"] = m["rad_s"][:4]
        if i % 53 == 7:
            m["extra"] = 1.5
        if i % 41 == 3:
            m["rad_s"][2] = None
        if i % 61 == 9:
            m["rad_s"][1] = 1.2345e-30
        msgs.append(orjson.dumps(m))
    msgs[100] = b'{ "t" : 1.0 , "rad_s" : [1, 2, 3, 4, 5, 6] }'
    path = tmp_path / "odd.mcap"
    _writer_log(path, "/rotor_speed/model", msgs)
    ch = read_flight(path).get("/rotor_speed/model")
    ref = [orjson.loads(m) for m in msgs]
    w = ch.num("rad_s")
    assert w.shape == (400, 6)
    for i, r in enumerate(ref):
        row = [np.nan if v is None else v for v in r["rad_s"]] + [np.nan] * (6 - len(r["rad_s"]))
        np.testing.assert_array_equal(w[i], np.array(row, dtype=float))
        assert ch.t[i] == r["t"]
    extra = ch.num("extra")
    assert np.isnan(extra).sum() == 400 - sum("extra" in r for r in ref) and np.nanmax(extra) == 1.5


def test_numbers_parse_exactly(tmp_path):
    rng = np.random.default_rng(7)
    vals = np.concatenate([rng.normal(0, 1e3, 3000), rng.normal(0, 1e-5, 1000), np.arange(2000) * 0.005])
    msgs = [orjson.dumps({"t": float(v), "rad_s": [float(v), float(np.float32(v))]}) for v in vals]
    path = tmp_path / "n.mcap"
    _writer_log(path, "/rotor_speed/model", msgs)
    ch = read_flight(path).get("/rotor_speed/model")
    order = np.argsort(vals, kind="stable")  # the reader puts messages in time order
    np.testing.assert_array_equal(ch.num("rad_s")[:, 0], vals[order])
    np.testing.assert_array_equal(ch.num("rad_s")[:, 1], vals.astype(np.float32).astype(float)[order])


def test_envelope_keeps_a_single_spike():
    t = np.arange(720_000) / 200.0
    y = np.zeros((720_000, 2))
    y[123_457, 0] = 1.0
    y[500_001, 1] = -2.0
    tt, yy = envelope(t, y)
    assert len(tt) <= 4100 and yy[:, 0].max() == 1.0 and yy[:, 1].min() == -2.0


# -- layouts -------------------------------------------------------------------------

def test_layout_files_name_channels_of_the_schema():
    known = set(CHANNELS) | {LOG_TOPIC}
    root = ET.parse(ROOT / "tools" / "plotjuggler-layout.xml").getroot()
    curves = [c.get("name") for c in root.iter("curve")]
    assert curves and all(any(c.startswith(t + "/") for t in known) for c in curves)
    for c in curves:  # the field exists in that channel's schema
        topic = max((t for t in known if c.startswith(t + "/")), key=len)
        assert c[len(topic) + 1:].split("[")[0] in CHANNELS[topic]["properties"], c
    fox = json.loads((ROOT / "tools" / "foxglove-layout.json").read_text())
    paths = [p["value"] for cfg in fox["configById"].values() for p in cfg.get("paths", [])]
    assert paths and all(p.split(".")[0] in known for p in paths)
    assert fox["layout"] in fox["configById"]


# -- rendering -----------------------------------------------------------------------

def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


@pytest.mark.skipif(_chromium() is None, reason="no chromium on this machine")
def test_report_renders_in_headless_chromium(ch3_report, tmp_path):
    html = ch3_report[0]
    shot = tmp_path / "shot.png"
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                        "--disable-background-networking", "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={profile}", f"--screenshot={shot}", "--window-size=1400,3000",
                        html.resolve().as_uri()], capture_output=True, timeout=120)
    assert shot.exists() and shot.stat().st_size > 50_000


def test_recover_skips_a_corrupt_chunk(small_log, tmp_path, capsys):
    data = bytearray(small_log.read_bytes())
    buf = memoryview(bytes(data))
    from companion.review.records import McapScan, Op
    chunks = [(off, s, e) for op, off, s, e in McapScan(buf).records() if op == Op.CHUNK]
    off, s, e = chunks[len(chunks) // 2]
    data[(s + e) // 2:(s + e) // 2 + 64] = b"\xff" * 64  # inside the compressed records
    broken, fixed = tmp_path / "corrupt.mcap", tmp_path / "fixed.mcap"
    broken.write_bytes(bytes(data))
    r = recover(broken, fixed)
    assert r.chunks_skipped and r.chunks == len(chunks) - 1
    with open(fixed, "rb") as fh:
        reader = make_reader(fh)
        n = sum(1 for _ in reader.iter_messages())
    assert 0 < n == r.total_messages < 3015
    rc, out, err = _run(capsys, "review", broken, "--no-report")
    assert rc == 0 and "corrupt" in err and "skipped" in err and "Traceback" not in err


def test_a_simulator_only_log_shows_the_path_flown(tmp_path, capsys):
    """A log with the plant's truth and events but none of the companion's channels (what
    `sitl serve --log` writes): no tracking metrics, but the path and attitude are shown."""
    path = tmp_path / "sitl.mcap"
    with FlightLog(path, epoch="sim", metadata={"vehicle": "hex550", "scenario": "hover"}) as log:
        for k in range(200):
            t = k * 0.01
            log.write("/truth", round(t * 1e9), {
                "t": t, "position": np.array([0.0, 0.0, -1.0 + 0.002 * k]), "velocity": np.zeros(3),
                "quaternion": np.array([1.0, 0, 0, 0]), "euler": np.zeros(3), "body_rates": np.zeros(3),
                "rotor_speeds": np.full(6, 400.0), "disturbance_rotation": np.zeros(3),
                "disturbance_translation": np.zeros(3), "failed_rotor": 0})
        log.event(round(1.5e9), "handback", reason="command stream lost")
    html, out_json = tmp_path / "r.html", tmp_path / "m.json"
    rc, out, err = _run(capsys, "review", path, "-o", html, "--metrics", out_json)
    assert rc == 0, err
    assert "tracking       not computable" in out
    m = json.loads(out_json.read_text())
    assert m["ticks"] is None and "failure_detected_at_s" not in m
    text = html.read_text()
    assert 'id="trajectory-views"' in text and 'id="attitude-euler"' in text and "handback" in text
