//! ORB features with ORB-SLAM's behaviour (Mur-Artal et al.): a scale pyramid with per-level
//! budgets in geometric proportion, FAST-9 in ~30 px cells with an initial and a fallback
//! threshold, quadtree distribution keeping the strongest corner per node, intensity-centroid
//! orientation, Gaussian smoothing and steered 256-bit BRIEF; plus Hamming matchers (brute force
//! with ratio and mutual checks, windowed search by projection, rotation-consistency histogram)
//! and a per-frame cell grid for radius queries.

/// Run `f(args)` compiled for AVX2 when the CPU has it (detected once per call, cheap), else
/// as compiled for the baseline. `f` must be `#[inline(always)]` so that its loops are
/// vectorised for the wider registers inside the AVX2 copy.
#[macro_export]
#[doc(hidden)]
macro_rules! simd_dispatch {
    ($f:ident($($arg:expr),*)) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            unsafe fn avx2<R>(run: impl FnOnce() -> R) -> R {
                run()
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                unsafe { avx2(|| $f($($arg),*)) }
            } else {
                $f($($arg),*)
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $f($($arg),*)
        }
    }};
}

mod blur;
mod buffers;
pub mod draw;
mod error;
mod extractor;
mod fast;
mod gray;
mod grid;
mod harris;
pub mod matcher;
mod orientation;
mod pattern;
mod pyramid;
mod quadtree;
mod undistort;

pub use error::OrbError;
pub use extractor::{Features, KeyPoint, OrbExtractor, OrbParams, Response};
pub use gray::{FeatureMask, GrayImage};
pub use grid::FeatureGrid;
pub use matcher::{hamming, Descriptor};
pub use undistort::{undistort_keypoints, undistorted_bounds};

/// Side of the square patch used for orientation and description (ORB-SLAM's PATCH_SIZE).
pub const PATCH_SIZE: usize = 31;
/// Half of [`PATCH_SIZE`].
pub const HALF_PATCH_SIZE: usize = 15;
/// Keypoints keep at least this distance from the level image's border (ORB-SLAM's EDGE_THRESHOLD).
pub const EDGE_THRESHOLD: usize = 19;
