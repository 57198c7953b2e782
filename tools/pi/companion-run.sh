#!/usr/bin/env bash
# Start one companion mission with a flight log named by the start time (systemd cannot
# put a date in ExecStart). Run by ehgo-companion.service; settings from companion.env.
set -euo pipefail
: "${COMPANION_FC:?set in /etc/ehgo-companion/companion.env}"
: "${COMPANION_MOCAP:?set in /etc/ehgo-companion/companion.env}"
: "${COMPANION_VEHICLE:?set in /etc/ehgo-companion/companion.env}"
: "${COMPANION_MISSION:?set in /etc/ehgo-companion/companion.env}"
LOG_DIR="${COMPANION_LOG_DIR:-/var/lib/ehgo-companion/flights}"
mkdir -p "$LOG_DIR"
stamp="$(date -u +%Y%m%dT%H%M%SZ)"
exec /opt/ehgo-companion/venv/bin/companion run \
    --fc "$COMPANION_FC" --mocap "$COMPANION_MOCAP" \
    --vehicle "$COMPANION_VEHICLE" --mission "$COMPANION_MISSION" \
    --log "$LOG_DIR/flight-$stamp.mcap" --metrics "$LOG_DIR/flight-$stamp.json"
