//! `--device`: where a command's networks run, the flag every command that runs a CGM or trains
//! one takes (and `DIFFVAS_DEVICE`, so one line of a deployment's environment file moves the
//! workers and the learner of a machine onto its GPU).

use clap::Args;
use diffvas_common::nn::device::DeviceChoice;

/// The `--device` flag.
#[derive(Args, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DeviceArgs {
    /// Where the networks run: cpu, wgpu or cuda[:N] (a GPU needs a build with `--features wgpu`
    /// or `--features cuda`).
    #[arg(long, env = "DIFFVAS_DEVICE", default_value_t = DeviceChoice::Cpu)]
    pub device: DeviceChoice,
}
