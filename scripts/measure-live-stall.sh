#!/usr/bin/env bash
# Does a viewer that stops reading slow the pipeline? The default closed loop (release build,
# launch/sim.toml, recorder on) run N times without a viewer and N times with one that
# subscribes to every topic and then stops reading for the whole run; per run: launch's
# end-to-end p50/p99 (capture → command on the wire) and the recorder's dropped count.
#
#   bash scripts/measure-live-stall.sh [RUNS]
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-3}"
work=$(mktemp -d)
trap '[ -n "${KEEP:-}" ] || rm -rf "$work"' EXIT
cargo build --release --quiet --workspace
one() { # label, run number
  local port
  port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
  sed -e "s|args = \[\"--allow-control\"\]|args = [\"--bind\", \"127.0.0.1:$port\"]|" \
      launch/sim.toml > "$work/launch-$1-$2.toml"
  target/release/launch "$work/launch-$1-$2.toml" --no-build --no-status \
      --iox-prefix "stall_$$_$1$2_" --session-dir "$work/sessions-$1-$2" \
      > "$work/out-$1-$2" 2> "$work/err-$1-$2" &
  local pid=$!
  if [ "$1" = stalled ]; then
    sleep 3
    python3 tests/python/foxglove_live.py stall --url "ws://127.0.0.1:$port" --seconds 40 \
        > /dev/null 2>&1 &
  fi
  wait $pid || true
  python3 - "$1" "$work"/sessions-$1-$2/*/report.json <<'PY'
import json, sys
label, path = sys.argv[1], sys.argv[2]
r = json.load(open(path))
e = r["end_to_end"][0]
rec = next(p for p in r["processes"] if p["name"] == "recorder")
live = next(p for p in r["processes"] if p["name"] == "live")
print(f"{label:>9}: {r['run']['reason']}, end to end p50 {e['p50_ms']:.1f} ms p99 {e['p99_ms']:.1f} ms "
      f"over {e['count']}, recorder dropped {rec['usage']['dropped']}, live cpu {live['usage']['cpu_percent']:.1f} %")
PY
}
for k in $(seq 1 "$runs"); do
  one none "$k"
  one stalled "$k"
done
