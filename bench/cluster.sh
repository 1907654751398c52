#!/usr/bin/env bash
# Cluster throughput: analyses per minute with 1, 2 and 3 servers (one
# worker each, each pinned to a core) on one PostgreSQL, and one server
# with as many workers on SQLite for comparison. Needs PostgreSQL
# (Debian: apt-get install postgresql) and a release build.
# Usage: bench/cluster.sh [jobs per run] [busy|small]
# `busy`: a 20 x 101 table with a fine alpha scan on a fine time grid,
# about 0.24 s of CPU each; `small`: the same table with the default scan,
# about 30 ms, so that the queue's own cost shows.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=${1:-60}
kind=${2:-busy}
bin=$(realpath "${CTAFLOW_BIN:-target/release/ctaflow}")
[ -x "$bin" ] || cargo build --release --bin ctaflow
pgbin=$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1)
cores=$(nproc)
work=$(mktemp -d)
chmod 755 "$work"
pids=()
as_pg() { if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi; }
stop_nodes() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; pids=(); }
cleanup() { stop_nodes; as_pg "$pgbin/pg_ctl" -D "$work/pg" -m immediate stop >/dev/null 2>&1 || true; rm -rf "$work"; }
trap cleanup EXIT

mkdir "$work/pg"
[ "$(id -u)" = 0 ] && chown postgres "$work/pg"
as_pg "$pgbin/initdb" -D "$work/pg" -A trust -U ctaflow -E UTF8 --locale=C >/dev/null
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
as_pg "$pgbin/pg_ctl" -D "$work/pg" -l "$work/pg/server.log" -w \
  -o "-p $port -c listen_addresses=127.0.0.1 -c unix_socket_directories=$work/pg" start >/dev/null
sql() { "$pgbin/psql" -h 127.0.0.1 -p "$port" -U ctaflow -d "$1" -Atc "$2"; }

"$bin" phantom --phases 20 --output "$work/table.json" 2>/dev/null
python3 - "$work" "$kind" <<'PY'
import json, sys
w, kind = sys.argv[1], sys.argv[2]
options = {"harmonics": 8}
if kind == "busy":
    options.update(scan_points_per_decade=100, curve_points=2001)
json.dump({"areas": json.load(open(f"{w}/table.json")), "options": options},
          open(f"{w}/job.json", "w"))
PY

# start_node DIR CPU ARGS...: a server pinned to CPU; sets node_base to
# its base URL (not printed: a command substitution would wait for the
# server's end).
start_node() {
  local dir=$1 cpu=$2; shift 2
  local log
  log="$dir/log-$(date +%s%N)"
  taskset -c "$cpu" "$bin" serve --listen 127.0.0.1:0 --data-dir "$dir" --log-format json "$@" >/dev/null 2>"$log" &
  pids+=($!)
  for _ in $(seq 100); do grep -q '"listening"' "$log" 2>/dev/null && break; sleep 0.1; done
  node_base="http://$(grep -o '"addr":"[^"]*"' "$log" | head -1 | cut -d'"' -f4)"
}

# post BASE...: queues the jobs (each a new analysis), in turn to each server.
post() {
  local k=0 n=$#
  local bases=("$@")
  for _ in $(seq "$jobs"); do
    curl -sf -H 'content-type: application/json' --data-binary @"$work/job.json" \
      "${bases[$((k % n))]}/v1/analyses?allow_duplicate=true" >/dev/null
    k=$((k + 1))
  done
}

# fill DIR ARGS...: the queue filled by an API-only server, stopped before
# any worker starts, so that the span is the draining alone.
fill() {
  local dir=$1; shift
  start_node "$dir" 0 --workers 0 "$@"
  post "$node_base"
  stop_nodes
}

# One run on PostgreSQL with N servers, one worker each; the span is the
# first start to the last finish, as the store recorded them.
for n in 1 2 3; do
  db="bench$n"
  sql postgres "CREATE DATABASE $db" >/dev/null
  url="postgres://ctaflow@127.0.0.1:$port/$db"
  dir="$work/data$n"
  mkdir -p "$dir"
  fill "$dir" --database-url "$url"
  for i in $(seq 0 $((n - 1))); do
    start_node "$dir" $((i % cores)) --database-url "$url" --workers 1 --job-budget-seconds 600
  done
  until [ "$(sql "$db" "SELECT COUNT(*) FROM analyses WHERE status IN ('succeeded', 'failed')")" = "$jobs" ]; do
    sleep 0.2
  done
  span=$(sql "$db" "SELECT MAX(finished_ms) - MIN(started_ms) FROM analyses")
  failed=$(sql "$db" "SELECT COUNT(*) FROM analyses WHERE status = 'failed'")
  echo "postgres, $n server(s) x 1 worker: $jobs analyses ($failed failed) in $((span / 1000)).$(( (span % 1000) / 100 )) s, $((jobs * 60000 / span)) per minute"
  stop_nodes
done

# SQLite: one server with a worker per core.
dir="$work/sqlite"
mkdir -p "$dir"
fill "$dir"
start_node "$dir" "0-$((cores - 1))" --workers "$cores" --job-budget-seconds 600
until curl -sf "$node_base/metrics" | grep -qE '^ctaflow_analyses\{status="(succeeded|failed)"\} '"$jobs"'$'; do sleep 0.2; done
span=$(python3 -c 'import sqlite3, sys; print(sqlite3.connect(sys.argv[1]).execute("SELECT MAX(finished_ms) - MIN(started_ms) FROM analyses").fetchone()[0])' "$dir/ctaflow.db")
echo "sqlite, 1 server x $cores workers: $jobs analyses in $((span / 1000)).$(( (span % 1000) / 100 )) s, $((jobs * 60000 / span)) per minute"
