//! Where training's dense convolutions run: on the CPU engine (always), or as cuBLAS products
//! on an NVIDIA GPU (`--features cuda`, `gyslam train --device cuda`).
//!
//! The GPU path offloads the matrix products of dense convolutions (forward, input gradient and
//! weight gradient: most of a GY training step's arithmetic); im2col and col2im, depthwise
//! filters, CARAFE, the loss and the optimiser stay on the CPU, so the speed-up is bounded by
//! them and by the copies to and from the device. The CUDA libraries are loaded when the device
//! is selected (cudarc's dynamic loading), so a `cuda` build compiles without the CUDA toolkit
//! and fails with a clear error, not at link time, where no GPU driver is installed.

pub mod layout;

#[cfg(feature = "cuda")]
mod cublas;

#[cfg(feature = "cuda")]
pub use cublas::Gpu;
pub use layout::{Batched, Products, RowMajor};

/// The training device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Device {
    Cpu,
    Cuda,
}

#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("this build has no CUDA backend: rebuild with `cargo build --release -p gyslam --features cuda`")]
    NotBuilt,
    #[error("CUDA: {0} was not found (is the NVIDIA driver installed, and on LD_LIBRARY_PATH?)")]
    LibraryMissing(&'static str),
    #[error("CUDA: {0}")]
    Cuda(String),
}

#[cfg(feature = "cuda")]
mod active {
    use super::{cublas::Gpu, DeviceError};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Mutex, OnceLock};

    static GPU: OnceLock<Mutex<Gpu>> = OnceLock::new();
    /// Whether convolutions go to the GPU: selected, and no device error since.
    static ON: AtomicBool = AtomicBool::new(false);

    pub fn open() -> Result<String, DeviceError> {
        let gpu = match GPU.get() {
            Some(gpu) => gpu,
            None => {
                let gpu = Gpu::open(0)?;
                let _ = GPU.set(Mutex::new(gpu));
                GPU.get().expect("just set")
            }
        };
        ON.store(true, Ordering::SeqCst);
        Ok(gpu.lock().unwrap_or_else(|e| e.into_inner()).name().to_string())
    }

    pub fn off() {
        ON.store(false, Ordering::SeqCst);
    }

    pub fn with_gpu<R>(f: impl FnOnce(&Gpu) -> Result<R, DeviceError>) -> Option<R> {
        if !ON.load(Ordering::SeqCst) {
            return None;
        }
        let gpu = GPU.get()?;
        // One product at a time: the images of a batch are already in one call.
        let guard = gpu.lock().unwrap_or_else(|e| e.into_inner());
        match f(&guard) {
            Ok(r) => Some(r),
            Err(e) => {
                // A device failure mid-epoch must not end the run: warn once, go on on the CPU.
                eprintln!("warning: {e}; the rest of the run computes on the CPU");
                ON.store(false, Ordering::SeqCst);
                None
            }
        }
    }
}

/// Make `device` the one training's dense convolutions run on (for the whole process); returns
/// its name. Selecting the CPU, or a GPU that cannot be opened, puts every convolution on the
/// CPU; a GPU once opened can be selected again.
pub fn select(device: Device) -> Result<String, DeviceError> {
    match device {
        Device::Cpu => {
            #[cfg(feature = "cuda")]
            active::off();
            Ok("cpu".into())
        }
        #[cfg(feature = "cuda")]
        Device::Cuda => active::open(),
        #[cfg(not(feature = "cuda"))]
        Device::Cuda => Err(DeviceError::NotBuilt),
    }
}

/// Run `f` on the selected GPU: `None` where none is selected (or it failed before; a failure
/// inside `f` is reported once and turns the GPU off for the rest of the run).
#[cfg(feature = "cuda")]
pub fn with_gpu<R>(f: impl FnOnce(&Gpu) -> Result<R, DeviceError>) -> Option<R> {
    active::with_gpu(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_is_always_there() {
        assert_eq!(select(Device::Cpu).unwrap(), "cpu");
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn a_build_without_cuda_says_how_to_get_it() {
        let e = select(Device::Cuda).unwrap_err().to_string();
        assert!(e.contains("--features cuda"), "{e}");
    }

    #[cfg(feature = "cuda")]
    #[test]
    fn a_machine_without_a_gpu_gets_an_error_not_a_panic() {
        // Opened directly, not selected: selecting would move the other tests' convolutions
        // of this process to the GPU.
        match Gpu::open(0) {
            Ok(gpu) => eprintln!("GPU found: {}", gpu.name()),
            Err(e) => eprintln!("no GPU here, as expected on CI: {e}"),
        }
    }
}
