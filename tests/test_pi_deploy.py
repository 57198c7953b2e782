"""The Raspberry Pi deployment files (tools/pi/): shell scripts parse (bash -n), systemd units
parse and say what docs/deploy-pi.md promises, and the pre-flight command line in the
companion unit is one the real CLI accepts."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
from pathlib import Path

import pytest

from companion.cli import build_parser

PI = Path(__file__).resolve().parent.parent / "tools" / "pi"
UNITS = sorted(PI.glob("*.service"))
SCRIPTS = sorted(PI.glob("*.sh"))


def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """A systemd unit as {section: {key: [values]}} (keys repeat in systemd), with its
    syntax checked: sections in brackets, `Key=value` lines, comments, continuations."""
    sections: dict[str, dict[str, list[str]]] = {}
    current = None
    pending = ""
    for number, raw in enumerate(path.read_text().splitlines(), start=1):
        line = pending + raw.strip()
        pending = ""
        if line.endswith("\\"):
            pending = line[:-1] + " "
            continue
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            assert re.fullmatch(r"\[[A-Za-z]+\]", line), f"{path.name}:{number}: bad section {line!r}"
            current = sections.setdefault(line[1:-1], {})
            continue
        assert current is not None, f"{path.name}:{number}: a key before any section"
        key, sep, value = line.partition("=")
        assert sep and re.fullmatch(r"[A-Za-z][A-Za-z0-9]*", key), f"{path.name}:{number}: not Key=value: {line!r}"
        current.setdefault(key, []).append(value)
    assert not pending, f"{path.name}: ends in a continuation"
    return sections


def env_file(name: str) -> dict[str, str]:
    out = {}
    for line in (PI / name).read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            key, _, value = line.partition("=")
            out[key] = value
    return out


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_shell_scripts_parse_and_are_executable(script):
    result = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0, result.stderr
    assert os.access(script, os.X_OK) and script.read_text().startswith("#!/usr/bin/env bash\n")
    assert "set -euo pipefail" in script.read_text()


def test_units_parse_start_restart_and_log_as_documented():
    assert {p.name for p in UNITS} == {"micro-xrce-dds-agent.service", "ehgo-companion.service",
                                       "companion-governor.service"}
    units = {p.name: parse_unit(p) for p in UNITS}
    for name, unit in units.items():
        assert unit["Unit"]["Description"] and unit["Service"]["ExecStart"], name
        assert all(cmd.split()[0].startswith("/") for cmd in unit["Service"]["ExecStart"]), name
    agent, companion = units["micro-xrce-dds-agent.service"], units["ehgo-companion.service"]
    assert agent["Service"]["Restart"] == ["always"] and agent["Install"]["WantedBy"] == ["multi-user.target"]
    assert "serial --dev ${AGENT_DEVICE} -b ${AGENT_BAUD}" in agent["Service"]["ExecStart"][0]
    assert env_file("agent.env")["AGENT_BAUD"] == "921600"
    # the companion arms the vehicle: restarted after a crash only, never started at boot
    assert companion["Service"]["Restart"] == ["on-failure"]
    assert set(companion["Service"]["RestartPreventExitStatus"][0].split()) == {"0", "2", "3"}
    assert "WantedBy" not in companion.get("Install", {})
    assert "XDG_CACHE_HOME=/var/cache/ehgo-companion" in companion["Service"]["Environment"]
    assert companion["Service"]["CacheDirectory"] == ["ehgo-companion"]
    for unit in (agent, companion):
        assert unit["Service"]["User"] == ["companion"] and "dialout" in unit["Service"]["SupplementaryGroups"][0]
        assert unit["Service"]["StandardOutput"] == ["journal"]
    assert "Storage=persistent" in (PI / "journald-ehgo-companion.conf").read_text()
    # what the companion unit starts exists in the tree
    start = companion["Service"]["ExecStart"][0]
    assert start == "/opt/ehgo-companion/src/tools/pi/companion-run.sh" and os.access(PI / "companion-run.sh", os.X_OK)


def test_the_units_command_lines_are_accepted_by_the_cli():
    env = env_file("companion.env")
    pre = parse_unit(PI / "ehgo-companion.service")["Service"]["ExecStartPre"][0]
    argv = shlex.split(re.sub(r"\$\{(\w+)\}", lambda m: env[m.group(1)], pre))
    assert argv[0].endswith("/companion") and argv[1] == "doctor"
    args = build_parser("doctor").parse_args(argv[1:])
    assert args.fc == env["COMPANION_DOCTOR_FC"] and str(args.params) == "/etc/ehgo-companion/vehicle.params"
    assert args.mission == env["COMPANION_MISSION"]  # (a landing mission: its deck is checked too)
    run = (PI / "companion-run.sh").read_text()
    body = run[run.index("companion run"):].replace("\\\n", " ")
    words = shlex.split(body.splitlines()[0])
    values = {"$COMPANION_FC": env["COMPANION_FC"], "$COMPANION_MOCAP": env["COMPANION_MOCAP"],
              "$COMPANION_VEHICLE": env["COMPANION_VEHICLE"], "$COMPANION_MISSION": env["COMPANION_MISSION"],
              "$LOG_DIR/flight-$stamp.mcap": "/x.mcap", "$LOG_DIR/flight-$stamp.json": "/x.json"}
    args = build_parser("run").parse_args([values.get(w, w) for w in words[1:]])
    assert args.fc == env["COMPANION_FC"] and args.mission == env["COMPANION_MISSION"]


def test_install_script_refuses_a_32_bit_system_before_touching_anything(tmp_path):
    """On a 32-bit user space (uname and getconf faked), as root (id faked), it stops at the
    checks; every command that would change the system is a shim that records its call."""
    calls = tmp_path / "calls"
    for name, out in (("uname", "armv7l"), ("getconf", "32"), ("id", "0")):
        (tmp_path / name).write_text(f"#!/bin/sh\necho {out}\n")
    for name in ("apt-get", "systemctl", "useradd", "usermod", "install", "rsync", "cp", "sed", "cmake", "git",
                 "python3", "runuser", "ldconfig"):
        (tmp_path / name).write_text(f"#!/bin/sh\necho {name} >> {calls}\nexit 99\n")
    for shim in tmp_path.iterdir():
        shim.chmod(0o755)
    repo = PI.parent.parent
    result = subprocess.run(["bash", str(PI / "install.sh"), "--src", str(repo)], capture_output=True, text=True,
                            timeout=30, env={**os.environ, "PATH": f"{tmp_path}:{os.environ['PATH']}"})
    assert result.returncode == 1
    assert "a 64-bit OS on aarch64 is required (found armv7l, 32-bit user space)" in result.stderr
    assert "numba wheels" in result.stderr and not calls.exists()


def test_cyclonedds_home_lays_debians_split_library_out_as_one_prefix(tmp_path):
    """On Debian's layout (a fake root with the files cyclonedds-dev and cyclonedds-tools
    install), the prefix has what the binding's source build looks for in CYCLONEDDS_HOME."""
    triplet = subprocess.run("dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || gcc -dumpmachine", shell=True,
                             capture_output=True, text=True, timeout=30).stdout.strip()
    root, prefix = tmp_path / "root", tmp_path / "home"
    files = ["usr/include/dds/dds.h", f"usr/include/{triplet}/dds/features.h", "usr/include/idl/tree.h",
             f"usr/lib/{triplet}/libddsc.so.0debian", f"usr/lib/{triplet}/libcycloneddsidl.so.0", "usr/bin/idlc"]
    for f in files:
        (root / f).parent.mkdir(parents=True, exist_ok=True)
        (root / f).write_text(f)
    (root / f"usr/lib/{triplet}/libddsc.so").symlink_to("libddsc.so.0debian")
    (root / f"usr/lib/{triplet}/libcycloneddsidl.so").symlink_to("libcycloneddsidl.so.0")
    script = PI / "cyclonedds-home.sh"
    result = subprocess.run([str(script), str(prefix), str(root)], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0, result.stderr
    for path, content in (("include/dds/dds.h", "usr/include/dds/dds.h"),
                          ("include/dds/features.h", f"usr/include/{triplet}/dds/features.h"),
                          ("include/idl/tree.h", "usr/include/idl/tree.h"),
                          ("lib/libddsc.so", f"usr/lib/{triplet}/libddsc.so.0debian"),
                          ("lib/libcycloneddsidl.so", f"usr/lib/{triplet}/libcycloneddsidl.so.0"),
                          ("bin/idlc", "usr/bin/idlc")):
        assert (prefix / path).read_text() == content, path
    (root / "usr/include/dds/dds.h").unlink()
    result = subprocess.run([str(script), str(prefix), str(root)], capture_output=True, text=True, timeout=30)
    assert result.returncode == 1 and "install cyclonedds-dev" in result.stderr
