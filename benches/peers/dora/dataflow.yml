# momac's vision → control pipeline on dora-rs 1.1: one node per stage, each the momac library
# the stage's own process drives (README.md). Build first (`cargo build --release` here), then
#   dora run dataflow.yml --stop-after 20s            # local, no coordinator
#   dora up && dora start dataflow.yml --attach        # daemon + coordinator
# The nodes read their settings from their environment, which they inherit from `dora run`
# or from the daemon (`MOMAC_RATE=max dora up`): MOMAC_RATE (30 or max), MOMAC_FRAME_COUNT,
# MOMAC_SCENARIO, MOMAC_CAMERA_PROFILE, MOMAC_CONFIG_DIR, MOMAC_DORA_OUT (reports).
#
# Every stage restarts if it dies (on a non-zero exit or a signal), as momac's launch restarts
# a process: `restart_policy` is dora's own supervision.
nodes:
  - id: source
    path: target/release/source
    inputs:
      # --rate max: the next frame goes out when segment's answer to the last arrives.
      ack: segment/blobs
    outputs:
      - frames
    restart_policy: on-failure

  - id: segment
    path: target/release/segment
    inputs:
      frames:
        source: source/frames
        # The newest frame wins: one waits at most, an older one is dropped.
        queue_size: 1
        queue_policy: drop_oldest
    outputs:
      - blobs
    restart_policy: on-failure

  - id: triangulate
    path: target/release/triangulate
    inputs:
      # Every pair, in order (the velocity filter needs each measurement): lossless. With
      # the default drop_oldest, dora lost about 1 % of the small messages at max rate here.
      blobs:
        source: segment/blobs
        queue_size: 10
        queue_policy: backpressure
    outputs:
      - estimate
    restart_policy: on-failure

  - id: control
    path: target/release/control
    inputs:
      # The newest estimate wins, as momac's control takes the latest.
      estimate:
        source: triangulate/estimate
        queue_size: 1
        queue_policy: drop_oldest
    outputs:
      - command
    restart_policy: on-failure

  - id: sink
    path: target/release/sink
    inputs:
      command:
        source: control/command
        # The measurement: every command.
        queue_size: 100
        queue_policy: backpressure
    restart_policy: on-failure
