#!/usr/bin/env bash
# The system packages the test suite needs besides Python's: eProsima Fast DDS (the DDS of the
# Micro XRCE-DDS Agent that bridges PX4) and fastddsgen, from Debian, for the interoperability
# test (tests/test_dds_fastdds_interop.py). Does nothing when they are there already.
set -euo pipefail
if command -v fastddsgen >/dev/null 2>&1 && [ -d /usr/include/fastdds ] && command -v g++ >/dev/null 2>&1; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "install-fastdds: no apt-get here; install Fast DDS 2.x, fastddsgen and g++ by hand" >&2
    exit 1
fi
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
PKGS="libfastrtps-dev libfastcdr-dev fastddsgen g++"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get install -y -q $PKGS >/dev/null 2>&1 || { $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q $PKGS >/dev/null; }
