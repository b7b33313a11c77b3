#!/usr/bin/env bash
# Every test, on a fresh machine with only Rust installed: installs and starts what the tests
# need (a throw-away PostgreSQL cluster on a loopback port, and headless Chromium with
# ChromeDriver for the dashboard, from Debian's packages when missing), runs the workspace tests
# and the Python client's suite against the real server, and stops PostgreSQL again. `.ci/run`
# calls this script; CI=true makes a missing PostgreSQL or Chromium a failure rather than a skip.
# A SWARMGEAR_TEST_POSTGRES already set is used as it is (and left running).
set -euo pipefail
cd "$(dirname "$0")/.."

if [[ -z "${SWARMGEAR_TEST_POSTGRES:-}" ]]; then
    echo "== PostgreSQL: a throw-away cluster (scripts/postgres.sh)"
    SWARMGEAR_TEST_POSTGRES=$(scripts/postgres.sh start)
    trap 'scripts/postgres.sh stop >/dev/null 2>&1 || true' EXIT
fi
export SWARMGEAR_TEST_POSTGRES
echo "   at ${SWARMGEAR_TEST_POSTGRES}"

echo "== Chromium and ChromeDriver for the dashboard test (scripts/chromium.sh)"
SWARMGEAR_TEST_CHROMEDRIVER=$(scripts/chromium.sh)
export SWARMGEAR_TEST_CHROMEDRIVER

echo "== cargo test --workspace --locked --no-fail-fast"
# --no-fail-fast: every test binary runs and every failure is listed; the exit is still non-zero.
cargo test --workspace --locked --no-fail-fast

echo "== the Python client against the real server (stock pip, fresh venv)"
bash examples/python/run_interop.sh
