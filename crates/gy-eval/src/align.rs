//! Alignment of an estimate to its reference, as evo's `-a` / `-s` / `-as` options.

use crate::EvalError;
use gy_geom::{umeyama_alignment, Sim3};
use gy_io::Trajectory;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Alignment {
    /// No alignment.
    #[default]
    None,
    /// SE(3) Umeyama alignment (`-a`).
    Se3,
    /// Sim(3) Umeyama alignment (`-a -s`).
    Sim3,
    /// Scale correction only (`-s` without `-a`).
    ScaleOnly,
    /// The estimate's first pose moved onto the reference's first pose (evo's
    /// `--align_origin`): for runs whose camera centres are too close together for Umeyama,
    /// such as pure rotations.
    Origin,
}

impl Alignment {
    pub fn from_flags(align: bool, correct_scale: bool) -> Self {
        match (align, correct_scale) {
            (false, false) => Alignment::None,
            (true, false) => Alignment::Se3,
            (true, true) => Alignment::Sim3,
            (false, true) => Alignment::ScaleOnly,
        }
    }

    /// How evo words it under the result title.
    pub fn description(&self) -> &'static str {
        match self {
            Alignment::None => "(not aligned)",
            Alignment::Se3 => "(with SE(3) Umeyama alignment)",
            Alignment::Sim3 => "(with Sim(3) Umeyama alignment)",
            Alignment::ScaleOnly => "(scale corrected)",
            Alignment::Origin => "(with origin alignment)",
        }
    }
}

/// Align `estimate` to `reference` (already associated, same length). Returns the aligned
/// estimate and the transformation that was applied.
pub fn align_trajectory(
    estimate: &Trajectory,
    reference: &Trajectory,
    alignment: Alignment,
) -> Result<(Trajectory, Sim3), EvalError> {
    let transform = match alignment {
        Alignment::None => return Ok((estimate.clone(), Sim3::identity())),
        Alignment::Se3 | Alignment::Sim3 => umeyama_alignment(
            &estimate.positions(),
            &reference.positions(),
            alignment == Alignment::Sim3,
        )?,
        Alignment::ScaleOnly => {
            let s = umeyama_alignment(&estimate.positions(), &reference.positions(), true)?;
            Sim3::scale_only(s.scale)
        }
        Alignment::Origin => {
            let (Some(r0), Some(e0)) = (reference.poses.first(), estimate.poses.first()) else {
                return Ok((estimate.clone(), Sim3::identity()));
            };
            let t = r0 * e0.inverse();
            Sim3 {
                rotation: *t.rotation.to_rotation_matrix().matrix(),
                translation: t.translation.vector,
                scale: 1.0,
            }
        }
    };
    Ok((estimate.transformed(&transform), transform))
}
