#!/usr/bin/env bash
# Set-up, then the product: server + dashboard + two simulated vehicles, on SQLite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python scripts/demo.py "$@"
