"""Digest of the px4_msgs message layouts the companion uses, per PX4 release branch.

    python tools/px4_msgs_digest.py PX4_MSGS_GIT_DIR [-o tests/data/px4_msgs_layouts.json] [--check]

Reads `msg/<Name>.msg` of each supported release branch (`release/1.16`, ...) of a
PX4/px4_msgs clone (a bare git directory works: files are read with `git show`), and writes
for each message its MESSAGE_VERSION and its fields (name, .msg type, array length) in
declaration order, with the commit each branch was read at. The digest is what
`tests/test_dds_layouts.py` checks the companion's types (`companion.links.dds.px4_msgs`)
against; the `.msg` files themselves are not shipped. `--check` compares a fresh digest with
the file instead of writing it (exit 1 on a difference).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

MESSAGES = ("ActuatorMotors", "OffboardControlMode", "VehicleCommand", "VehicleCommandAck", "VehicleStatus",
            "VehicleAttitude", "VehicleOdometry", "TimesyncStatus", "BatteryStatus", "ActuatorOutputs")
RELEASES = ("1.16", "1.17", "1.18")
_FIELD = re.compile(r"^(?P<type>[A-Za-z0-9_/]+)(\[(?P<len>\d+)\])?\s+(?P<name>[a-z_][a-z0-9_]*)$")
_CONSTANT = re.compile(r"^(?P<type>[A-Za-z0-9_]+)\s+(?P<name>[A-Z_][A-Z0-9_]*)\s*=\s*(?P<value>\S+)$")


def parse_msg(text: str) -> dict:
    """{'version': MESSAGE_VERSION (0 when absent), 'fields': [[name, type, length or None], ...]}."""
    version, fields = 0, []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        c = _CONSTANT.match(line)
        if c:
            if c["name"] == "MESSAGE_VERSION":
                version = int(c["value"])
            continue
        f = _FIELD.match(line)
        if not f:
            raise ValueError(f"cannot parse .msg line {raw!r}")
        fields.append([f["name"], f["type"], int(f["len"]) if f["len"] else None])
    return {"version": version, "fields": fields}


def digest(repo: Path) -> dict:
    def git(*args: str) -> str:
        return subprocess.run(["git", "--git-dir" if (repo / "HEAD").exists() else "-C", str(repo), *args],
                              check=True, capture_output=True, text=True).stdout

    out = {}
    for rel in RELEASES:
        branch = f"release/{rel}"
        out[rel] = {"commit": git("rev-parse", branch).strip(),
                    "messages": {m: parse_msg(git("show", f"{branch}:msg/{m}.msg")) for m in MESSAGES}}
    return out


def _dumps(d: dict) -> str:
    """JSON with one field a line (diffs between releases stay readable)."""
    text = json.dumps(d, indent=1)
    return re.sub(r"\[\s+(\"[^\"]+\"),\s+(\"[^\"]+\"),\s+(null|\d+)\s+\]", r"[\1, \2, \3]", text) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("repo", type=Path, help="a PX4/px4_msgs clone (bare or not)")
    p.add_argument("-o", "--output", type=Path, default=Path(__file__).resolve().parents[1] / "tests/data/px4_msgs_layouts.json")
    p.add_argument("--check", action="store_true", help="compare with the file instead of writing it")
    args = p.parse_args(argv)
    fresh = digest(args.repo)
    if args.check:
        same = json.loads(args.output.read_text()) == fresh
        print("digest matches" if same else f"digest differs from {args.output}")
        return 0 if same else 1
    args.output.write_text(_dumps(fresh))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
