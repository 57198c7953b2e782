"""A real-time flight is scored as its lockstep twin (issue 29): the phases and metrics come
from the same events whatever order the two processes' records are written and merged in.

A lockstep flight that starts in the air (in-process, logged) is split into the companion's
and the SITL's logs as `companion sim` gets them, each written in a shuffled order, with
the records a real-time companion adds before control (preflight, arming,
entering_control) stamped as it stamps them: on the flight controller's clock
extrapolated on the wall clock, a few ms past the sample control starts on. Merged
(`merge_logs`) and scored (`review_metrics`), the flight gets the lockstep log's metrics.
"""

import random
from pathlib import Path

import orjson
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from companion.flightlog.merge import merge_logs
from companion.review.metrics import flight_order, review_metrics
from companion.review.reader import read_flight
from sitl.inprocess import simulate
from sitl.scenario import load_scenario

ROOT = Path(__file__).parents[1]
SITL_TOPICS = ("/truth",)  # what the SITL logs of these (the rest is the companion's)


def air_start_scenario(tmp_path: Path) -> Path:
    mission = (ROOT / "companion/missions/mission-hover.toml").read_text()
    mission = (mission.replace('name = "mission-hover"', 'name = "air-hover"').replace("duration_s = 6.0", "duration_s = 3.0")
               .replace('start = "ground"\ntakeoff_s = 3.0', 'start = "air"\nground_z_m = 0.0'))
    assert 'start = "air"' in mission
    (tmp_path / "air-hover.toml").write_text(mission)
    scenario = (ROOT / "sitl/scenarios/mission-hover.toml").read_text()
    path = tmp_path / "air-hover-scenario.toml"
    path.write_text(scenario.replace('mission = "mission-hover"', f'mission = "{tmp_path / "air-hover.toml"}"')
                    .replace("seed = 1", "seed = 37"))
    return path


def rewrite(source: Path, out: Path, keep, extra: list[tuple[str, int, dict]], rng: random.Random) -> None:
    """`source`'s records for which keep(topic) holds, plus `extra` (topic, log time, message:
    on a channel of that topic in `source`), in a shuffled order; metadata and attachments kept."""
    with open(source, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        records = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False) if keep(c.topic)]
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        attachments = list(reader.iter_attachments())
    records += [(topic, t, orjson.dumps(msg)) for topic, t, msg in extra]
    rng.shuffle(records)
    with open(out, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channel_of = {c.topic: w.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id], c.metadata)
                      for c in summary.channels.values() if keep(c.topic) or c.topic in {e[0] for e in extra}}
        for topic, t, data in records:
            w.add_message(channel_of[topic], t, data, t)
        for name, data in metadata:
            w.add_metadata(name, data)
        for a in attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        w.finish()


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_real_time_companion_s_records_in_any_order_score_as_lockstep(tmp_path, seed):
    lockstep = tmp_path / "lockstep.mcap"
    simulate(load_scenario(air_start_scenario(tmp_path)), log_path=lockstep)
    ref = review_metrics(read_flight(lockstep))
    assert ref["position_rms_m"] > 0 and ref["landed"]
    with open(lockstep, "rb") as fh:
        first_phase = next(m for _, _, m in make_reader(fh).iter_messages(topics=["/mission"]))
    t0 = first_phase.log_time  # control starts on this sample ("track", from the air)
    assert orjson.loads(first_phase.data)["phase"] == "track"
    # the real-time companion's records before control: 1-4 ms past it on the extrapolated clock
    before = [("/mission", t0 + ms * 1_000_000, {"t": (t0 + ms * 1_000_000) * 1e-9, "phase": p})
              for ms, p in ((1, "preflight"), (2, "arming"), (4, "entering_control"))]
    rng = random.Random(seed)
    companion, sitl, merged = tmp_path / "companion.mcap", tmp_path / "sitl.mcap", tmp_path / "flight.mcap"
    rewrite(lockstep, companion, lambda topic: topic not in SITL_TOPICS, before, rng)
    rewrite(lockstep, sitl, lambda topic: topic in SITL_TOPICS, [], rng)
    merge_logs(companion, sitl, merged)
    m = review_metrics(read_flight(merged))
    for key in ("position_rms_m", "position_max_m", "attitude_rms_rad", "ticks", "landed", "touchdown_speed_m_s"):
        assert m[key] == pytest.approx(ref[key], rel=1e-12), key


def test_flight_order_puts_the_phases_before_control_first_and_breaks_ties_by_the_flight():
    arrived = [(5.0, "landed"), (2.003, "entering_control"), (2.0, "track"), (0.0, "preflight"), (4.0, "land"),
               (2.0, "arming"), (6.0, "done")]
    assert [p for _, p in flight_order(arrived)] == ["preflight", "arming", "entering_control", "track", "land",
                                                     "landed", "done"]
    assert flight_order(arrived)[2] == (2.0, "entering_control")  # no later than control's start
