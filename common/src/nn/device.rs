//! The burn device, picked explicitly so that enabling a GPU feature never switches it silently:
//! the CPU (burn-flex) unless a role is told `--device wgpu|cuda[:N]`.

use std::{fmt, str::FromStr};

use burn::prelude::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// The CPU device (burn-flex), for inference.
pub fn cpu() -> Device {
    Device::flex()
}

/// The CPU device with autodiff, for training.
pub fn cpu_autodiff() -> Device {
    Device::flex().autodiff()
}

/// Where a role's networks run, as `--device` and the configuration spell it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum DeviceChoice {
    /// burn-flex on this machine's cores: always built.
    #[default]
    Cpu,
    /// CubeCL over wgpu (Vulkan, Metal or DX12; the best adapter wgpu finds, a software Vulkan
    /// device such as lavapipe included): built with `--features wgpu`.
    Wgpu,
    /// CubeCL on the CUDA GPU of this index: built with `--features cuda`.
    Cuda(usize),
}

/// Why a device cannot be used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DeviceError {
    /// Not a device name.
    #[error("unknown device {0:?}: expected cpu, wgpu, cuda or cuda:N")]
    Unknown(String),
    /// This binary was built without the backend.
    #[error(
        "--device {device}: this diffvas was built without the {feature} backend; rebuild it with `cargo build --release --features {feature}`"
    )]
    NotBuilt {
        /// The device asked for.
        device: DeviceChoice,
        /// The cargo feature that builds it.
        feature: &'static str,
    },
    /// The backend is built but the machine has no such device (or its driver failed).
    #[error("no usable {device} device on this machine: {reason}")]
    Unavailable {
        /// The device asked for.
        device: DeviceChoice,
        /// What the backend said.
        reason: String,
    },
}

impl DeviceChoice {
    /// The device for inference, checked by running one small computation on it (burn's GPU
    /// devices start lazily, so a missing one would otherwise panic at the first tensor).
    pub fn open(self) -> Result<Device, DeviceError> {
        let device = self.lazy()?;
        if self != DeviceChoice::Cpu {
            probe(self, &device)?;
        }
        Ok(device)
    }

    /// The same device with autodiff, for training.
    pub fn open_autodiff(self) -> Result<Device, DeviceError> {
        Ok(self.open()?.autodiff())
    }

    /// Whether this is an accelerator (which wants far larger batches than the CPU).
    pub fn is_accelerator(self) -> bool {
        self != DeviceChoice::Cpu
    }

    fn lazy(self) -> Result<Device, DeviceError> {
        match self {
            DeviceChoice::Cpu => Ok(cpu()),
            #[cfg(feature = "wgpu")]
            DeviceChoice::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(feature = "cuda")]
            DeviceChoice::Cuda(index) => Ok(Device::cuda(index)),
            #[allow(unreachable_patterns)] // every backend built
            device => Err(DeviceError::NotBuilt { device, feature: device.feature() }),
        }
    }

    fn feature(self) -> &'static str {
        match self {
            DeviceChoice::Cpu => "flex",
            DeviceChoice::Wgpu => "wgpu",
            DeviceChoice::Cuda(_) => "cuda",
        }
    }
}

/// One sum on `device`; a backend that finds no adapter or driver panics, and the panic is
/// turned into an error here, at start-up, instead of in the middle of serving.
fn probe(choice: DeviceChoice, device: &Device) -> Result<(), DeviceError> {
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        Tensor::<1>::from_floats([1.0, 2.0, 3.0], device).sum().into_scalar::<f32>()
    }));
    std::panic::set_hook(hook);
    match result {
        Ok(6.0) => Ok(()),
        Ok(sum) => Err(DeviceError::Unavailable { device: choice, reason: format!("1 + 2 + 3 came out as {sum}") }),
        Err(panic) => {
            let reason = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "the backend panicked".into());
            Err(DeviceError::Unavailable { device: choice, reason })
        }
    }
}

impl FromStr for DeviceChoice {
    type Err = DeviceError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let unknown = || DeviceError::Unknown(s.to_string());
        match s.trim().to_ascii_lowercase().as_str() {
            "cpu" => Ok(DeviceChoice::Cpu),
            "wgpu" => Ok(DeviceChoice::Wgpu),
            "cuda" => Ok(DeviceChoice::Cuda(0)),
            other => match other.strip_prefix("cuda:") {
                Some(index) => index.parse().map(DeviceChoice::Cuda).map_err(|_| unknown()),
                None => Err(unknown()),
            },
        }
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceChoice::Cpu => f.write_str("cpu"),
            DeviceChoice::Wgpu => f.write_str("wgpu"),
            DeviceChoice::Cuda(index) => write!(f, "cuda:{index}"),
        }
    }
}

impl TryFrom<String> for DeviceChoice {
    type Error = DeviceError;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<DeviceChoice> for String {
    fn from(d: DeviceChoice) -> String {
        d.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_names_parse_and_print_back() {
        for (name, device) in [
            ("cpu", DeviceChoice::Cpu),
            ("wgpu", DeviceChoice::Wgpu),
            ("cuda:0", DeviceChoice::Cuda(0)),
            ("cuda:3", DeviceChoice::Cuda(3)),
        ] {
            assert_eq!(name.parse::<DeviceChoice>().unwrap(), device);
            assert_eq!(device.to_string(), name);
        }
        assert_eq!("CUDA".parse::<DeviceChoice>().unwrap(), DeviceChoice::Cuda(0));
        for bad in ["gpu", "cuda:", "cuda:x", "cuda:-1", ""] {
            assert_eq!(bad.parse::<DeviceChoice>(), Err(DeviceError::Unknown(bad.into())), "{bad}");
        }
    }

    #[test]
    fn the_cpu_always_opens_and_computes() {
        let dev = DeviceChoice::Cpu.open().unwrap();
        assert_eq!(Tensor::<1>::from_floats([2.0, 5.0], &dev).sum().into_scalar::<f32>(), 7.0);
        assert!(!DeviceChoice::Cpu.is_accelerator());
    }

    #[cfg(not(feature = "wgpu"))]
    #[test]
    fn a_backend_left_out_of_the_build_says_which_feature_builds_it() {
        let err = DeviceChoice::Wgpu.open().unwrap_err();
        assert_eq!(err, DeviceError::NotBuilt { device: DeviceChoice::Wgpu, feature: "wgpu" });
        assert!(err.to_string().contains("--features wgpu"), "{err}");
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn cuda_left_out_of_the_build_says_so() {
        let err = DeviceChoice::Cuda(1).open().unwrap_err();
        assert!(err.to_string().contains("--device cuda:1") && err.to_string().contains("--features cuda"), "{err}");
    }

    #[test]
    fn the_configuration_spells_devices_as_the_command_line_does() {
        #[derive(Debug, Deserialize, Serialize)]
        struct Section {
            device: DeviceChoice,
        }
        let s: Section = toml::from_str("device = \"cuda:2\"").unwrap();
        assert_eq!(s.device, DeviceChoice::Cuda(2));
        assert_eq!(toml::to_string(&s).unwrap().trim(), "device = \"cuda:2\"");
        assert!(toml::from_str::<Section>("device = \"tpu\"").unwrap_err().to_string().contains("unknown device"));
    }
}
