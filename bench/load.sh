#!/usr/bin/env bash
# Load test: GET /v1/analyses/{id} while every worker is busy.
# Needs wrk (Debian: apt-get install wrk) and a release build.
# Usage: bench/load.sh [seconds] [connections] [table|study]
# `table`: an area-table analysis (20 phases x 101 positions); `study`: a
# study analysis of a phantom study posted by STOW-RS (10 phases x 271
# slices of 128x128), its result served without the contours.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-20}
conns=${2:-32}
kind=${3:-table}
bin=${CTAFLOW_BIN:-target/release/ctaflow}
[ -x "$bin" ] || cargo build --release --bin ctaflow
work=$(mktemp -d)
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$work"' EXIT

"$bin" serve --listen 127.0.0.1:0 --data-dir "$work/data" --log-format json 2>"$work/log" &
pid=$!
for _ in $(seq 100); do grep -q '"listening"' "$work/log" 2>/dev/null && break; sleep 0.1; done
addr=$(grep -o '"addr":"[^"]*"' "$work/log" | head -1 | cut -d'"' -f4)
base="http://$addr"

# One finished analysis (full result) and a queue deep enough to keep the workers busy.
"$bin" phantom --phases 20 --output "$work/table.json"
python3 - "$work" <<'PY'
import json, sys
w = sys.argv[1]
t = json.load(open(f"{w}/table.json"))
json.dump({"areas": t, "options": {"harmonics": 8}}, open(f"{w}/one.json", "w"))
t["positions_cm"] = t["positions_cm"][:31]
t["areas_cm2"] = [r[:31] for r in t["areas_cm2"]]
# About a second of CPU each: a fine alpha scan on a fine time grid.
json.dump({"areas": t, "options": {"harmonics": 8, "scan_points_per_decade": 100, "curve_points": 2001}},
          open(f"{w}/busy.json", "w"))
PY
post() { curl -sf -H 'content-type: application/json' --data-binary @"$1" "$base/v1/analyses${2:-}"; }
if [ "$kind" = study ]; then
  "$bin" phantom --phases 10 --length-cm 25 --output "$work/study.json" --dicom "$work/study" 2>/dev/null
  id=$(python3 bench/stow_study.py "$work/study" "$base")
else
  id=$(post "$work/one.json" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
fi
until curl -sf "$base/v1/analyses/$id" | grep -q '"status":"succeeded"'; do sleep 0.2; done
size=$(curl -sf "$base/v1/analyses/$id" | wc -c)
queued=$(( secs * 4 + 10 ))
for _ in $(seq "$queued"); do post "$work/busy.json" "?allow_duplicate=true" >/dev/null; done
queue() { curl -sf "$base/metrics" | grep -E '^ctaflow_analyses\{status="(queued|running)"\}' | tr '\n' ' '; }
echo "queued $queued busy jobs; before: $(queue)"
echo "== GET /v1/analyses/{id} of a succeeded analysis ($size bytes), $conns connections, ${secs}s"
wrk -t2 -c"$conns" -d"${secs}s" --latency "$base/v1/analyses/$id"
echo "after: $(queue)"
gz=$(curl -sf -H 'accept-encoding: gzip' "$base/v1/analyses/$id" | wc -c)
echo "== the same with gzip negotiated ($gz bytes), ${secs}s"
wrk -t2 -c"$conns" -d"${secs}s" --latency -H 'Accept-Encoding: gzip' "$base/v1/analyses/$id"
echo "after: $(queue)"
busy=$(curl -sf "$base/v1/analyses?status=queued&limit=1" | python3 -c 'import json,sys; print(json.load(sys.stdin)["items"][-1]["id"])')
echo "== GET /v1/analyses/{id} of a queued analysis (what a polling dashboard asks), ${secs}s"
wrk -t2 -c"$conns" -d"${secs}s" --latency "$base/v1/analyses/$busy"
echo "after: $(queue)"
