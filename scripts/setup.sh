#!/usr/bin/env bash
# Installs FlightMargin and its development tools into the current Python (idempotent).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install --quiet -e ".[dev]"
