#!/usr/bin/env bash
# Start the whole app (web server + background worker) with embedded defaults:
#   ./run.sh [--host H] [--port P] [--data-dir DIR] [--workers N] ...
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/setup.sh
exec .venv/bin/python app.py "$@"
