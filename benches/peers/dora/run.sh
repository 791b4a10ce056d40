#!/usr/bin/env bash
# The momac pipeline on dora-rs 1.1, measured: installs the dora CLI (daemon + coordinator)
# into .venv if it is not there, builds the nodes and the runner, and runs the dataflow once.
# Every argument goes to the runner (momac-dora-bench --help); it prints one JSON line.
#   ./run.sh --seconds 10 --rate 30
#   ./run.sh --seconds 10 --rate max
#   ./run.sh --seconds 10 --kill-segment-after 3
set -euo pipefail
cd "$(dirname "$0")"
if [ ! -x .venv/bin/dora ]; then
    python3 -m venv .venv
    .venv/bin/pip install --quiet dora-rs-cli==1.1.0
fi
# dataflow.yml names the nodes by their path under this folder's target/.
export CARGO_TARGET_DIR="$PWD/target"
cargo build --release --quiet
exec target/release/momac-dora-bench "$@"
