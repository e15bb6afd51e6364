//! A CPU ray tracer for looking at results without leaving the terminal: one primary ray per
//! pixel through the descriptor's triangle BVH (the same one heightmaps use), the hit shaded by
//! a head light plus ambient, its colour from the mesh's vertex colours, or from a texture
//! through its UVs, or a neutral grey. Rows are traced in parallel; the picture is the same
//! whatever the thread count. No IO: callers encode the image (PNG via `image`).

use glam::{Vec2, Vec3};
use image::{Rgb, RgbImage};
use rayon::prelude::*;
use sample_descriptor::bvh::TriangleBvh;
use sample_mesh::Mesh;

/// Where the camera looks from, for a camera fitted to the mesh, named relative to the
/// mesh's up axis ([`up_axis`]): `front` looks at the mesh horizontally, `side` from its
/// right, `top` down along the up axis, `iso` from above a front corner.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// Horizontally, from the front.
    Front,
    /// Horizontally, from the right.
    Side,
    /// Down along the up axis.
    Top,
    /// From above the front right corner.
    Iso,
}

impl Preset {
    /// Parses `front`, `side`, `top`, `iso`.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "front" => Preset::Front,
            "side" => Preset::Side,
            "top" => Preset::Top,
            "iso" => Preset::Iso,
            _ => return None,
        })
    }

    /// The direction from the target to the eye and the picture's up, for a mesh whose up
    /// axis is `up` (a unit axis vector).
    fn direction(self, up: Vec3) -> (Vec3, Vec3) {
        // The front is the next axis after up, cyclically (y up: +z front, the classic
        // view; z up: -y front, looking along +y as CAD programs do); the side completes a
        // right-handed frame.
        let front = if up.y.abs() > 0.5 {
            Vec3::Z
        } else if up.z.abs() > 0.5 {
            -Vec3::Y
        } else {
            Vec3::Z
        } * if up.dot(Vec3::ONE) < 0.0 { -1.0 } else { 1.0 };
        let side = up.cross(front).normalize_or(Vec3::X);
        match self {
            Preset::Front => (front, up),
            Preset::Side => (side, up),
            Preset::Top => (up, -front),
            Preset::Iso => ((front + side + up).normalize(), up),
        }
    }
}

/// A mesh's up axis: `+z` when most of its area faces along z (a board, a chip package, a
/// plate: CAD parts are modelled z up), else `+y` (scans and characters are y up). Measured
/// as the area-weighted share of squared normal components along each axis.
pub fn up_axis(mesh: &Mesh) -> Vec3 {
    let mut share = Vec3::ZERO;
    for f in 0..mesh.triangle_count() {
        let n = mesh.face_area_normal(f);
        let area = n.length();
        if area > 0.0 {
            share += n * n / area;
        }
    }
    let total = share.x + share.y + share.z;
    if total > 0.0 && share.z / total > 0.5 {
        Vec3::Z
    } else {
        Vec3::Y
    }
}

/// Parses an up axis: `x`, `y`, `z` (with an optional sign), or `auto` for [`up_axis`].
pub fn parse_up(s: &str, mesh: &Mesh) -> Option<Vec3> {
    Some(match s {
        "auto" => up_axis(mesh),
        "x" | "+x" => Vec3::X,
        "-x" => -Vec3::X,
        "y" | "+y" => Vec3::Y,
        "-y" => -Vec3::Y,
        "z" | "+z" => Vec3::Z,
        "-z" => -Vec3::Z,
        _ => return None,
    })
}

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// The eye.
    pub eye: Vec3,
    /// The point looked at.
    pub target: Vec3,
    /// Up, roughly.
    pub up: Vec3,
    /// Vertical field of view, degrees.
    pub fov: f32,
}

impl Camera {
    /// A camera that frames the whole mesh from a preset direction, the mesh's up axis being
    /// `up`.
    pub fn fit(mesh: &Mesh, preset: Preset, up: Vec3, fov: f32) -> Self {
        let (dir, up) = preset.direction(up);
        let (centre, radius) = match mesh.bounding_box() {
            Some(b) => ((b.min + b.max) / 2.0, ((b.max - b.min).length() / 2.0).max(1e-6)),
            None => (Vec3::ZERO, 1.0),
        };
        let distance = radius / (fov.to_radians() / 2.0).sin() * 1.05;
        Self {
            eye: centre + dir * distance,
            target: centre,
            up,
            fov,
        }
    }

    /// The unit direction of the ray through a point of a `width` x `height` picture, in
    /// pixels from its top-left corner (pixel centres at +0.5).
    pub fn ray(&self, x: f32, y: f32, width: u32, height: u32) -> Vec3 {
        Rays::new(self, width, height).direction(x, y)
    }

    /// Where a point lands in a `width` x `height` picture (pixels from the top-left), or
    /// `None` when it is behind the eye: the inverse of [`Self::ray`].
    pub fn project(&self, p: Vec3, width: u32, height: u32) -> Option<Vec2> {
        Rays::new(self, width, height).project(p)
    }
}

/// A camera set up for a `width` x `height` picture: its basis and half extents, computed once
/// for all the picture's rays.
struct Rays {
    eye: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    half_w: f32,
    half_h: f32,
    width: f32,
    height: f32,
}

impl Rays {
    fn new(cam: &Camera, width: u32, height: u32) -> Self {
        let forward = (cam.target - cam.eye).normalize_or(Vec3::NEG_Z);
        let right = forward.cross(cam.up).normalize_or(Vec3::X);
        let half_h = (cam.fov.to_radians() / 2.0).tan();
        Self {
            eye: cam.eye,
            forward,
            right,
            up: right.cross(forward),
            half_w: half_h * width as f32 / height.max(1) as f32,
            half_h,
            width: width.max(1) as f32,
            height: height.max(1) as f32,
        }
    }

    fn direction(&self, x: f32, y: f32) -> Vec3 {
        let px = (2.0 * x / self.width - 1.0) * self.half_w;
        let py = (1.0 - 2.0 * y / self.height) * self.half_h;
        (self.forward + self.right * px + self.up * py).normalize()
    }

    fn project(&self, p: Vec3) -> Option<Vec2> {
        let d = p - self.eye;
        let depth = d.dot(self.forward);
        if depth <= 0.0 {
            return None;
        }
        let px = d.dot(self.right) / depth / self.half_w;
        let py = d.dot(self.up) / depth / self.half_h;
        Some(Vec2::new((px + 1.0) / 2.0 * self.width, (1.0 - py) / 2.0 * self.height))
    }
}

/// What a render needs besides the mesh.
pub struct Scene<'a> {
    /// The mesh's BVH.
    pub bvh: &'a TriangleBvh,
    /// A texture sampled through the mesh's UVs, where `textured` allows.
    pub texture: Option<&'a RgbImage>,
    /// Per vertex: whether the texture applies there (all, when `None`).
    pub textured: Option<&'a [f32]>,
}

/// Picture settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The camera.
    pub camera: Camera,
    /// Ambient share of the light, 0..1.
    pub ambient: f32,
    /// Background colour.
    pub background: [u8; 3],
}

/// The colour ramp fields are shown in: blue (0, low, similar) through cyan, green and
/// yellow to red (1, high, dissimilar).
pub fn ramp(t: f32) -> Vec3 {
    let t = t.clamp(0.0, 1.0) * 4.0;
    match t {
        t if t < 1.0 => Vec3::new(0.0, t, 1.0),
        t if t < 2.0 => Vec3::new(0.0, 1.0, 2.0 - t),
        t if t < 3.0 => Vec3::new(t - 2.0, 1.0, 0.0),
        t => Vec3::new(1.0, 4.0 - t, 0.0),
    }
}

/// The colour where nothing else says.
const GREY: Vec3 = Vec3::new(0.78, 0.78, 0.76);

/// Renders the mesh.
pub fn render(mesh: &Mesh, scene: &Scene<'_>, s: &Settings) -> RgbImage {
    render_with_progress(mesh, scene, s, &|_| true).expect("never stopped")
}

/// [`render`], calling `progress` with the fraction of rows done (from any thread, about a
/// hundred times a picture); `None` when it returns false (the caller cancelled).
pub fn render_with_progress(
    mesh: &Mesh,
    scene: &Scene<'_>,
    s: &Settings,
    progress: &(dyn Fn(f32) -> bool + Sync),
) -> Option<RgbImage> {
    let cam = s.camera;
    let far = mesh.bounding_box().map_or(1e6, |b| {
        (b.max - b.min).length() + (cam.eye - (b.min + b.max) / 2.0).length()
    }) * 2.0;
    let width = s.width as usize;
    let rays = Rays::new(&cam, s.width, s.height);
    let mut pixels = vec![0u8; width * s.height as usize * 3];
    let rows = s.height.max(1) as usize;
    let report_every = rows.div_ceil(100);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let stopped = std::sync::atomic::AtomicBool::new(false);
    pixels.par_chunks_mut(width * 3).enumerate().for_each(|(y, row)| {
        if stopped.load(std::sync::atomic::Ordering::Relaxed) {
            return;
        }
        for x in 0..width {
            let dir = rays.direction(x as f32 + 0.5, y as f32 + 0.5);
            let c = shade(mesh, scene, s, cam.eye, dir, far);
            row[x * 3..x * 3 + 3].copy_from_slice(&c);
        }
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        if n.is_multiple_of(report_every) && !progress(n as f32 / rows as f32) {
            stopped.store(true, std::sync::atomic::Ordering::Relaxed);
        }
    });
    if stopped.into_inner() {
        return None;
    }
    Some(RgbImage::from_raw(s.width, s.height, pixels).expect("the buffer has width x height pixels"))
}

fn shade(mesh: &Mesh, scene: &Scene<'_>, s: &Settings, eye: Vec3, dir: Vec3, far: f32) -> [u8; 3] {
    let Some((t, prim)) = scene.bvh.closest_hit(eye, dir, 0.0, far) else {
        return s.background;
    };
    let face = scene.bvh.mesh_face(prim) as usize;
    let tri = mesh.triangles()[face];
    let [a, b, c] = *scene.bvh.corners(prim);
    let hit = eye + dir * t;
    let w = barycentric(hit, a, b, c);
    let lerp3 = |v: &[Vec3]| v[tri[0] as usize] * w.x + v[tri[1] as usize] * w.y + v[tri[2] as usize] * w.z;
    let mut n = match mesh.normals() {
        Some(normals) => lerp3(normals).normalize_or((b - a).cross(c - a).normalize_or(Vec3::Z)),
        None => (b - a).cross(c - a).normalize_or(Vec3::Z),
    };
    if n.dot(dir) > 0.0 {
        n = -n;
    }
    let textured = scene
        .textured
        .is_none_or(|m| m[tri[0] as usize] * w.x + m[tri[1] as usize] * w.y + m[tri[2] as usize] * w.z > 0.5);
    let base = match (scene.texture, mesh.uvs()) {
        (Some(tex), Some(uvs)) if textured => {
            let uv = uvs[tri[0] as usize] * w.x + uvs[tri[1] as usize] * w.y + uvs[tri[2] as usize] * w.z;
            sample(tex, uv)
        }
        _ => match mesh.colors() {
            Some(colors) => lerp3(colors),
            None => GREY,
        },
    };
    // Head light: from the eye, so every visible face is lit.
    let diffuse = n.dot(-dir).max(0.0);
    let lit = base * (s.ambient + (1.0 - s.ambient) * diffuse);
    lit.to_array().map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
}

fn barycentric(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Vec3 {
    let (v0, v1, v2) = (b - a, c - a, p - a);
    let (d00, d01, d11) = (v0.dot(v0), v0.dot(v1), v1.dot(v1));
    let (d20, d21) = (v2.dot(v0), v2.dot(v1));
    let den = d00 * d11 - d01 * d01;
    if den == 0.0 {
        return Vec3::new(1.0, 0.0, 0.0);
    }
    let v = (d11 * d20 - d01 * d21) / den;
    let w = (d00 * d21 - d01 * d20) / den;
    Vec3::new(1.0 - v - w, v, w)
}

/// Bilinear texture lookup with wrapping; `v` up, as OBJ and the parameterization have it.
fn sample(tex: &RgbImage, uv: Vec2) -> Vec3 {
    let (w, h) = (tex.width() as f32, tex.height() as f32);
    let x = uv.x.rem_euclid(1.0) * w - 0.5;
    let y = (1.0 - uv.y.rem_euclid(1.0)) * h - 0.5;
    let (x0, y0) = (x.floor(), y.floor());
    let (tx, ty) = (x - x0, y - y0);
    let at = |xi: f32, yi: f32| {
        let px = (xi.rem_euclid(w)) as u32;
        let py = (yi.rem_euclid(h)) as u32;
        let Rgb(c) = *tex.get_pixel(px.min(tex.width() - 1), py.min(tex.height() - 1));
        Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32) / 255.0
    };
    let top = at(x0, y0) * (1.0 - tx) + at(x0 + 1.0, y0) * tx;
    let bottom = at(x0, y0 + 1.0) * (1.0 - tx) + at(x0 + 1.0, y0 + 1.0) * tx;
    top * (1.0 - ty) + bottom * ty
}

/// A procedural texture for UV results when none is given: a checkerboard with a ring, so
/// orientation and mirroring show.
pub fn checker(size: u32) -> RgbImage {
    RgbImage::from_fn(size, size, |x, y| {
        let u = (x as f32 + 0.5) / size as f32;
        let v = 1.0 - (y as f32 + 0.5) / size as f32;
        let p = Vec2::new(u - 0.5, v - 0.5) * 2.0;
        let checker = ((u * 8.0).floor() as i32 + (v * 8.0).floor() as i32) % 2 == 0;
        let ring = (p.length() - 0.7).abs() < 0.06;
        // An arrow along +u marks the orientation.
        let arrow = p.x > 0.1 && p.x < 0.6 && p.y.abs() < 0.05 + (0.6 - p.x) * 0.15 * f32::from(p.x > 0.4);
        if arrow {
            Rgb([230, 40, 40])
        } else if ring {
            Rgb([250, 200, 30])
        } else if checker {
            Rgb([40, 80, 160])
        } else {
            Rgb([235, 235, 235])
        }
    })
}

mod marks;

pub use marks::{Legend, Mark, draw_legend, draw_marks};

#[cfg(test)]
mod tests;
