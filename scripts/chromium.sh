#!/usr/bin/env bash
# Makes sure headless Chromium and ChromeDriver are installed for the dashboard's browser test
# (tests/dashboard.rs): Debian's chromium and chromium-driver packages, installed when missing
# (needs root). Nothing to start: the test starts chromedriver on a free loopback port itself
# and chromedriver starts Chromium. Prints the chromedriver path.
set -euo pipefail

driver=${SWARMGEAR_TEST_CHROMEDRIVER:-/usr/bin/chromedriver}
chromium=${SWARMGEAR_TEST_CHROMIUM:-/usr/bin/chromium}
if [[ ! -x "$driver" || ! -x "$chromium" ]]; then
    if [[ $(id -u) -ne 0 ]]; then
        echo "chromium.sh: no $chromium / $driver; install them as root:" \
            "apt-get install -y chromium chromium-driver" >&2
        exit 1
    fi
    echo "chromium.sh: installing Chromium and ChromeDriver from Debian" >&2
    DEBIAN_FRONTEND=noninteractive apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >&2
fi
"$chromium" --version >&2
echo "$driver"
