#!/usr/bin/env bash
# Builds the copper peer (release, its own target dir) and runs it once: the arguments go to
# `momac-copper-peer` (`--rate 30|max --seconds S`, see README.md); stdout is its one JSON line,
# the build's output goes to stderr.
#
#   benches/peers/copper/run.sh --rate 30 --seconds 10
#   benches/peers/copper/run.sh --rate max --seconds 10
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$here/target}"
cargo build --release --quiet --manifest-path "$here/Cargo.toml" >&2
# Not exec: the peer measures its start-up from its own process start, not the build's.
"$CARGO_TARGET_DIR/release/momac-copper-peer" "$@"
