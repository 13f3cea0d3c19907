#!/usr/bin/env bash
# Set-up, then the product on a real example mission: is there enough battery for it?
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/flightmargin evaluate tests/data/missions/PX4-Autopilot__MC_mission_box.plan --vehicle paper-hexarotor "$@" || status=$?
exit "${status:-0}"
