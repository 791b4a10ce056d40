//! The copper tasks: the source, momac's three stages, and the sink. Each stage task holds
//! what momac's process binary holds between messages and does, per message, what that
//! binary's loop does — the same library calls with the same configuration — then stamps its
//! `Stage` as the harness's `StagePub::publish` does. What a binary does with ports, copper
//! does here with its CopperList.

use std::sync::Arc;

use cu29::prelude::*;
use momac_peer_frames::{FrameCycle, monotonic_ns};
use momac_triangulate::Triangulate as Triangulator;
use momac_types::msg::Stage;

use crate::msgs::{Blobs, Command, Estimate, Frame, Plain};
use crate::report::E2eRecorder;
use crate::setup::{self, Setup};
use crate::{control_tick, segment_frames};

fn cu_err(context: &str, e: impl std::fmt::Display) -> CuError {
    CuError::from(format!("{context}: {e}"))
}

/// The camera: the next pre-rendered pair, stamped now (its capture instant), copied into a
/// buffer of copper's host memory pool.
#[derive(Reflect)]
#[reflect(from_reflect = false)]
pub struct StereoSource {
    #[reflect(ignore)]
    cycle: FrameCycle<'static>,
    #[reflect(ignore)]
    pool: Arc<CuHostMemoryPool<Vec<u8>>>,
}

impl Freezable for StereoSource {}

impl CuSrcTask for StereoSource {
    type Resources<'r> = ();
    type Output<'m> = output_msg!(Frame);

    fn new(_config: Option<&ComponentConfig>, _resources: Self::Resources<'_>) -> CuResult<Self> {
        let setup: &'static Setup = setup::get();
        let len = setup.frames.payload_len();
        // More buffers than CopperLists in flight: each list holds its frame until recycled.
        let pool =
            CuHostMemoryPool::new("stereo_frames", setup::POOL_BUFFERS, move || vec![0u8; len])?;
        Ok(Self {
            cycle: setup.frames.cycle(),
            pool,
        })
    }

    fn process(&mut self, ctx: &CuContext, output: &mut Self::Output<'_>) -> CuResult<()> {
        let Some(pixels) = self.pool.acquire() else {
            // Every buffer still held downstream: no frame this cycle (counted as not emitted).
            output.clear_payload();
            return Ok(());
        };
        let frame = self.cycle.next_frame(monotonic_ns());
        pixels.with_inner_mut(|buffer| buffer.copy_from_slice(frame.payload));
        output.tov = Tov::Time(ctx.now());
        output.set_payload(Frame {
            header: Plain(frame.header),
            pixels,
        });
        setup::count_emitted();
        Ok(())
    }
}

/// `segment`: threshold + moments on both images, the stereo check by triangulate's rig and
/// bounds (the segment binary's `Frames`, its per-frame step, included as is).
#[derive(Reflect)]
#[reflect(from_reflect = false)]
pub struct Segment {
    #[reflect(ignore)]
    stage: segment_frames::Frames,
}

impl Freezable for Segment {}

impl CuTask for Segment {
    type Resources<'r> = ();
    type Input<'m> = input_msg!(Frame);
    type Output<'m> = output_msg!(Blobs);

    fn new(_config: Option<&ComponentConfig>, _resources: Self::Resources<'_>) -> CuResult<Self> {
        let cfg = &setup::get().config;
        let check = Triangulator::new(cfg.rig.clone(), &cfg.controller, cfg.robot.mount())
            .map_err(|e| cu_err("segment: rig.toml / controller.toml", e))?;
        Ok(Self {
            stage: segment_frames::Frames::new(cfg.controller.segment, check),
        })
    }

    fn process(
        &mut self,
        _ctx: &CuContext,
        input: &Self::Input<'_>,
        output: &mut Self::Output<'_>,
    ) -> CuResult<()> {
        let Some(frame) = input.payload() else {
            output.clear_payload();
            return Ok(());
        };
        let pair = frame
            .pixels
            .with_inner(|pixels| self.stage.segment(&frame.header.0, pixels));
        match pair {
            Some(mut pair) => {
                pair.trace.stamp(Stage::Segment, monotonic_ns());
                output.set_payload(Plain(pair));
            }
            // The binary counts it as an error and publishes nothing.
            None => output.clear_payload(),
        }
        Ok(())
    }
}

/// `triangulate`: every pair in arrival order through triangulation and the velocity filter.
#[derive(Reflect)]
#[reflect(from_reflect = false)]
pub struct Triangulate {
    #[reflect(ignore)]
    stage: Triangulator,
}

impl Freezable for Triangulate {}

impl CuTask for Triangulate {
    type Resources<'r> = ();
    type Input<'m> = input_msg!(Blobs);
    type Output<'m> = output_msg!(Estimate);

    fn new(_config: Option<&ComponentConfig>, _resources: Self::Resources<'_>) -> CuResult<Self> {
        let cfg = &setup::get().config;
        let stage = Triangulator::new(cfg.rig.clone(), &cfg.controller, cfg.robot.mount())
            .map_err(|e| cu_err("triangulate: rig.toml / controller.toml", e))?;
        Ok(Self { stage })
    }

    fn process(
        &mut self,
        _ctx: &CuContext,
        input: &Self::Input<'_>,
        output: &mut Self::Output<'_>,
    ) -> CuResult<()> {
        match input.payload() {
            Some(pair) => {
                let mut estimate = self.stage.step(&pair.0);
                estimate.trace.stamp(Stage::Triangulate, monotonic_ns());
                setup::count_estimate(estimate.is_valid());
                output.set_payload(Plain(estimate));
            }
            None => output.clear_payload(),
        }
        Ok(())
    }
}

/// `control` with its default trigger (`--trigger estimate`): a command on every new estimate,
/// the estimate predicted to the instant the command acts (the control binary's `ControlTick`,
/// included as is). No bridge here, so no telemetry: the command latency it predicts over is 0.
#[derive(Reflect)]
#[reflect(from_reflect = false)]
pub struct Control {
    #[reflect(ignore)]
    tick: control_tick::ControlTick,
}

impl Freezable for Control {}

impl CuTask for Control {
    type Resources<'r> = ();
    type Input<'m> = input_msg!(Estimate);
    type Output<'m> = output_msg!(Command);

    fn new(_config: Option<&ComponentConfig>, _resources: Self::Resources<'_>) -> CuResult<Self> {
        Ok(Self {
            tick: control_tick::ControlTick::new(&setup::get().config),
        })
    }

    fn process(
        &mut self,
        _ctx: &CuContext,
        input: &Self::Input<'_>,
        output: &mut Self::Output<'_>,
    ) -> CuResult<()> {
        let Some(estimate) = input.payload() else {
            output.clear_payload();
            return Ok(());
        };
        self.tick.observe_estimate(estimate.0);
        let mut command = self.tick.command(monotonic_ns());
        command.trace.stamp(Stage::Control, monotonic_ns());
        self.tick.log_phase_change(&command);
        // A verdict ends a momac run; here it is only logged (the frames never change).
        let _ = self.tick.new_verdict();
        output.set_payload(Plain(command));
        Ok(())
    }
}

/// Where the command would go to the robot: records its end-to-end latency, and hands the
/// histogram over when the application stops.
#[derive(Reflect)]
#[reflect(from_reflect = false)]
pub struct E2eSink {
    #[reflect(ignore)]
    e2e: E2eRecorder,
}

impl Freezable for E2eSink {}

impl CuSinkTask for E2eSink {
    type Resources<'r> = ();
    type Input<'m> = input_msg!(Command);

    fn new(_config: Option<&ComponentConfig>, _resources: Self::Resources<'_>) -> CuResult<Self> {
        Ok(Self {
            e2e: E2eRecorder::default(),
        })
    }

    fn process(&mut self, _ctx: &CuContext, input: &Self::Input<'_>) -> CuResult<()> {
        if let Some(command) = input.payload() {
            self.e2e.record(&command.0);
        }
        Ok(())
    }

    fn stop(&mut self, _ctx: &CuContext) -> CuResult<()> {
        setup::hand_over(std::mem::take(&mut self.e2e));
        Ok(())
    }
}
