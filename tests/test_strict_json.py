"""Metrics and summary files are strict JSON: a metric that could not be computed is
null, never the `NaN` or `Infinity` that strict readers (JSON.parse, jq) refuse."""

import json
import math

import numpy as np

from companion.cli import main as companion_main
from companion.review.strict_json import json_text


def strict_loads(text: str):
    """json.loads as a strict reader: NaN, Infinity and -Infinity are errors."""
    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")
    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_are_written_as_null_at_any_depth():
    value = {"rms": math.nan, "rows": [{"delay": math.inf}, (-math.inf, 1.5)], "f64": np.float64("nan"),
             "f32": np.float32("inf"), "ok": 2.0, "n": 3, "none": None, "flag": True, "text": "nan"}
    assert strict_loads(json_text(value)) == {"rms": None, "rows": [{"delay": None}, [None, 1.5]], "f64": None,
                                              "f32": None, "ok": 2.0, "n": 3, "none": None, "flag": True, "text": "nan"}


def test_sim_metrics_of_a_flight_with_no_track_phase_read_strictly(tmp_path):
    """A rotor lost in the take-off: the recovery landing replaces the track, so there is no
    position error to score (NaN in the simulator); the file says null."""
    out = tmp_path / "m.json"
    assert companion_main(["sim", "mission-hover", "--in-process", "--no-log", "--quiet", "--fail-rotor", "1",
                           "--fail-at", "1.5", "--metrics", str(out)]) in (0, 3)
    m = strict_loads(out.read_text())
    assert m["position_rms_m"] is None and m["attitude_rms_rad"] is None
