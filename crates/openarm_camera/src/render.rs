//! A small deterministic software renderer: a checkered ground plane cast
//! per pixel, and capsules and spheres rasterised with a depth buffer.
//! Enough to see where the arms, the gripper and the objects are, in the
//! camera's true pinhole geometry; not a photorealistic view.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::rig::Intrinsics;

/// An 8-bit RGB image, rows top to bottom.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    /// px
    pub width_px: u32,
    /// px
    pub height_px: u32,
    /// `width × height × 3` bytes, R G B per pixel.
    pub rgb: Vec<u8>,
}

impl Image {
    /// The pixel at column `u`, row `v` (panics outside the image, as
    /// slice indexing does).
    pub fn pixel(&self, u: u32, v: u32) -> [u8; 3] {
        let i = (v as usize * self.width_px as usize + u as usize) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// What a primitive is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// The points within `radius_m` of the segment `a`–`b`.
    Capsule {
        /// One end, in the scene's frame.
        a: Point3<f64>,
        /// The other end.
        b: Point3<f64>,
        /// m
        radius_m: f64,
    },
    /// A ball.
    Sphere {
        /// In the scene's frame.
        center: Point3<f64>,
        /// m
        radius_m: f64,
    },
}

/// A shape and its colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Primitive {
    /// The geometry.
    pub shape: Shape,
    /// Its colour, lit head-on.
    pub rgb: [u8; 3],
}

/// The ground (table top) plane, `z = z_m` in the scene's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ground {
    /// Height, m.
    pub z_m: f64,
    /// Checker tile, m.
    pub tile_m: f64,
}

const NEAR_M: f32 = 0.02;

/// Renders one camera's images; owns its buffers (no allocation per frame).
#[derive(Debug)]
pub struct Renderer {
    intrinsics: Intrinsics,
    /// Per pixel, the ray (x/z, y/z, 1) in the optical frame.
    rays: Vec<[f32; 2]>,
    depth: Vec<f32>,
    image: Image,
    /// The background of the last pose (a fixed camera redraws it by copy).
    background: Option<Background>,
}

/// A drawn background: the pose and ground it was drawn for, its pixels and depths.
#[derive(Debug)]
struct Background {
    world_from_camera: Isometry3<f64>,
    ground: Ground,
    rgb: Vec<u8>,
    depth: Vec<f32>,
}

impl Renderer {
    /// A renderer for `intrinsics`.
    pub fn new(intrinsics: Intrinsics) -> Self {
        let (w, h) = (intrinsics.width_px, intrinsics.height_px);
        let mut rays = Vec::with_capacity(w as usize * h as usize);
        for v in 0..h {
            for u in 0..w {
                rays.push([
                    ((f64::from(u) + 0.5 - intrinsics.cx_px) / intrinsics.fx_px) as f32,
                    ((f64::from(v) + 0.5 - intrinsics.cy_px) / intrinsics.fy_px) as f32,
                ]);
            }
        }
        Self {
            intrinsics,
            rays,
            depth: vec![f32::INFINITY; w as usize * h as usize],
            image: Image {
                width_px: w,
                height_px: h,
                rgb: vec![0; w as usize * h as usize * 3],
            },
            background: None,
        }
    }

    /// The camera model.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Draw the view of a camera at `world_from_camera` (optical frame).
    pub fn render(&mut self, world_from_camera: &Isometry3<f64>, ground: &Ground, primitives: &[Primitive]) -> &Image {
        self.background(world_from_camera, ground);
        let camera_from_world = world_from_camera.inverse();
        for p in primitives {
            match p.shape {
                Shape::Capsule { a, b, radius_m } => {
                    self.capsule(&(camera_from_world * a), &(camera_from_world * b), radius_m, p.rgb);
                }
                Shape::Sphere { center, radius_m } => {
                    let c = camera_from_world * center;
                    self.capsule(&c, &c, radius_m, p.rgb);
                }
            }
        }
        &self.image
    }

    /// Sky above the horizon, the checkered ground below, depth = the
    /// ground's optical z (infinite for the sky).
    fn background(&mut self, world_from_camera: &Isometry3<f64>, ground: &Ground) {
        if let Some(b) = &self.background
            && b.world_from_camera == *world_from_camera
            && b.ground == *ground
        {
            self.image.rgb.copy_from_slice(&b.rgb);
            self.depth.copy_from_slice(&b.depth);
            return;
        }
        self.draw_background(world_from_camera, ground);
        match &mut self.background {
            Some(b) => {
                b.world_from_camera = *world_from_camera;
                b.ground = *ground;
                b.rgb.copy_from_slice(&self.image.rgb);
                b.depth.copy_from_slice(&self.depth);
            }
            None => {
                self.background = Some(Background {
                    world_from_camera: *world_from_camera,
                    ground: *ground,
                    rgb: self.image.rgb.clone(),
                    depth: self.depth.clone(),
                });
            }
        }
    }

    fn draw_background(&mut self, world_from_camera: &Isometry3<f64>, ground: &Ground) {
        let r = world_from_camera.rotation.to_rotation_matrix();
        let m: [[f32; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)] as f32));
        let o = world_from_camera.translation.vector.cast::<f32>();
        let height = o.z - ground.z_m as f32;
        let inv_tile = 1.0 / ground.tile_m as f32;
        let (w, h) = (self.intrinsics.width_px as usize, self.intrinsics.height_px as usize);
        // Floor without a libm call (the cast truncates towards zero).
        let floor = |v: f32| v as i32 - i32::from(v < 0.0 && v != (v as i32) as f32);
        for row in 0..h {
            let fade_row = row as f32 / h as f32;
            let sky = [
                (150.0 + 60.0 * fade_row) as u8,
                (180.0 + 40.0 * fade_row) as u8,
                (215.0 + 25.0 * fade_row) as u8,
            ];
            for col in 0..w {
                let i = row * w + col;
                let [x, y] = self.rays[i];
                // World direction of the ray (x, y, 1).
                let dz = m[2][0] * x + m[2][1] * y + m[2][2];
                let px = &mut self.image.rgb[i * 3..i * 3 + 3];
                if height > 0.0 && dz < -1e-6 {
                    let dx = m[0][0] * x + m[0][1] * y + m[0][2];
                    let dy = m[1][0] * x + m[1][1] * y + m[1][2];
                    let t = -height / dz;
                    let gx = o.x + t * dx;
                    let gy = o.y + t * dy;
                    let checker = (floor(gx * inv_tile) + floor(gy * inv_tile)) & 1 == 0;
                    // The table under the arms is wood, the rest a grey floor.
                    let base: [f32; 3] = match (gx > 0.05 && gx < 0.75 && gy.abs() < 0.7, checker) {
                        (true, true) => [176.0, 140.0, 100.0],
                        (true, false) => [156.0, 122.0, 86.0],
                        (false, true) => [120.0, 120.0, 124.0],
                        (false, false) => [100.0, 100.0, 104.0],
                    };
                    let light = 0.55 + 0.45 / (1.0 + 0.15 * t);
                    px[0] = (base[0] * light) as u8;
                    px[1] = (base[1] * light) as u8;
                    px[2] = (base[2] * light) as u8;
                    self.depth[i] = t;
                } else if height < 0.0 && dz > 1e-6 {
                    // From under the table top: its dark underside.
                    px.copy_from_slice(&[70, 56, 44]);
                    self.depth[i] = -height / dz;
                } else {
                    px.copy_from_slice(&sky);
                    self.depth[i] = f32::INFINITY;
                }
            }
        }
    }

    /// A capsule between `a` and `b` in the optical frame.
    fn capsule(&mut self, a: &Point3<f64>, b: &Point3<f64>, radius_m: f64, rgb: [u8; 3]) {
        let (mut a, mut b) = (a.coords.cast::<f32>(), b.coords.cast::<f32>());
        let r = radius_m as f32;
        // Clip to the near plane.
        if a.z < NEAR_M && b.z < NEAR_M {
            return;
        }
        let clip = |p: &mut Vector3<f32>, q: &Vector3<f32>| {
            if p.z < NEAR_M {
                let s = (NEAR_M - p.z) / (q.z - p.z);
                *p += (q - *p) * s;
            }
        };
        let (a0, b0) = (a, b);
        clip(&mut a, &b0);
        clip(&mut b, &a0);
        let i = &self.intrinsics;
        let (fx, fy, cx, cy) = (i.fx_px as f32, i.fy_px as f32, i.cx_px as f32, i.cy_px as f32);
        let proj = |p: &Vector3<f32>| (fx * p.x / p.z + cx, fy * p.y / p.z + cy, fx * r / p.z);
        let (ua, va, ra) = proj(&a);
        let (ub, vb, rb) = proj(&b);
        let (w, h) = (i.width_px as f32, i.height_px as f32);
        let u0 = (ua - ra).min(ub - rb).floor().max(0.0);
        let u1 = (ua + ra).max(ub + rb).ceil().min(w);
        let v0 = (va - ra).min(vb - rb).floor().max(0.0);
        let v1 = (va + ra).max(vb + rb).ceil().min(h);
        if u0 >= u1 || v0 >= v1 {
            return;
        }
        let (su, sv) = (ub - ua, vb - va);
        let len2 = su * su + sv * sv;
        let width = self.intrinsics.width_px as usize;
        let rmax = ra.max(rb);
        let len = len2.sqrt();
        for v in v0 as usize..v1 as usize {
            let pv = v as f32 + 0.5;
            // Only the pixels of this row within rmax of the segment's line:
            // |(pu − ua)·sv − (pv − va)·su| ≤ rmax·len.
            let (mut ru0, mut ru1) = (u0, u1);
            if sv.abs() > 1e-3 {
                let centre = ua + (pv - va) * su / sv;
                let half = rmax * len / sv.abs() + 1.0;
                ru0 = ru0.max((centre - half).floor());
                ru1 = ru1.min((centre + half).ceil());
            }
            if ru0 >= ru1 {
                continue;
            }
            for u in ru0 as usize..ru1 as usize {
                let pu = u as f32 + 0.5;
                let t = if len2 > 1e-9 {
                    (((pu - ua) * su + (pv - va) * sv) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (du, dv) = (pu - (ua + t * su), pv - (va + t * sv));
                let rad = ra + t * (rb - ra);
                let d2 = du * du + dv * dv;
                if d2 >= rad * rad {
                    continue;
                }
                let bulge = (1.0 - d2 / (rad * rad)).sqrt();
                let z = a.z + t * (b.z - a.z) - r * bulge;
                let idx = v * width + u;
                if z >= self.depth[idx] {
                    continue;
                }
                self.depth[idx] = z;
                // Lit from the camera, a little from the top left.
                let side = if rad > 0.0 {
                    (-du - dv) / (rad * std::f32::consts::SQRT_2)
                } else {
                    0.0
                };
                let light = (0.25 + 0.6 * bulge + 0.15 * side).clamp(0.0, 1.0);
                let px = &mut self.image.rgb[idx * 3..idx * 3 + 3];
                for (c, base) in px.iter_mut().zip(rgb) {
                    *c = (f32::from(base) * light) as u8;
                }
            }
        }
    }
}
