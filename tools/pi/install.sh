#!/usr/bin/env bash
# Install the companion on a Raspberry Pi beside a Pixhawk, end to end (docs/deploy-pi.md):
#
#   sudo tools/pi/install.sh [--vehicle NAME|PATH] [--arm-without-rc] [--no-agent] [--no-dds]
#                            [--no-pi-config] [--src DIR]
#
# 1. checks: 64-bit OS on aarch64 (32-bit Raspberry Pi OS has no numba wheels), Python >= 3.11;
# 2. the Pi's UART for TELEM2 (config.txt: enable_uart=1, dtoverlay=disable-bt; no serial
#    console; Bluetooth's UART service off): needs a reboot when it changed anything;
# 3. a `companion` system user, the code in /opt/ehgo-companion/src, a venv in
#    /opt/ehgo-companion/venv with every dependency from wheels only (pip --only-binary);
# 4. Cyclone DDS for the DDS link: Debian's C library (cyclonedds-dev 0.10.2) and the
#    matching Python binding built from source against it through a CYCLONEDDS_HOME prefix
#    of symlinks (no aarch64 wheel exists) (--no-dds skips it);
# 5. the Micro XRCE-DDS Agent v2.4.3 built from source into /usr/local (v3 does not talk to
#    PX4's client) (--no-agent skips it);
# 6. /etc/ehgo-companion: agent.env, companion.env (kept if present), the vehicle file and
#    its PX4 parameter file (`companion px4-params`, to load into the flight controller);
# 7. the numba kernels compiled now, as the service user, into /var/cache/ehgo-companion
#    (the service never compiles: minutes on a Pi);
# 8. systemd: the agent and the CPU governor enabled at boot, the companion installed but
#    never started at boot (it arms the vehicle), journald kept on disk.
#
# Idempotent: run it again after `git pull` to update. Exit code non-zero on any failure.
set -euo pipefail

AGENT_VERSION="v2.4.3"
CYCLONEDDS_VERSION="0.10.2"          # must match Debian bookworm's cyclonedds-dev minor series
PREFIX=/opt/ehgo-companion
ETC=/etc/ehgo-companion
CACHE=/var/cache/ehgo-companion
STATE=/var/lib/ehgo-companion
CYCLONEDDS_HOME=/opt/cyclonedds-home
SERVICE_USER=companion

SRC="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
VEHICLE=hex550
ARM_WITHOUT_RC=0
WITH_AGENT=1
WITH_DDS=1
PI_CONFIG=1

usage() { sed -n '2,25p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }
say() { printf '\n== %s\n' "$*"; }
die() { printf 'install.sh: %s\n' "$*" >&2; exit 1; }

while [ $# -gt 0 ]; do
    case "$1" in
        --vehicle) VEHICLE="${2:?--vehicle needs a name or path}"; shift 2 ;;
        --arm-without-rc) ARM_WITHOUT_RC=1; shift ;;
        --no-agent) WITH_AGENT=0; shift ;;
        --no-dds) WITH_DDS=0; shift ;;
        --no-pi-config) PI_CONFIG=0; shift ;;
        --src) SRC="$(cd "${2:?--src needs a directory}" && pwd)"; shift 2 ;;
        -h|--help) usage 0 ;;
        *) printf 'install.sh: unknown option %s\n' "$1" >&2; usage 2 ;;
    esac
done

# -- 1. checks ---------------------------------------------------------------------------------
say "checks"
[ "$(id -u)" -eq 0 ] || die "run as root (sudo $0)"
[ -f "$SRC/pyproject.toml" ] && [ -d "$SRC/companion" ] || die "$SRC is not the companion's source tree (--src)"
arch="$(uname -m)"
bits="$(getconf LONG_BIT)"
if [ "$arch" != "aarch64" ] || [ "$bits" != "64" ]; then
    die "a 64-bit OS on aarch64 is required (found $arch, ${bits}-bit user space): 32-bit Raspberry Pi OS has no numba wheels; flash the 64-bit Raspberry Pi OS (bookworm)"
fi
. /etc/os-release
[ "${VERSION_CODENAME:-}" = "bookworm" ] || echo "warning: tested for Debian/Raspberry Pi OS bookworm, this is ${PRETTY_NAME:-unknown}"
python3 - <<'PY' || die "Python 3.11 or newer is required"
import sys
sys.exit(sys.version_info < (3, 11))
PY
REBOOT=0

# -- 2. the UART to the flight controller -------------------------------------------------------
if [ "$PI_CONFIG" -eq 1 ]; then
    say "Raspberry Pi UART (TELEM2 link)"
    CONFIG_TXT=/boot/firmware/config.txt
    [ -f "$CONFIG_TXT" ] || CONFIG_TXT=/boot/config.txt
    [ -f "$CONFIG_TXT" ] || die "no config.txt in /boot/firmware or /boot: not a Raspberry Pi OS image? (--no-pi-config)"
    for line in "enable_uart=1" "dtoverlay=disable-bt"; do
        if ! grep -qxF "$line" "$CONFIG_TXT"; then
            printf '\n# ehgo-companion: PL011 UART on GPIO14/15 for the Pixhawk (docs/deploy-pi.md)\n%s\n' "$line" >> "$CONFIG_TXT"
            echo "added $line to $CONFIG_TXT"
            REBOOT=1
        fi
    done
    CMDLINE="$(dirname "$CONFIG_TXT")/cmdline.txt"
    if [ -f "$CMDLINE" ] && grep -qE 'console=(serial0|ttyAMA0),[0-9]+' "$CMDLINE"; then
        sed -i -E 's/ ?console=(serial0|ttyAMA0),[0-9]+//' "$CMDLINE"
        echo "removed the serial console from $CMDLINE"
        REBOOT=1
    fi
    systemctl disable --now hciuart.service 2>/dev/null || true
    systemctl disable --now serial-getty@ttyAMA0.service serial-getty@serial0.service 2>/dev/null || true
fi

# -- 3. user, code, venv (wheels only) ------------------------------------------------------------
say "packages, user and code"
export DEBIAN_FRONTEND=noninteractive
apt-get update
apt-get install -y --no-install-recommends python3-venv python3-dev git rsync ca-certificates
if ! id "$SERVICE_USER" >/dev/null 2>&1; then
    useradd --system --home-dir "$STATE" --shell /usr/sbin/nologin --groups dialout "$SERVICE_USER"
fi
usermod -a -G dialout "$SERVICE_USER"
install -d -o root -g root -m 0755 "$PREFIX" "$ETC"
install -d -o "$SERVICE_USER" -g "$SERVICE_USER" -m 0755 "$CACHE" "$STATE" "$STATE/flights"
rsync -a --delete --exclude .git --exclude .venv --exclude '__pycache__' --exclude '*.mcap' "$SRC/" "$PREFIX/src/"
[ -d "$PREFIX/venv" ] || python3 -m venv "$PREFIX/venv"
PIP="$PREFIX/venv/bin/pip"
"$PIP" install --upgrade pip
# every runtime dependency from a wheel: a source build here would mean a missing aarch64 wheel
"$PREFIX/venv/bin/python" - "$PREFIX/src/pyproject.toml" > "$PREFIX/requirements.txt" <<'PY'
import sys, tomllib
print("\n".join(tomllib.load(open(sys.argv[1], "rb"))["project"]["dependencies"]))
PY
"$PIP" install --only-binary=:all: -r "$PREFIX/requirements.txt"
"$PIP" install --no-deps --no-build-isolation -e "$PREFIX/src" || "$PIP" install --no-deps -e "$PREFIX/src"

# -- 4. Cyclone DDS: Debian's C library, the binding built against it -----------------------------
if [ "$WITH_DDS" -eq 1 ]; then
    say "Cyclone DDS $CYCLONEDDS_VERSION (C library from Debian, Python binding from source)"
    apt-get install -y --no-install-recommends cyclonedds-dev cyclonedds-tools build-essential
    have="$(dpkg-query -W -f='${Version}' cyclonedds-dev)"
    case "$have" in "$CYCLONEDDS_VERSION"*) ;; *) die "cyclonedds-dev is $have, the binding pinned here is $CYCLONEDDS_VERSION: change CYCLONEDDS_VERSION to the same minor series" ;; esac
    # one prefix of symlinks into Debian's split layout; it must stay: the binding loads
    # libddsc.so from CYCLONEDDS_HOME/lib at run time
    "$PREFIX/src/tools/pi/cyclonedds-home.sh" "$CYCLONEDDS_HOME"
    CYCLONEDDS_HOME="$CYCLONEDDS_HOME" "$PIP" install --no-binary cyclonedds "cyclonedds==$CYCLONEDDS_VERSION"
    "$PREFIX/venv/bin/python" -c "import cyclonedds.domain as d; d.DomainParticipant(0); print('cyclonedds binding loads and joins domain 0')"
fi

# -- 5. the Micro XRCE-DDS Agent --------------------------------------------------------------------
if [ "$WITH_AGENT" -eq 1 ]; then
    say "Micro XRCE-DDS Agent $AGENT_VERSION"
    MARKER=/usr/local/share/micro-xrce-dds-agent.version
    if [ -x /usr/local/bin/MicroXRCEAgent ] && [ "$(cat "$MARKER" 2>/dev/null)" = "$AGENT_VERSION" ]; then
        echo "already built"
    else
        apt-get install -y --no-install-recommends build-essential cmake git
        BUILD="$(mktemp -d)"
        git clone --depth 1 -b "$AGENT_VERSION" https://github.com/eProsima/Micro-XRCE-DDS-Agent.git "$BUILD/agent"
        # the superbuild fetches and builds its own Fast DDS: about an hour on a Pi 4, and
        # more than 2 GB of memory with -j4: -j2 (add swap on a 2 GB Pi)
        cmake -S "$BUILD/agent" -B "$BUILD/build" -DCMAKE_BUILD_TYPE=Release
        cmake --build "$BUILD/build" -j2
        cmake --install "$BUILD/build"
        ldconfig /usr/local/lib
        install -d /usr/local/share
        echo "$AGENT_VERSION" > "$MARKER"
        rm -rf "$BUILD"
    fi
fi

# -- 6. configuration -------------------------------------------------------------------------------
say "configuration in $ETC"
for f in agent.env companion.env; do
    if [ -f "$ETC/$f" ]; then echo "kept $ETC/$f"; else install -m 0644 "$PREFIX/src/tools/pi/$f" "$ETC/$f"; fi
done
if [ -f "$VEHICLE" ]; then cp "$VEHICLE" "$ETC/vehicle.toml";
else cp "$PREFIX/src/companion/vehicles/$VEHICLE.toml" "$ETC/vehicle.toml" 2>/dev/null || die "no vehicle $VEHICLE"; fi
if grep -q '^extends' "$ETC/vehicle.toml"; then
    echo "note: $ETC/vehicle.toml extends another file; keep it resolvable (a shipped name, or an absolute path)"
fi
rc_flag=()
[ "$ARM_WITHOUT_RC" -eq 1 ] && rc_flag=(--arm-without-rc)
"$PREFIX/venv/bin/companion" px4-params "$ETC/vehicle.toml" -o "$ETC/vehicle.params" "${rc_flag[@]}"

# -- 7. numba kernels, compiled now into the service's cache ----------------------------------------
say "compiling the flight kernels (minutes on a Pi, once)"
warm() {
    runuser -u "$SERVICE_USER" -- env XDG_CACHE_HOME="$CACHE" HOME="$STATE" "$PREFIX/venv/bin/python" - "$ETC/vehicle.toml" <<'PY'
import sys, time
t = time.perf_counter()
from companion.config.mission import load_mission
from companion.config.vehicle import load_vehicle
from companion.flight.session import FlightSession, controller_options
vehicle = load_vehicle(sys.argv[1])
for name in ("mission-hover", "mission-ch3"):
    mission = load_mission(name)
    FlightSession(vehicle, mission, controller_options(mission, vehicle)).warm_up()
print(f"kernels ready in {time.perf_counter() - t:.1f} s")
PY
}
warm
warm   # the second load must come from the cache: seconds, not minutes

# -- 8. systemd ---------------------------------------------------------------------------------------
say "systemd units"
install -m 0644 "$PREFIX/src/tools/pi/micro-xrce-dds-agent.service" "$PREFIX/src/tools/pi/ehgo-companion.service" \
    "$PREFIX/src/tools/pi/companion-governor.service" /etc/systemd/system/
install -d /etc/systemd/journald.conf.d /var/log/journal
install -m 0644 "$PREFIX/src/tools/pi/journald-ehgo-companion.conf" /etc/systemd/journald.conf.d/ehgo-companion.conf
systemctl restart systemd-journald
systemctl daemon-reload
systemctl enable --now companion-governor.service
if [ "$WITH_AGENT" -eq 1 ]; then systemctl enable --now micro-xrce-dds-agent.service; fi
# the companion arms the vehicle: installed, never enabled at boot

say "done"
cat <<EOF
Next:
  1. $( [ "$REBOOT" -eq 1 ] && echo "reboot (the UART settings changed)" || echo "no reboot needed" )
  2. load $ETC/vehicle.params into the flight controller (QGroundControl: Parameters >
     Tools > Load from file) and reboot it
  3. edit $ETC/companion.env (links, mocap address, mission)
  4. before every flight:  sudo -u $SERVICE_USER $PREFIX/venv/bin/companion doctor \\
         --fc <MAVLink link> --mocap <HOST:PORT> --vehicle $ETC/vehicle.toml --mission <mission> --params $ETC/vehicle.params
  5. fly:                  sudo systemctl start ehgo-companion; journalctl -fu ehgo-companion
     flight logs:          $STATE/flights
EOF
