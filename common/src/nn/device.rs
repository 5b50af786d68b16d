//! The burn device, picked explicitly so that enabling a GPU feature never switches it silently.

use burn::prelude::Device;

/// The CPU device (burn-flex), for inference.
pub fn cpu() -> Device {
    Device::flex()
}

/// The CPU device with autodiff, for training.
pub fn cpu_autodiff() -> Device {
    Device::flex().autodiff()
}
