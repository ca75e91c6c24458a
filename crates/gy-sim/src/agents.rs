//! Moving things: articulated people (torso, head, arms, legs) walking with a swinging gait or
//! sitting with small motions and sometimes standing up, wheeled transport robots following
//! paths with stops, and packages carried on the robots.

use crate::camera_motion::{stop_and_go_distance, PathLoop};
use crate::mesh::{MaterialId, Mesh};
use gy_geom::{Se3, Vec3};
use nalgebra::{Translation3, UnitQuaternion};
use std::f64::consts::PI;

#[derive(Debug, Clone, Copy)]
pub struct PersonLook {
    pub shirt: MaterialId,
    pub trousers: MaterialId,
    pub skin: MaterialId,
}

#[derive(Debug, Clone)]
pub enum Behaviour {
    /// Walk around `path` at `speed`, pausing now and then.
    Walk { path: PathLoop, speed: f64, phase: f64 },
    /// Sit on a seat at `seat` facing `yaw`; stand up during `[stand_from, stand_to)` seconds.
    Sit {
        seat: Vec3,
        yaw: f64,
        stand_from: f64,
        stand_to: f64,
        phase: f64,
    },
}

#[derive(Debug, Clone)]
pub struct Person {
    pub instance: u16,
    pub look: PersonLook,
    pub behaviour: Behaviour,
    /// A package carried in both hands: (instance, material).
    pub carry: Option<(u16, MaterialId)>,
}

#[derive(Debug, Clone)]
pub struct Robot {
    pub instance: u16,
    pub body: MaterialId,
    pub dark: MaterialId,
    pub path: PathLoop,
    pub speed: f64,
    pub phase: f64,
    /// A package riding on top: (instance, material).
    pub cargo: Option<(u16, MaterialId)>,
}

fn yaw_pose(p: Vec3, yaw: f64) -> Se3 {
    Se3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_axis_angle(&Vec3::z_axis(), yaw),
    )
}

/// A limb segment of `length` hanging from `joint` (in `frame`), rotated by `pitch` about the
/// frame's y axis (positive swings forward), with cross-section `width`.
#[allow(clippy::too_many_arguments)]
fn limb(
    mesh: &mut Mesh,
    frame: &Se3,
    joint: Vec3,
    pitch: f64,
    length: f64,
    width: f64,
    material: MaterialId,
    instance: u16,
) -> Se3 {
    let rot = UnitQuaternion::from_axis_angle(&Vec3::y_axis(), -pitch);
    let joint_frame = frame * Se3::from_parts(Translation3::from(joint), rot);
    let centre = joint_frame * Se3::translation(0.0, 0.0, -length / 2.0);
    mesh.cuboid(&centre, Vec3::new(width, width, length), material, instance);
    // The end of the segment, for the next joint.
    joint_frame * Se3::translation(0.0, 0.0, -length)
}

/// Joint angles of a body pose.
struct Pose {
    pelvis_height: f64,
    hips: [f64; 2],
    knees: [f64; 2],
    shoulders: [f64; 2],
    elbows: [f64; 2],
    head_yaw: f64,
    lean: f64,
}

impl Person {
    fn build(&self, mesh: &mut Mesh, base: Se3, pose: &Pose) {
        let id = self.instance;
        let l = &self.look;
        let carrying = self.carry.is_some();
        let lean = UnitQuaternion::from_axis_angle(&Vec3::y_axis(), pose.lean);
        let pelvis = base * Se3::from_parts(Translation3::new(0.0, 0.0, pose.pelvis_height), lean);
        mesh.cuboid(
            &(pelvis * Se3::translation(0.0, 0.0, 0.3)),
            Vec3::new(0.22, 0.38, 0.58),
            l.shirt,
            id,
        );
        let head = pelvis
            * Se3::from_parts(
                Translation3::new(0.0, 0.0, 0.74),
                UnitQuaternion::from_axis_angle(&Vec3::z_axis(), pose.head_yaw),
            );
        mesh.cuboid(&head, Vec3::new(0.2, 0.17, 0.24), l.skin, id);
        for side in 0..2 {
            let y = if side == 0 { 0.1 } else { -0.1 };
            let knee = limb(
                mesh,
                &pelvis,
                Vec3::new(0.0, y, 0.0),
                pose.hips[side],
                0.44,
                0.13,
                l.trousers,
                id,
            );
            let ankle = limb(
                mesh,
                &knee,
                Vec3::zeros(),
                -pose.knees[side],
                0.44,
                0.11,
                l.trousers,
                id,
            );
            mesh.cuboid(
                &(ankle * Se3::translation(0.06, 0.0, -0.03)),
                Vec3::new(0.24, 0.1, 0.07),
                l.trousers,
                id,
            );
            let sy = if side == 0 { 0.25 } else { -0.25 };
            // Carrying: both arms reach forward under the package.
            let (shoulder, elbow_angle) = if carrying {
                (0.5, 1.0)
            } else {
                (pose.shoulders[side], pose.elbows[side])
            };
            let elbow = limb(
                mesh,
                &pelvis,
                Vec3::new(0.0, sy, 0.56),
                shoulder,
                0.3,
                0.09,
                l.shirt,
                id,
            );
            let wrist = limb(mesh, &elbow, Vec3::zeros(), elbow_angle, 0.27, 0.08, l.skin, id);
            mesh.cuboid(
                &(wrist * Se3::translation(0.0, 0.0, -0.05)),
                Vec3::new(0.06, 0.09, 0.1),
                l.skin,
                id,
            );
        }
        if let Some((cargo, material)) = self.carry {
            mesh.cuboid(
                &(pelvis * Se3::translation(0.34, 0.0, 0.34)),
                Vec3::new(0.3, 0.4, 0.28),
                material,
                cargo,
            );
        }
    }

    /// The person's triangles at time `t`.
    pub fn mesh_at(&self, t: f64, mesh: &mut Mesh) {
        match &self.behaviour {
            Behaviour::Walk { path, speed, phase } => {
                // Walk 8 s, stand 1.5 s, repeat.
                let s = stop_and_go_distance(t + phase, *speed, 8.0, 1.5);
                let (p, yaw) = path.pose(s);
                let moving = stop_and_go_distance(t + phase + 0.05, *speed, 8.0, 1.5) - s > 1e-4;
                let stride = s / 1.4 * 2.0 * PI; // one gait cycle per 1.4 m
                let a = if moving { stride.sin() } else { 0.0 };
                let swing = 0.45 * a;
                let pose = Pose {
                    pelvis_height: 0.92 + if moving { 0.02 * (2.0 * stride).cos() } else { 0.0 },
                    hips: [swing, -swing],
                    knees: [
                        0.6 * (stride + 0.6).sin().max(0.0) * moving as u8 as f64,
                        0.6 * (stride + 0.6 + PI).sin().max(0.0) * moving as u8 as f64,
                    ],
                    shoulders: [-0.8 * swing, 0.8 * swing],
                    elbows: [0.3 + 0.2 * a.abs(), 0.3 + 0.2 * a.abs()],
                    head_yaw: 0.15 * (0.7 * t).sin(),
                    lean: if moving { 0.05 } else { 0.0 },
                };
                self.build(mesh, yaw_pose(Vec3::new(p.x, p.y, 0.0), yaw), &pose);
            }
            Behaviour::Sit {
                seat,
                yaw,
                stand_from,
                stand_to,
                phase,
            } => {
                let tt = t + phase;
                // 0 = seated, 1 = standing; one second to get up or sit down.
                let up = ((t - stand_from).min(stand_to - t)).clamp(0.0, 1.0);
                let sitting = Pose {
                    pelvis_height: seat.z + 0.06,
                    hips: [PI / 2.0 - 0.1, PI / 2.0 - 0.1],
                    knees: [PI / 2.0, PI / 2.0],
                    shoulders: [0.9 + 0.15 * (1.1 * tt).sin(), 0.8 + 0.2 * (0.8 * tt + 1.0).sin()],
                    elbows: [0.9, 1.0 + 0.2 * (1.3 * tt).sin()],
                    head_yaw: 0.35 * (0.5 * tt).sin(),
                    lean: 0.12 + 0.05 * (0.4 * tt).sin(),
                };
                let standing = Pose {
                    pelvis_height: 0.92,
                    hips: [0.0, 0.0],
                    knees: [0.0, 0.0],
                    shoulders: [0.1, -0.1],
                    elbows: [0.2, 0.2],
                    head_yaw: 0.4 * (0.6 * tt).sin(),
                    lean: 0.0,
                };
                let lerp = |a: f64, b: f64| a + (b - a) * up;
                let pose = Pose {
                    pelvis_height: lerp(sitting.pelvis_height, standing.pelvis_height),
                    hips: [lerp(sitting.hips[0], 0.0), lerp(sitting.hips[1], 0.0)],
                    knees: [lerp(sitting.knees[0], 0.0), lerp(sitting.knees[1], 0.0)],
                    shoulders: [
                        lerp(sitting.shoulders[0], standing.shoulders[0]),
                        lerp(sitting.shoulders[1], standing.shoulders[1]),
                    ],
                    elbows: [
                        lerp(sitting.elbows[0], standing.elbows[0]),
                        lerp(sitting.elbows[1], standing.elbows[1]),
                    ],
                    head_yaw: lerp(sitting.head_yaw, standing.head_yaw),
                    lean: lerp(sitting.lean, 0.0),
                };
                // Standing up steps back from the seat by 0.3 m.
                let back = Vec3::new(-yaw.cos(), -yaw.sin(), 0.0) * (0.3 * up);
                self.build(mesh, yaw_pose(Vec3::new(seat.x, seat.y, 0.0) + back, *yaw), &pose);
            }
        }
    }
}

impl Robot {
    /// The robot's (and its cargo's) triangles at time `t`.
    pub fn mesh_at(&self, t: f64, mesh: &mut Mesh) {
        let s = stop_and_go_distance(t + self.phase, self.speed, 5.0, 2.5);
        let (p, yaw) = self.path.pose(s);
        let base = yaw_pose(Vec3::new(p.x, p.y, 0.0), yaw);
        let id = self.instance;
        mesh.cuboid(
            &(base * Se3::translation(0.0, 0.0, 0.22)),
            Vec3::new(0.8, 0.55, 0.3),
            self.body,
            id,
        );
        mesh.cuboid(
            &(base * Se3::translation(0.3, 0.0, 0.45)),
            Vec3::new(0.12, 0.2, 0.16),
            self.dark,
            id,
        );
        for (dx, dy) in [(0.28, 0.29), (0.28, -0.29), (-0.28, 0.29), (-0.28, -0.29)] {
            mesh.cuboid(
                &(base * Se3::translation(dx, dy, 0.07)),
                Vec3::new(0.14, 0.05, 0.14),
                self.dark,
                id,
            );
        }
        if let Some((cargo, material)) = self.cargo {
            mesh.cuboid(
                &(base * Se3::translation(-0.1, 0.0, 0.52)),
                Vec3::new(0.45, 0.4, 0.3),
                material,
                cargo,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn look() -> PersonLook {
        PersonLook {
            shirt: 0,
            trousers: 1,
            skin: 2,
        }
    }

    fn height_range(m: &Mesh) -> (f64, f64) {
        m.triangles
            .iter()
            .flat_map(|t| t.v.iter().map(|v| v.z))
            .fold((f64::MAX, f64::MIN), |(lo, hi), z| (lo.min(z), hi.max(z)))
    }

    #[test]
    fn a_walking_person_is_person_sized_and_moves() {
        let path = PathLoop::new(vec![Vec3::new(-2.0, 0.0, 0.0), Vec3::new(2.0, 0.0, 0.0)]);
        let p = Person {
            instance: 3,
            look: look(),
            behaviour: Behaviour::Walk {
                path,
                speed: 1.1,
                phase: 0.0,
            },
            carry: None,
        };
        let mut a = Mesh::new();
        p.mesh_at(2.0, &mut a);
        let (lo, hi) = height_range(&a);
        assert!(lo > -0.05 && lo < 0.1, "feet on the floor: {lo}");
        assert!(hi > 1.6 && hi < 1.95, "head height: {hi}");
        assert!(a.triangles.iter().all(|t| t.instance == 3));
        let mut b = Mesh::new();
        p.mesh_at(2.5, &mut b);
        let shift = (b.triangles[0].v[0] - a.triangles[0].v[0]).norm();
        assert!(shift > 0.3, "walked on: {shift}");
    }

    #[test]
    fn a_sitting_person_is_lower_and_stands_up() {
        let p = Person {
            instance: 4,
            look: look(),
            behaviour: Behaviour::Sit {
                seat: Vec3::new(0.0, 0.0, 0.48),
                yaw: 0.0,
                stand_from: 10.0,
                stand_to: 14.0,
                phase: 0.0,
            },
            carry: None,
        };
        let mut seated = Mesh::new();
        p.mesh_at(5.0, &mut seated);
        let mut standing = Mesh::new();
        p.mesh_at(12.0, &mut standing);
        assert!(height_range(&seated).1 < 1.45, "{}", height_range(&seated).1);
        assert!(height_range(&standing).1 > 1.6);
    }
}
