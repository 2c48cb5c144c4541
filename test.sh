#!/usr/bin/env bash
# Run the whole test suite on this machine, installing what it needs first:
#   ./test.sh [pytest args]
set -euo pipefail
cd "$(dirname "$0")"
export DEBIAN_FRONTEND=noninteractive
# Debian's Chromium for the browser test (Playwright drives /usr/bin/chromium; no browser download).
if [ ! -x /usr/bin/chromium ] && [ "$(id -u)" = 0 ]; then
  apt-get update -qq && apt-get install -y -qq chromium >/dev/null
fi
# Redis for the distributed-queue tests (they skip with a message if it cannot be reached).
if command -v redis-server >/dev/null && ! (redis-cli -h 127.0.0.1 -p 6379 ping >/dev/null 2>&1); then
  redis-server --daemonize yes --bind 127.0.0.1 --port 6379 --save "" --appendonly no || true
fi
bash scripts/setup.sh
exec .venv/bin/python -m pytest -q "$@"
