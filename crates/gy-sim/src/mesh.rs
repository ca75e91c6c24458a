//! Triangle meshes built from boxes and quads, each triangle carrying its material, its
//! instance and the planar texture frame of its face.

use gy_geom::{Se3, Vec3};

/// Index into the scene's material table.
pub type MaterialId = u16;

/// One triangle in world coordinates.
#[derive(Debug, Clone, Copy)]
pub struct Triangle {
    pub v: [Vec3; 3],
    /// Unit face normal (outwards).
    pub normal: Vec3,
    /// Texture frame of the face: `uv = ((p - origin) . u_axis, (p - origin) . v_axis)` metres.
    pub origin: Vec3,
    pub u_axis: Vec3,
    pub v_axis: Vec3,
    pub material: MaterialId,
    /// 0 = static scene, else the object's instance id.
    pub instance: u16,
}

/// A growing list of triangles.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    pub triangles: Vec<Triangle>,
}

impl Mesh {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn extend(&mut self, other: &Mesh) {
        self.triangles.extend_from_slice(&other.triangles);
    }

    /// A quad `origin + a*u + b*v` for `a, b` in `[0, 1]`, facing `u x v`, texture frame on its
    /// corner (so the texture stays attached to the face when the quad moves).
    pub fn quad(&mut self, origin: Vec3, u: Vec3, v: Vec3, material: MaterialId, instance: u16) {
        let normal = u.cross(&v).normalize();
        let (p0, p1, p2, p3) = (origin, origin + u, origin + u + v, origin + v);
        let (ua, va) = (u.normalize(), v.normalize());
        for v3 in [[p0, p1, p2], [p0, p2, p3]] {
            self.triangles.push(Triangle {
                v: v3,
                normal,
                origin,
                u_axis: ua,
                v_axis: va,
                material,
                instance,
            });
        }
    }

    /// An axis-aligned box in the frame `pose` (centre at the pose origin), size `size`.
    pub fn cuboid(&mut self, pose: &Se3, size: Vec3, material: MaterialId, instance: u16) {
        self.cuboid_faces(pose, size, [material; 6], instance);
    }

    /// A box with one material per face: `+x, -x, +y, -y, +z, -z`.
    pub fn cuboid_faces(&mut self, pose: &Se3, size: Vec3, materials: [MaterialId; 6], instance: u16) {
        let h = size / 2.0;
        let r = pose.rotation;
        let c = pose.translation.vector;
        let ex = r * Vec3::x() * size.x;
        let ey = r * Vec3::y() * size.y;
        let ez = r * Vec3::z() * size.z;
        let corner = c - r * h;
        // +x face: origin at x = +h, spanning y then z (normal +x).
        self.quad(corner + ex, ey, ez, materials[0], instance);
        self.quad(corner + ey, -ey, ez, materials[1], instance);
        self.quad(corner + ex + ey, -ex, ez, materials[2], instance);
        self.quad(corner, ex, ez, materials[3], instance);
        self.quad(corner + ez, ex, ey, materials[4], instance);
        self.quad(corner + ey, ex, -ey, materials[5], instance);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuboid_normals_point_outwards() {
        let mut m = Mesh::new();
        let pose = Se3::translation(1.0, 2.0, 3.0);
        m.cuboid(&pose, Vec3::new(0.5, 1.0, 2.0), 0, 1);
        assert_eq!(m.triangles.len(), 12);
        let centre = Vec3::new(1.0, 2.0, 3.0);
        for t in &m.triangles {
            let face_centre = (t.v[0] + t.v[1] + t.v[2]) / 3.0;
            assert!((face_centre - centre).dot(&t.normal) > 0.0, "outward normal");
            let e = (t.v[1] - t.v[0]).cross(&(t.v[2] - t.v[0]));
            assert!(e.dot(&t.normal) > 0.0, "winding agrees with the normal");
        }
    }
}
