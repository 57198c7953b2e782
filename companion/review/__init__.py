"""Flight review: MCAP flight logs -> a report, metrics, comparisons; log recovery.

One concept per module:
- `records`: MCAP records straight from the file's bytes, tolerant of a cut-off file;
- `decode`: one channel's JSON messages -> numpy columns (template-matching kernel);
- `reader`: a log -> `FlightData` (per-channel columns, metadata, attachments);
- `metrics`: the simulator's metrics from a log (`companion.flight.metrics`);
- `decimate`: long series reduced for display;
- `figures`: the report's sections (matplotlib figures, tables, notes);
- `summary`: the short text summary;
- `html`: the self-contained HTML report;
- `recover`: rewrite a cut-off log as a finished one;
- `strict_json`: metrics and summary files as strict JSON (null for a metric not computed);
- `cli` (`companion review`), `log_cli` (`companion log recover | info`).
"""
