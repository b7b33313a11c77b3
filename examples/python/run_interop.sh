#!/usr/bin/env bash
# Proves the gRPC contract from Python: builds swarmgear-server, creates a venv with pinned
# grpcio packages from PyPI, starts the server on an ephemeral loopback port, runs planner.py
# against it, then stops the server with SIGTERM and checks that it shut down cleanly.
# Exits non-zero on any failure.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
venv="${SWARMGEAR_INTEROP_VENV:-$target/interop-venv}"
GRPC_VERSION=1.86.0

echo "== interop: building swarmgear-server"
cargo build --locked -p swarmgear-server --bin swarmgear-server --manifest-path "$root/Cargo.toml"
server="$target/debug/swarmgear-server"

echo "== interop: python venv with grpcio $GRPC_VERSION"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    "grpcio==$GRPC_VERSION" "grpcio-tools==$GRPC_VERSION" "grpcio-health-checking==$GRPC_VERSION"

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

"$server" --addr 127.0.0.1:0 >"$logs/stdout" 2>"$logs/stderr" &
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

status=0
"$venv/bin/python" "$here/planner.py" --addr "$addr" || status=$?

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
