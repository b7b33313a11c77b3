#!/usr/bin/env bash
# A throw-away PostgreSQL server for the store's tests and benches: one cluster in a temporary
# directory, on a loopback port, trust authentication, superuser `swarmgear`.
#
#   scripts/postgres.sh start     start it (installing Debian's postgresql when no server is
#                                 installed; needs root); prints the URL. Idempotent.
#   scripts/postgres.sh url       print the URL (fails when not started)
#   scripts/postgres.sh pause     stop the server, keeping its data (fault tests)
#   scripts/postgres.sh resume    start a paused server again
#   scripts/postgres.sh restart   pause + resume
#   scripts/postgres.sh stop      stop it and remove its data
#
#   export SWARMGEAR_TEST_POSTGRES=$(scripts/postgres.sh start)
#
# Environment: SWARMGEAR_PG_PORT (default 54329); the state (url, data dir) is kept in
# ${TMPDIR:-/tmp}/swarmgear-pg-PORT. PostgreSQL refuses to run as root: as root the server runs
# as the `postgres` user the package creates; otherwise as the current user.
set -euo pipefail

port=${SWARMGEAR_PG_PORT:-54329}
state=${TMPDIR:-/tmp}/swarmgear-pg-$port
url="postgres://swarmgear@127.0.0.1:$port/postgres"

bindir() {
    local version
    version=$(ls /usr/lib/postgresql 2>/dev/null | sort -V | tail -n 1 || true)
    if [[ -z "$version" || ! -x /usr/lib/postgresql/$version/bin/initdb ]]; then
        if [[ $(id -u) -ne 0 ]]; then
            echo "postgres.sh: no PostgreSQL server under /usr/lib/postgresql; install it as root:" \
                "apt-get install -y postgresql" >&2
            exit 1
        fi
        echo "postgres.sh: installing PostgreSQL from Debian" >&2
        DEBIAN_FRONTEND=noninteractive apt-get update -qq >&2
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >&2
        version=$(ls /usr/lib/postgresql | sort -V | tail -n 1)
    fi
    echo "/usr/lib/postgresql/$version/bin"
}

# Runs a command line as the cluster's owner.
as_owner() {
    if [[ $(id -u) -eq 0 ]]; then
        su postgres -s /bin/bash -c "$1"
    else
        bash -c "$1"
    fi
}

data_dir() {
    [[ -f "$state/dir" ]] && cat "$state/dir"
}

running() {
    local dir
    dir=$(data_dir) || return 1
    [[ -d "$dir/data" ]] && as_owner "$(bindir)/pg_ctl -D '$dir/data' status" >/dev/null 2>&1
}

server_start() {
    local dir=$1 bin
    bin=$(bindir)
    as_owner "$bin/pg_ctl -D '$dir/data' -l '$dir/log' -w -t 60 \
        -o \"-p $port -k '$dir' -c listen_addresses=127.0.0.1 -c fsync=off\" start" >/dev/null
}

start() {
    if running; then
        echo "$url"
        return
    fi
    local dir bin
    bin=$(bindir)
    dir=$(data_dir || true)
    if [[ -z "$dir" || ! -d "$dir/data" ]]; then
        dir=$(mktemp -d "${TMPDIR:-/tmp}/swarmgear-pg-data.XXXXXX")
        if [[ $(id -u) -eq 0 ]]; then chown postgres "$dir"; fi
        as_owner "$bin/initdb -D '$dir/data' -A trust -U swarmgear >/dev/null"
        mkdir -p "$state"
        echo "$dir" >"$state/dir"
        echo "$url" >"$state/url"
    fi
    if ! server_start "$dir"; then
        echo "postgres.sh: the server did not start; its log:" >&2
        cat "$dir/log" >&2 || true
        exit 1
    fi
    echo "$url"
}

pause() {
    local dir
    if running; then
        dir=$(data_dir)
        as_owner "$(bindir)/pg_ctl -D '$dir/data' -m fast -w stop" >/dev/null
    fi
}

stop() {
    local dir
    pause
    if dir=$(data_dir); then
        rm -rf "$dir"
    fi
    rm -rf "$state"
}

case "${1:-}" in
    start | resume) start ;;
    url)
        if [[ -f "$state/url" ]]; then cat "$state/url"; else
            echo "postgres.sh: not started (scripts/postgres.sh start)" >&2
            exit 1
        fi
        ;;
    pause) pause ;;
    restart) pause && start ;;
    stop) stop ;;
    *)
        echo "usage: $0 start|url|pause|resume|restart|stop" >&2
        exit 2
        ;;
esac
