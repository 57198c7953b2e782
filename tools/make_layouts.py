"""Write the PlotJuggler and Foxglove layouts for the flight log's main channels.

    .venv/bin/python tools/make_layouts.py      # rewrites tools/plotjuggler-layout.xml, tools/foxglove-layout.json

Both layouts show the same tabs: position (truth, measurement, reference), attitude,
disturbance estimates against the applied ones, rotor speeds and PWM (six rotors; the
series of absent rotors stay empty), the failure detector, and loop timing with link
counters; the Foxglove one adds the text log (/log) and the event stream (/event).
Series names follow each tool's JSON conventions: PlotJuggler `/topic/field[i]`,
Foxglove `/topic.field[i]`. Only topics of `companion.flightlog.schema` are used (a test
checks it), so regenerate after changing the schema.
"""

from __future__ import annotations

import json
from pathlib import Path
from xml.sax.saxutils import quoteattr

HERE = Path(__file__).resolve().parent
ROTORS = 6
COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]

# tab title -> plots; a plot is (title, [(topic, field path), ...]); field path like "position[0]"
TABS: list[tuple[str, list[tuple[str, list[tuple[str, str]]]]]] = [
    ("Position", [(f"{axis} (m)", [("/truth", f"position[{i}]"), ("/measurement", f"position[{i}]"),
                                   ("/reference", f"position[{i}]")]) for i, axis in enumerate("NED")]),
    ("Attitude", [(f"{name} (rad)", [("/truth", f"euler[{i}]"), ("/measurement", f"euler[{i}]"),
                                     ("/reference", f"euler[{i}]")]) for i, name in enumerate(("roll", "pitch", "yaw"))]),
    ("Disturbances", [(f"sigma_rho {axis} (m/s^2)", [("/estimate/translation", f"sigma_rho[{i}]"),
                                                      ("/truth", f"disturbance_translation[{i}]")]) for i, axis in enumerate("NED")]
     + [(f"varsigma_xi {name} (rad/s^2)", [("/estimate/rotation", f"varsigma_xi[{i}]"), ("/truth", f"disturbance_rotation[{i}]")])
        for i, name in enumerate(("roll", "pitch", "yaw"))]),
    ("Rotors", [("modelled rotor speeds (rad/s)", [("/rotor_speed/model", f"rad_s[{j}]") for j in range(ROTORS)]),
                ("true rotor speeds (rad/s, simulation)", [("/truth", f"rotor_speeds[{j}]") for j in range(ROTORS)]),
                ("PWM (us)", [("/command", f"pwm_us[{j}]") for j in range(ROTORS)])]),
    ("Detector", [("Vdot and threshold", [("/detector", "vdot"), ("/detector", "threshold")]),
                  ("per-model |varsigma_xi| (rad/s^2)", [("/detector", f"sigma_norms[{j}]") for j in range(ROTORS + 1)]),
                  ("mode", [("/detector", "mode"), ("/detector", "isolated_rotor"), ("/command", "mode")])]),
    ("Timing and link", [("tick period, latency, compute (s)", [("/timing", "period_s"), ("/timing", "latency_s"),
                                                                 ("/timing", "compute_s")]),
                         ("link errors (cumulative)", [("/link", "rx_errors"), ("/link", "rx_dropped"),
                                                       ("/link", "mocap_rejected"), ("/link", "watchdog_events")]),
                         ("bridge: last command age (ms)", [("/bridge_status", "last_command_age_ms")])]),
]


def _split(field: str) -> tuple[str, list[str]]:
    """"position[0]" -> ("position", ["0"])."""
    name, _, rest = field.partition("[")
    idx = [p.rstrip("]") for p in ("[" + rest).split("[") if p] if rest else []
    return name, idx


def plotjuggler_name(topic: str, field: str) -> str:
    name, idx = _split(field)
    return f"{topic}/{name}" + "".join(f"[{i}]" for i in idx)


def foxglove_path(topic: str, field: str) -> str:
    name, idx = _split(field)
    return f"{topic}.{name}" + "".join(f"[{i}]" for i in idx)


def plotjuggler_layout() -> str:
    out = ["<?xml version='1.0' encoding='UTF-8'?>", "<root>", ' <tabbed_widget name="Main Window" parent="main_window">']
    for title, plots in TABS:
        out.append(f'  <Tab containers="1" tab_name={quoteattr(title)}>')
        out.append("   <Container>")
        sizes = ";".join([f"{1 / len(plots):.6f}"] * len(plots))
        out.append(f'    <DockSplitter count="{len(plots)}" orientation="-" sizes="{sizes}">')
        for plot_title, series in plots:
            out.append(f"     <DockArea name={quoteattr(plot_title)}>")
            out.append('      <plot flip_x="false" flip_y="false" mode="TimeSeries" style="Lines">')
            out.append('       <range bottom="0" left="0" right="1" top="1"/>')
            out.append("       <limitY/>")
            for k, (topic, field) in enumerate(series):
                out.append(f"       <curve color=\"{COLORS[k % len(COLORS)]}\" name={quoteattr(plotjuggler_name(topic, field))}/>")
            out.append("      </plot>")
            out.append("     </DockArea>")
        out.append("    </DockSplitter>")
        out.append("   </Container>")
        out.append("  </Tab>")
    out.append('  <currentTabIndex index="0"/>')
    out.append(" </tabbed_widget>")
    out.append(" <use_relative_time_offset enabled=\"1\"/>")
    out.append(" <!-- - - - - - - - - - - - - - - -->")
    out.append(" <Plugins/>")
    out.append(" <customMathEquations/>")
    out.append(" <snippets/>")
    out.append("</root>")
    return "\n".join(out) + "\n"


def _stack(ids: list, direction: str):
    """Binary split tree (Foxglove's mosaic) of equal parts."""
    if len(ids) == 1:
        return ids[0]
    return {"first": ids[0], "second": _stack(ids[1:], direction), "direction": direction,
            "splitPercentage": 100.0 / len(ids)}


def foxglove_layout() -> dict:
    config: dict = {}
    tabs = []
    n = 0
    for title, plots in TABS:
        ids = []
        for plot_title, series in plots:
            n += 1
            pid = f"Plot!ehgo{n:02d}"
            config[pid] = {
                "title": plot_title,
                "paths": [{"value": foxglove_path(t, f), "enabled": True, "timestampMethod": "receiveTime",
                           "label": foxglove_path(t, f)} for t, f in series],
                "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating",
                "showPlotValuesInLegend": False, "isSynced": True, "xAxisVal": "timestamp", "sidebarDimension": 240,
            }
            ids.append(pid)
        tabs.append({"title": title, "layout": _stack(ids, "column")})
    config["Log!ehgolog"] = {"searchTerms": [], "minLogLevel": 1, "topicToRender": "/log"}
    config["RawMessages!ehgoevent"] = {"topicPath": "/event", "diffEnabled": False, "diffMethod": "custom",
                                       "diffTopicPath": "", "showFullMessageForDiff": False}
    tabs.append({"title": "Events and log", "layout": {"first": "RawMessages!ehgoevent", "second": "Log!ehgolog",
                                                       "direction": "column", "splitPercentage": 35}})
    config["Tab!ehgomain"] = {"activeTabIdx": 0, "tabs": tabs}
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1},
            "layout": "Tab!ehgomain"}


def topics_used() -> set[str]:
    return {t for _, plots in TABS for _, series in plots for t, _ in series} | {"/log", "/event"}


def main() -> None:
    (HERE / "plotjuggler-layout.xml").write_text(plotjuggler_layout())
    (HERE / "foxglove-layout.json").write_text(json.dumps(foxglove_layout(), indent=2) + "\n")
    print(f"wrote {HERE / 'plotjuggler-layout.xml'} and {HERE / 'foxglove-layout.json'}")


if __name__ == "__main__":
    main()
