#!/usr/bin/env bash
# The live view's cost, measured on the running closed loop (release build, launch/sim.toml's
# processes on a target that cannot be gripped, so the run lasts): live's CPU with 0, 1 and 8
# viewers of a typical layout (JPEG images at 10 Hz, annotations, estimate, telemetry, 3D), and
# what each viewer received. Needs python3 with websocket-client, jsonschema and protobuf.
#
#   bash scripts/measure-live.sh [SECONDS_PER_STEP]
set -euo pipefail
cd "$(dirname "$0")/.."
step_s="${1:-15}"
work=$(mktemp -d)
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
cat > "$work/hold.toml" <<TOML
name = "measure-hold"
description = "LED 1.5 m ahead that cannot be gripped (the run lasts)."
time_limit_s = 600.0
distractors = []
[robot]
start = { x_mm = 0.0, y_mm = 0.0, heading_deg = 0.0 }
arm_start_deg = [90.0, -135.0]
[target]
shape = "sphere"
position_mm = [1650.0, 0.0, 150.0]
radius_mm = 10.0
[motion]
kind = "static"
[grasp]
tolerance_mm = 0.1
closed_below_rad = 0.1
pitch_deg = 0.0
pitch_tolerance_deg = 180.0
TOML
sed -e "s|config/scenarios/static-1500-ahead.toml|$work/hold.toml|g" \
    -e "s|args = \[\"--allow-control\"\]|args = [\"--bind\", \"127.0.0.1:$port\"]|" \
    launch/sim.toml > "$work/launch.toml"
cargo build --release --quiet --workspace
target/release/launch "$work/launch.toml" --no-build --no-status --no-record \
    --iox-prefix "measure_live_$$_" --session-dir "$work/sessions" --duration $((step_s * 4 + 20)) \
    > "$work/launch.out" 2> "$work/launch.err" &
launch_pid=$!
trap 'kill $launch_pid 2>/dev/null || true; [ -n "${KEEP:-}" ] || rm -rf "$work"' EXIT
sleep 8
live_pid=$(pgrep -P $launch_pid -x live)
ticks() { awk '{print $14 + $15}' "/proc/$live_pid/stat"; }
hz=$(getconf CLK_TCK)
measure() { # label, then the load command (or "idle")
  local label=$1; shift
  local t0 c0 t1 c1
  rm -f "$work/load.json"
  t0=$(date +%s.%N); c0=$(ticks)
  if [ "$1" = idle ]; then sleep "$step_s"; else "$@" > "$work/load.json"; fi
  t1=$(date +%s.%N); c1=$(ticks)
  python3 - "$label" "$t0" "$t1" "$c0" "$c1" "$hz" "$work/load.json" <<'PY'
import json, os, sys
label, t0, t1, c0, c1, hz, load = sys.argv[1], *map(float, sys.argv[2:7]), sys.argv[7]
cpu = (c1 - c0) / hz / (t1 - t0) * 100
extra = ""
if os.path.exists(load) and label != "0 viewers":
    r = json.load(open(load))
    per = r["per_viewer"]
    extra = "; per viewer %.0f msg/s, %.0f kB/s" % (
        sum(p["messages"] for p in per) / len(per) / r["seconds"],
        sum(p["bytes"] for p in per) / len(per) / r["seconds"] / 1e3)
print(f"live, {label}: {cpu:.1f} % of a core over {t1 - t0:.0f} s{extra}")
PY
}
client=(python3 tests/python/foxglove_live.py load --url "ws://127.0.0.1:$port" --seconds "$step_s" --jpeg)
measure "0 viewers" idle
measure "1 viewer" "${client[@]}" --viewers 1
measure "8 viewers" "${client[@]}" --viewers 8
measure "0 viewers again" idle
