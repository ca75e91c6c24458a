//! Camera trajectories (camera-to-world poses of the colour camera's optical frame: x right,
//! y down, z forward) as smooth functions of time, mimicking the TUM RGB-D recordings (xyz,
//! rpy, halfsphere, static) and the GY-SLAM transport robot (camera at 350 mm, 10 degrees up,
//! 0.4 / 0.8 m/s with starts and stops), plus a hand-held walk.

use gy_geom::{Se3, Vec3};
use nalgebra::{Rotation3, Translation3, UnitQuaternion};
use std::f64::consts::PI;

/// World frame: z up, floor at z = 0.
pub fn look_at(position: Vec3, target: Vec3) -> Se3 {
    let z = (target - position).normalize();
    let mut x = z.cross(&Vec3::z());
    if x.norm() < 1e-9 {
        x = Vec3::x();
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_basis_unchecked(&[x, y, z]);
    Se3::from_parts(Translation3::from(position), UnitQuaternion::from_rotation_matrix(&r))
}

/// Rotate a pose about its own (camera) axes by roll (z), pitch (x), yaw (y) radians.
fn rotate_local(pose: &Se3, roll: f64, pitch: f64, yaw: f64) -> Se3 {
    let d = UnitQuaternion::from_axis_angle(&Vec3::z_axis(), roll)
        * UnitQuaternion::from_axis_angle(&Vec3::x_axis(), pitch)
        * UnitQuaternion::from_axis_angle(&Vec3::y_axis(), yaw);
    Se3::from_parts(pose.translation, pose.rotation * d)
}

/// A closed polyline traversed at a speed profile with starts and stops; heading follows a
/// point a little ahead on the path so that corners are turned smoothly.
#[derive(Debug, Clone)]
pub struct PathLoop {
    pub points: Vec<Vec3>,
    lengths: Vec<f64>,
    total: f64,
}

impl PathLoop {
    pub fn new(points: Vec<Vec3>) -> Self {
        let n = points.len();
        let mut lengths = Vec::with_capacity(n + 1);
        let mut acc = 0.0;
        lengths.push(0.0);
        for i in 0..n {
            acc += (points[(i + 1) % n] - points[i]).norm();
            lengths.push(acc);
        }
        PathLoop {
            points,
            lengths,
            total: acc,
        }
    }

    pub fn length(&self) -> f64 {
        self.total
    }

    /// Point at arc length `s` (wrapping).
    pub fn at(&self, s: f64) -> Vec3 {
        let s = s.rem_euclid(self.total);
        let i = self
            .lengths
            .partition_point(|&l| l <= s)
            .saturating_sub(1)
            .min(self.points.len() - 1);
        let seg = self.lengths[i + 1] - self.lengths[i];
        let t = if seg > 0.0 { (s - self.lengths[i]) / seg } else { 0.0 };
        let n = self.points.len();
        self.points[i] * (1.0 - t) + self.points[(i + 1) % n] * t
    }

    /// Position and heading (yaw about world z) at arc length `s`.
    pub fn pose(&self, s: f64) -> (Vec3, f64) {
        let p = self.at(s);
        let ahead = self.at(s + 0.35) - self.at(s - 0.35);
        (p, ahead.y.atan2(ahead.x))
    }
}

/// Distance travelled after `t` seconds with a cycle of accelerate 1 s, cruise, decelerate 1 s,
/// stand still: the robot's starts and stops.
pub fn stop_and_go_distance(t: f64, speed: f64, cruise: f64, stop: f64) -> f64 {
    let cycle = 1.0 + cruise + 1.0 + stop;
    let per_cycle = speed * (0.5 + cruise + 0.5);
    let k = (t / cycle).floor();
    let r = t - k * cycle;
    let within = if r < 1.0 {
        0.5 * speed * r * r
    } else if r < 1.0 + cruise {
        0.5 * speed + speed * (r - 1.0)
    } else if r < 2.0 + cruise {
        let d = r - 1.0 - cruise;
        0.5 * speed + speed * cruise + speed * (d - 0.5 * d * d)
    } else {
        per_cycle
    };
    k * per_cycle + within
}

#[derive(Debug, Clone)]
pub enum Motion {
    /// Translation along x, then y, then z of the camera, orientation fixed (TUM fr3 xyz).
    Xyz { base: Se3, amplitude: f64, phase: f64 },
    /// Rotation about roll, pitch, yaw in turn, position fixed (TUM fr3 rpy).
    Rpy { base: Se3, amplitude: f64, phase: f64 },
    /// On a half sphere of radius `radius` around `centre`, looking at `target` (TUM halfsphere).
    HalfSphere {
        centre: Vec3,
        radius: f64,
        target: Vec3,
        phase: f64,
    },
    /// Nearly still, with a small shake (TUM fr3 static).
    Static { base: Se3, phase: f64 },
    /// A person walking slowly with the camera, head bob and shake.
    Handheld {
        path: PathLoop,
        height: f64,
        target_height: f64,
        phase: f64,
    },
    /// A transport robot: camera at `height`, pitched up by `elevation`, stop-and-go at `speed`.
    Wheeled {
        path: PathLoop,
        height: f64,
        elevation: f64,
        speed: f64,
        phase: f64,
    },
}

impl Motion {
    /// Camera-to-world pose at time `t` (seconds from the start).
    pub fn pose(&self, t: f64) -> Se3 {
        match self {
            Motion::Xyz { base, amplitude, phase } => {
                // 18 s cycle: 6 s per axis, in camera axes, smoothly in and out.
                let tt = t + phase;
                let seg = ((tt / 6.0).floor() as i64).rem_euclid(3) as usize;
                let local = (tt / 6.0).fract();
                let s = amplitude * (2.0 * PI * local).sin();
                let mut d = Vec3::zeros();
                d[seg] = if seg == 2 { 0.6 * s } else { s };
                let world = base.rotation * d;
                Se3::from_parts(Translation3::from(base.translation.vector + world), base.rotation)
            }
            Motion::Rpy { base, amplitude, phase } => {
                let tt = t + phase;
                let seg = ((tt / 6.0).floor() as i64).rem_euclid(3) as usize;
                let a = amplitude * (2.0 * PI * (tt / 6.0).fract()).sin();
                match seg {
                    0 => rotate_local(base, a, 0.0, 0.0),
                    1 => rotate_local(base, 0.0, a * 0.8, 0.0),
                    _ => rotate_local(base, 0.0, 0.0, a),
                }
            }
            Motion::HalfSphere {
                centre,
                radius,
                target,
                phase,
            } => {
                let tt = t + phase;
                let azimuth = 0.9 * (2.0 * PI * tt / 21.0).sin();
                let elevation = 0.35 + 0.45 * (2.0 * PI * tt / 13.0).sin();
                // The sphere's pole points from the target to the centre: the camera side.
                let mut back = centre - target;
                back.z = 0.0;
                let back = back.normalize();
                let side = back.cross(&Vec3::z()).normalize();
                let d = back * (azimuth.cos() * elevation.cos())
                    + side * (azimuth.sin() * elevation.cos())
                    + Vec3::z() * elevation.sin();
                look_at(centre + d * *radius, *target)
            }
            Motion::Static { base, phase } => {
                let tt = t + phase;
                let shake = Vec3::new((7.1 * tt).sin(), (5.3 * tt).cos(), (3.7 * tt).sin()) * 0.0015;
                let p = Se3::from_parts(Translation3::from(base.translation.vector + shake), base.rotation);
                rotate_local(
                    &p,
                    0.002 * (4.3 * tt).sin(),
                    0.002 * (3.1 * tt).cos(),
                    0.002 * (2.3 * tt).sin(),
                )
            }
            Motion::Handheld {
                path,
                height,
                target_height,
                phase,
            } => {
                let tt = t + phase;
                let s = 0.45 * tt;
                let (p, yaw) = path.pose(s);
                let step = 2.0 * PI * 1.8 * tt;
                let pos = p
                    + Vec3::new(0.0, 0.0, height + 0.025 * step.sin())
                    + Vec3::new(-yaw.sin(), yaw.cos(), 0.0) * (0.012 * (0.5 * step).sin());
                let ahead = pos + Vec3::new(yaw.cos(), yaw.sin(), 0.0) * 2.0;
                let target = Vec3::new(ahead.x, ahead.y, *target_height);
                rotate_local(
                    &look_at(pos, target),
                    0.01 * (1.3 * tt).sin(),
                    0.012 * (step * 0.5).cos(),
                    0.015 * (0.7 * tt).sin(),
                )
            }
            Motion::Wheeled {
                path,
                height,
                elevation,
                speed,
                phase,
            } => {
                let s = stop_and_go_distance(t + phase, *speed, 6.0, 2.0);
                let (p, yaw) = path.pose(s);
                let pos = Vec3::new(p.x, p.y, *height);
                let dir = Vec3::new(
                    yaw.cos() * elevation.cos(),
                    yaw.sin() * elevation.cos(),
                    elevation.sin(),
                );
                // Small vibration of the chassis.
                let v = 0.002 * (37.0 * t).sin();
                rotate_local(&look_at(pos, pos + dir), v, 0.5 * v, 0.0)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_builds_an_optical_frame() {
        let p = look_at(Vec3::new(0.0, -2.0, 1.0), Vec3::new(0.0, 0.0, 1.0));
        let r = p.rotation;
        assert!((r * Vec3::z() - Vec3::y()).norm() < 1e-12, "z forward");
        assert!((r * Vec3::x() - Vec3::x()).norm() < 1e-12, "x right");
        assert!((r * Vec3::y() + Vec3::z()).norm() < 1e-12, "y down");
    }

    #[test]
    fn stop_and_go_moves_at_the_speed_and_stops() {
        let d = |t| stop_and_go_distance(t, 0.4, 6.0, 2.0);
        assert!((d(4.0) - d(3.0) - 0.4).abs() < 1e-12, "cruising at 0.4 m/s");
        assert!((d(9.5) - d(8.5)).abs() < 1e-12, "standing still");
        assert!(d(10.0) > d(9.99) - 1e-12 && (d(10.0) - 0.4 * 7.0).abs() < 1e-9);
    }

    #[test]
    fn wheeled_camera_is_at_350_mm_and_looks_10_degrees_up() {
        let path = PathLoop::new(vec![
            Vec3::new(-3.0, 0.0, 0.0),
            Vec3::new(3.0, 0.0, 0.0),
            Vec3::new(3.0, 0.5, 0.0),
            Vec3::new(-3.0, 0.5, 0.0),
        ]);
        let m = Motion::Wheeled {
            path,
            height: 0.35,
            elevation: 10f64.to_radians(),
            speed: 0.8,
            phase: 0.0,
        };
        for t in [0.0, 2.5, 7.0] {
            let p = m.pose(t);
            assert!((p.translation.vector.z - 0.35).abs() < 1e-9);
            let forward = p.rotation * Vec3::z();
            assert!(
                (forward.z.asin().to_degrees() - 10.0).abs() < 0.3,
                "{}",
                forward.z.asin().to_degrees()
            );
        }
        // Average speed over a cruise stretch.
        let a = m.pose(2.0).translation.vector;
        let b = m.pose(3.0).translation.vector;
        assert!(((b - a).norm() - 0.8).abs() < 0.01);
    }

    #[test]
    fn halfsphere_stays_on_the_sphere() {
        let m = Motion::HalfSphere {
            centre: Vec3::new(0.0, -1.8, 1.2),
            radius: 0.5,
            target: Vec3::new(0.0, 0.4, 0.9),
            phase: 0.0,
        };
        for k in 0..40 {
            let p = m.pose(k as f64 * 0.7).translation.vector;
            assert!(((p - Vec3::new(0.0, -1.8, 1.2)).norm() - 0.5).abs() < 1e-9);
        }
    }
}
