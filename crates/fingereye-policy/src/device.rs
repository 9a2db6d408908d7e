//! Picking the burn device by name: `flex` (the default CPU backend, always built) and, when this crate is
//! built with the matching feature, `wgpu`, `cuda` (`cuda:N` for GPU N) and `tch` (LibTorch CPU;
//! `tch-cuda:N`).

use burn::tensor::Device;

use crate::error::{PolicyError, Result};

/// Device names this build accepts.
pub fn available() -> Vec<&'static str> {
    let mut v = vec!["flex"];
    if cfg!(feature = "wgpu") {
        v.push("wgpu");
    }
    if cfg!(feature = "cuda") {
        v.push("cuda[:N]");
    }
    if cfg!(feature = "tch") {
        v.push("tch");
        v.push("tch-cuda[:N]");
    }
    v
}

/// The device named `name` (see [`available`]); an error naming the feature a missing backend needs.
pub fn by_name(name: &str) -> Result<Device> {
    let (kind, index) = match name.split_once(':') {
        Some((k, i)) => {
            let i: usize = i.parse().map_err(|_| {
                PolicyError::Config(format!("device {name:?}: {i:?} is not a GPU index"))
            })?;
            (k, i)
        }
        None => (name, 0),
    };
    let missing = |feature: &str| {
        Err(PolicyError::Config(format!(
            "device {name:?} needs fingereye-policy built with the `{feature}` feature (this build has {:?})",
            available()
        )))
    };
    match kind {
        "flex" => Ok(Device::flex()),
        "wgpu" => {
            #[cfg(feature = "wgpu")]
            {
                Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice))
            }
            #[cfg(not(feature = "wgpu"))]
            {
                missing("wgpu")
            }
        }
        "cuda" => {
            #[cfg(feature = "cuda")]
            {
                Ok(Device::cuda(index))
            }
            #[cfg(not(feature = "cuda"))]
            {
                let _ = index;
                missing("cuda")
            }
        }
        "tch" | "tch-cuda" => {
            #[cfg(feature = "tch")]
            {
                Ok(if kind == "tch" {
                    Device::libtorch()
                } else {
                    Device::libtorch_cuda(index)
                })
            }
            #[cfg(not(feature = "tch"))]
            {
                missing("tch")
            }
        }
        other => Err(PolicyError::Config(format!(
            "unknown device {other:?} (this build has {:?})",
            available()
        ))),
    }
}
