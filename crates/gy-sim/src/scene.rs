//! The static scenes: an office-like room (desk, shelves, posters, one deliberately bare white
//! wall) and a plant-factory aisle (racks with plant trays and vegetable packages, floor
//! markings, a bare white end wall), with their materials, lights and object instances.

use crate::mesh::{MaterialId, Mesh};
use crate::texture::{generate, Texture, TextureKind};
use crate::CLASS_PACKAGE;
use gy_geom::{Se3, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One object instance of the scene (for labels and masks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Instance {
    pub id: u16,
    pub class: u8,
    /// Whether the object moves during the sequence.
    pub dynamic: bool,
}

/// Materials, looked up by [`MaterialId`].
#[derive(Debug, Clone, Default)]
pub struct Materials {
    pub textures: Vec<Texture>,
    kinds: Vec<(TextureKind, u64)>,
}

impl Materials {
    /// What material `id` was generated as.
    pub fn kind(&self, id: MaterialId) -> TextureKind {
        self.kinds[id as usize].0
    }

    /// The material of `kind`, generated once per `(kind, variant)`.
    pub fn get(&mut self, kind: TextureKind, variant: u64, seed: u64) -> MaterialId {
        if let Some(i) = self.kinds.iter().position(|&(k, v)| k == kind && v == variant) {
            return i as MaterialId;
        }
        let tex_seed = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (variant << 8) ^ (self.kinds.len() as u64);
        self.textures.push(generate(kind, tex_seed));
        self.kinds.push((kind, variant));
        (self.textures.len() - 1) as MaterialId
    }
}

/// A static scene.
#[derive(Debug, Clone)]
pub struct Scene {
    pub mesh: Mesh,
    pub materials: Materials,
    pub instances: Vec<Instance>,
    /// Point lights (world position, strength).
    pub lights: Vec<(Vec3, f32)>,
    /// Where cameras look from and at by default.
    pub camera_base: Vec3,
    pub camera_target: Vec3,
    /// Free floor area for paths: `(min_x, max_x, min_y, max_y)`.
    pub walk_area: (f64, f64, f64, f64),
    /// Seats for sitting people: position of the seat centre and facing yaw.
    pub seats: Vec<(Vec3, f64)>,
    next_instance: u16,
}

impl Scene {
    fn new() -> Self {
        Scene {
            mesh: Mesh::new(),
            materials: Materials::default(),
            instances: Vec::new(),
            lights: Vec::new(),
            camera_base: Vec3::zeros(),
            camera_target: Vec3::zeros(),
            walk_area: (0.0, 0.0, 0.0, 0.0),
            seats: Vec::new(),
            next_instance: 1,
        }
    }

    /// A new object instance id.
    pub fn new_instance(&mut self, class: u8, dynamic: bool) -> u16 {
        let id = self.next_instance;
        self.next_instance += 1;
        self.instances.push(Instance { id, class, dynamic });
        id
    }

    fn boxed(&mut self, centre: Vec3, size: Vec3, material: MaterialId) {
        self.mesh
            .cuboid(&Se3::translation(centre.x, centre.y, centre.z), size, material, 0);
    }

    /// A room-sized box seen from inside: floor, ceiling and four walls facing inwards.
    fn enclosure(
        &mut self,
        (x0, x1, y0, y1): (f64, f64, f64, f64),
        height: f64,
        floor: MaterialId,
        ceiling: MaterialId,
        walls: [MaterialId; 4],
    ) {
        let (w, d) = (x1 - x0, y1 - y0);
        self.mesh.quad(
            Vec3::new(x0, y0, 0.0),
            Vec3::new(w, 0.0, 0.0),
            Vec3::new(0.0, d, 0.0),
            floor,
            0,
        );
        self.mesh.quad(
            Vec3::new(x0, y1, height),
            Vec3::new(w, 0.0, 0.0),
            Vec3::new(0.0, -d, 0.0),
            ceiling,
            0,
        );
        // Walls at y = y1 (back), x = x0 (left), x = x1 (right), y = y0 (front), normals inwards.
        self.mesh.quad(
            Vec3::new(x0, y1, 0.0),
            Vec3::new(w, 0.0, 0.0),
            Vec3::new(0.0, 0.0, height),
            walls[0],
            0,
        );
        self.mesh.quad(
            Vec3::new(x0, y0, 0.0),
            Vec3::new(0.0, d, 0.0),
            Vec3::new(0.0, 0.0, height),
            walls[1],
            0,
        );
        self.mesh.quad(
            Vec3::new(x1, y1, 0.0),
            Vec3::new(0.0, -d, 0.0),
            Vec3::new(0.0, 0.0, height),
            walls[2],
            0,
        );
        self.mesh.quad(
            Vec3::new(x1, y0, 0.0),
            Vec3::new(-w, 0.0, 0.0),
            Vec3::new(0.0, 0.0, height),
            walls[3],
            0,
        );
    }

    /// The office-like room of the TUM fr3 sequences: a desk in the middle of the view.
    pub fn room(seed: u64) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_0001);
        let mut s = Scene::new();
        let m = &mut s.materials;
        let floor = m.get(TextureKind::FloorTiles, 0, seed);
        let ceiling = m.get(TextureKind::Concrete, 0, seed);
        let wallpaper = m.get(TextureKind::Wallpaper, 0, seed);
        let white = m.get(TextureKind::BareWhite, 0, seed);
        let wood = m.get(TextureKind::Wood, 0, seed);
        let metal = m.get(TextureKind::Metal, 0, seed);
        let screen = m.get(TextureKind::Screen, 0, seed);
        let books: Vec<MaterialId> = (0..3).map(|v| m.get(TextureKind::Books, v, seed)).collect();
        let posters: Vec<MaterialId> = (0..5).map(|v| m.get(TextureKind::Poster, v, seed)).collect();
        let chair = m.get(TextureKind::Cloth([50, 50, 60]), 0, seed);
        let card = m.get(TextureKind::Cardboard, 0, seed);
        // 6 m x 5 m x 2.8 m; the left wall is bare and white (the paper's hard case).
        s.enclosure(
            (-3.0, 3.0, -2.5, 2.5),
            2.8,
            floor,
            ceiling,
            [wallpaper, white, wallpaper, wallpaper],
        );
        // Desk in front of the back wall.
        s.boxed(Vec3::new(0.0, 0.6, 0.74), Vec3::new(1.8, 0.8, 0.04), wood);
        for (dx, dy) in [(-0.85, 0.25), (0.85, 0.25), (-0.85, 0.95), (0.85, 0.95)] {
            s.boxed(Vec3::new(dx, dy, 0.36), Vec3::new(0.05, 0.05, 0.72), metal);
        }
        s.boxed(Vec3::new(0.0, 0.95, 0.37), Vec3::new(1.7, 0.02, 0.5), wood);
        s.mesh.cuboid_faces(
            &Se3::translation(-0.3, 0.8, 1.0),
            Vec3::new(0.6, 0.05, 0.4),
            [metal, metal, metal, screen, metal, metal],
            0,
        );
        s.boxed(Vec3::new(-0.3, 0.82, 0.78), Vec3::new(0.2, 0.15, 0.04), metal);
        s.boxed(Vec3::new(0.45, 0.55, 0.78), Vec3::new(0.3, 0.22, 0.05), books[0]);
        s.boxed(Vec3::new(0.6, 0.75, 0.83), Vec3::new(0.25, 0.3, 0.15), books[1]);
        s.boxed(Vec3::new(-0.3, 0.45, 0.765), Vec3::new(0.45, 0.15, 0.02), screen);
        // Shelves along the back wall, left and right of the desk.
        for &x in &[-2.1, 1.9] {
            for k in 0..5 {
                s.boxed(
                    Vec3::new(x, 2.3, 0.02 + 0.45 * k as f64),
                    Vec3::new(1.1, 0.35, 0.03),
                    wood,
                );
                if k < 4 {
                    let b = books[rng.gen_range(0..3)];
                    s.boxed(
                        Vec3::new(x + rng.gen_range(-0.15..0.15), 2.32, 0.2 + 0.45 * k as f64),
                        Vec3::new(rng.gen_range(0.5..0.9), 0.25, 0.3),
                        b,
                    );
                }
            }
            for dx in [-0.54, 0.54] {
                s.boxed(Vec3::new(x + dx, 2.3, 0.95), Vec3::new(0.03, 0.35, 1.9), wood);
            }
        }
        // A cardboard box on the floor (a static package).
        let pkg = s.new_instance(CLASS_PACKAGE, false);
        s.mesh
            .cuboid(&Se3::translation(2.2, 0.8, 0.2), Vec3::new(0.5, 0.4, 0.4), card, pkg);
        // Posters on the back and right walls (thin boxes a centimetre off the wall).
        for (i, &(x, z, w, h)) in [(-0.9, 1.7, 0.7, 0.9), (0.6, 1.8, 1.0, 0.7), (-2.2, 2.3, 0.6, 0.4)]
            .iter()
            .enumerate()
        {
            s.boxed(Vec3::new(x, 2.49, z), Vec3::new(w, 0.01, h), posters[i]);
        }
        for (i, &(y, z, w, h)) in [(-0.8, 1.5, 1.1, 0.8), (1.2, 1.6, 0.7, 1.0)].iter().enumerate() {
            s.boxed(Vec3::new(2.99, y, z), Vec3::new(0.01, w, h), posters[3 + i]);
        }
        s.boxed(Vec3::new(2.7, -1.8, 0.6), Vec3::new(0.5, 0.5, 1.2), wood);
        // Chairs (their seats are where sitting people sit).
        for &(x, y, yaw) in &[
            (-0.5, 0.05, std::f64::consts::FRAC_PI_2),
            (0.55, 0.05, std::f64::consts::FRAC_PI_2),
        ] {
            s.boxed(Vec3::new(x, y, 0.45), Vec3::new(0.45, 0.45, 0.06), chair);
            s.boxed(Vec3::new(x, y - 0.22, 0.75), Vec3::new(0.45, 0.05, 0.55), chair);
            s.boxed(Vec3::new(x, y, 0.22), Vec3::new(0.05, 0.05, 0.44), metal);
            s.seats.push((Vec3::new(x, y, 0.48), yaw));
        }
        s.lights = vec![(Vec3::new(0.0, 0.0, 2.7), 1.0), (Vec3::new(-1.5, 1.5, 2.7), 0.6)];
        s.camera_base = Vec3::new(0.0, -1.9, 1.35);
        s.camera_target = Vec3::new(0.0, 0.7, 0.9);
        s.walk_area = (-1.8, 1.8, -0.6, 1.9);
        s
    }

    /// A plant-factory aisle: racks with plant trays on both sides, packages on some shelves.
    pub fn plant_factory(seed: u64) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_0002);
        let mut s = Scene::new();
        let m = &mut s.materials;
        let floor = m.get(TextureKind::FloorMarking, 0, seed);
        let concrete = m.get(TextureKind::Concrete, 0, seed);
        let white = m.get(TextureKind::BareWhite, 0, seed);
        let metal = m.get(TextureKind::Metal, 0, seed);
        let trays: Vec<MaterialId> = (0..3).map(|v| m.get(TextureKind::PlantTray, v, seed)).collect();
        let card = m.get(TextureKind::Cardboard, 0, seed);
        let posters: Vec<MaterialId> = (0..2).map(|v| m.get(TextureKind::Poster, v, seed)).collect();
        // 14 m long, 4 m wide hall; the far end wall (x = +7) is bare white.
        s.enclosure(
            (-7.0, 7.0, -2.0, 2.0),
            3.0,
            floor,
            concrete,
            [concrete, concrete, white, concrete],
        );
        for side in [-1.0f64, 1.0] {
            let y = side * 1.55;
            for k in 0..9 {
                let x = -6.0 + 1.5 * k as f64;
                // Posts.
                for dy in [-0.3, 0.3] {
                    s.boxed(Vec3::new(x, y + dy, 1.1), Vec3::new(0.05, 0.05, 2.2), metal);
                }
            }
            for level in 0..4 {
                let z = 0.35 + 0.55 * level as f64;
                s.boxed(Vec3::new(0.0, y, z), Vec3::new(12.2, 0.65, 0.03), metal);
                // Trays and packages along the shelf.
                let mut x = -5.9;
                while x < 5.9 {
                    let w: f64 = rng.gen_range(0.5..0.9);
                    if rng.gen::<f64>() < 0.18 {
                        let id = s.new_instance(CLASS_PACKAGE, false);
                        let size = Vec3::new(w.min(0.5), 0.35, rng.gen_range(0.15..0.3));
                        s.mesh.cuboid(
                            &Se3::translation(x + w / 2.0, y - side * 0.05, z + 0.015 + size.z / 2.0),
                            size,
                            card,
                            id,
                        );
                    } else {
                        let t = trays[rng.gen_range(0..3)];
                        s.boxed(Vec3::new(x + w / 2.0, y, z + 0.07), Vec3::new(w - 0.04, 0.55, 0.11), t);
                    }
                    x += w;
                }
                // Grow lights under the next shelf.
                s.boxed(Vec3::new(0.0, y, z + 0.5), Vec3::new(12.0, 0.08, 0.02), white);
            }
        }
        s.boxed(Vec3::new(-6.99, 0.0, 1.6), Vec3::new(0.01, 1.2, 0.8), posters[0]);
        s.boxed(Vec3::new(-3.0, 1.99, 2.5), Vec3::new(1.0, 0.01, 0.5), posters[1]);
        s.lights = vec![(Vec3::new(-3.0, 0.0, 2.9), 0.9), (Vec3::new(3.0, 0.0, 2.9), 0.9)];
        s.camera_base = Vec3::new(-4.5, 0.0, 1.3);
        s.camera_target = Vec3::new(3.0, 0.0, 1.0);
        s.walk_area = (-6.0, 6.0, -0.7, 0.7);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn enclosure_faces_point_into_the_room() {
        for scene in [Scene::room(1), Scene::plant_factory(1)] {
            // The first six quads are the enclosure; the walk area's centre is inside.
            let (x0, x1, y0, y1) = scene.walk_area;
            let inside = Vec3::new((x0 + x1) / 2.0, (y0 + y1) / 2.0, 1.0);
            for t in &scene.mesh.triangles[..12] {
                assert!(
                    (inside - t.v[0]).dot(&t.normal) > 0.0,
                    "normal {:?} faces away from the room",
                    t.normal
                );
            }
        }
    }
}
