#!/usr/bin/env bash
# Proves the gRPC contract from Python: builds swarmgear-server and the swarmgear CLI, creates a
# fresh venv with pinned packages from PyPI and installs the swarmgear package (client/python,
# stubs generated from proto/ at build time), runs its pytest suite (which starts its own
# servers), then starts a server with a studies store on an ephemeral loopback port, runs
# planner.py against it, stops the server with SIGTERM and checks that it shut down cleanly.
# Exits non-zero on any failure.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
venv="${SWARMGEAR_INTEROP_VENV:-$target/interop-venv}"
GRPC_VERSION=1.86.0
PINS=("grpcio==$GRPC_VERSION" "grpcio-health-checking==$GRPC_VERSION" "protobuf==7.37.0"
      "numpy==2.4.6" "pytest==9.2.0" "cryptography==51.0.1")

server="$target/debug/swarmgear-server"
cli="$target/debug/swarmgear"
# cargo is a no-op when the binaries are fresh; SWARMGEAR_INTEROP_NO_BUILD=1 reuses existing ones.
if [ ! -x "$server" ] || [ ! -x "$cli" ] || [ -z "${SWARMGEAR_INTEROP_NO_BUILD:-}" ]; then
    echo "== interop: building swarmgear-server and swarmgear"
    # The command the workspace tests build their binaries with (tests/lib.rs): after
    # `cargo test --workspace` it finds both fresh and builds nothing; a `-p` build would resolve
    # a different feature set and rebuild most of the tree.
    cargo test --workspace --locked --no-run --quiet --manifest-path "$root/Cargo.toml"
fi

echo "== interop: fresh python venv, the swarmgear package, grpcio $GRPC_VERSION"
rm -rf "$venv"
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check "${PINS[@]}" "$root/client/python"

logs="$(mktemp -d)"
server_pid=""
cleanup() {
    if [ -n "$server_pid" ] && kill -0 "$server_pid" 2>/dev/null; then
        kill -TERM "$server_pid" 2>/dev/null || true
        wait "$server_pid" 2>/dev/null || true
    fi
    rm -rf "$logs"
}
trap cleanup EXIT

status=0
echo "== interop: pytest client/python/tests (real servers)"
SWARMGEAR_SERVER="$server" SWARMGEAR_CLI="$cli" \
    "$venv/bin/python" -m pytest -q -p no:cacheprovider "$root/client/python/tests" || status=$?

store=()
if "$server" --help | grep -q -- '--store'; then
    store=(--store "sqlite://$logs/studies.db")
else
    echo "interop: this swarmgear-server has no --store; planner.py's study check will fail" >&2
fi
env -u SWARMGEAR_TOKEN -u SWARMGEAR_TOKEN_FILE "$server" --addr 127.0.0.1:0 "${store[@]}" \
    >"$logs/stdout" 2>"$logs/stderr" &
server_pid=$!

addr=""
for _ in $(seq 1 300); do
    line="$(head -n 1 "$logs/stdout" 2>/dev/null || true)"
    if [[ "$line" == "listening on "* ]]; then
        addr="${line#listening on }"
        break
    fi
    if ! kill -0 "$server_pid" 2>/dev/null; then
        break
    fi
    sleep 0.1
done
if [ -z "$addr" ]; then
    echo "interop: the server did not report its address" >&2
    cat "$logs/stderr" >&2
    exit 1
fi
echo "== interop: server at $addr"

SWARMGEAR_CLI="$cli" "$venv/bin/python" "$here/planner.py" --addr "$addr" || status=$?

kill -TERM "$server_pid"
server_status=0
wait "$server_pid" || server_status=$?
server_pid=""
if [ "$server_status" -ne 0 ]; then
    echo "interop: the server exited with status $server_status after SIGTERM" >&2
    status=1
fi
if [ "$status" -ne 0 ]; then
    echo "== interop: server log" >&2
    cat "$logs/stderr" >&2
fi
exit "$status"
