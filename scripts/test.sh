#!/usr/bin/env bash
# Set-up plus the whole test suite: lint, format check, types, tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
ruff check .
ruff format --check .
mypy
python3 -m pytest
