//! The 3D view: an orbit camera over a mesh output, pictures traced on the CPU by
//! `sample-render` on a thread of their own (coarse while the camera moves, full size when it
//! rests, so the UI never waits for a picture), vertices coloured by a per-vertex field from
//! blue (low) to red (high), and picking by a ray through the same BVH.

use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use glam::Vec3;
use sample_descriptor::bvh::TriangleBvh;
use sample_mesh::Mesh;
use sample_render::{Camera, Preset, Scene, Settings};

/// How the mesh is coloured.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Coloring {
    /// Neutral grey.
    Plain,
    /// The mesh's own vertex colours.
    VertexColors,
    /// A named per-vertex field, blue to red.
    Field(String),
}

impl Coloring {
    /// How the menu names it.
    pub fn label(&self) -> String {
        match self {
            Coloring::Plain => "plain".into(),
            Coloring::VertexColors => "vertex colours".into(),
            Coloring::Field(f) => format!("field `{f}`"),
        }
    }
}

/// An orbit camera: yaw and pitch about a target, at a distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Orbit {
    /// The point orbited.
    pub target: Vec3,
    /// About the up axis, radians.
    pub yaw: f32,
    /// Above the horizon, radians.
    pub pitch: f32,
    /// From the target.
    pub distance: f32,
    /// Vertical field of view, degrees.
    pub fov: f32,
}

impl Orbit {
    /// A camera that frames the mesh from the front.
    pub fn fit(mesh: &Mesh) -> Self {
        let c = Camera::fit(mesh, Preset::Front, 35.0);
        Self {
            target: c.target,
            yaw: 0.0,
            pitch: 0.35,
            distance: (c.eye - c.target).length(),
            fov: 35.0,
        }
    }

    /// The camera it describes.
    pub fn camera(&self) -> Camera {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        let dir = Vec3::new(sy * cp, sp, cy * cp);
        Camera {
            eye: self.target + dir * self.distance,
            target: self.target,
            up: Vec3::Y,
            fov: self.fov,
        }
    }

    /// Turns by a drag of `dx`, `dy` points.
    pub fn rotate(&mut self, dx: f32, dy: f32) {
        self.yaw -= dx * 0.01;
        self.pitch = (self.pitch + dy * 0.01).clamp(-1.55, 1.55);
    }

    /// Moves the target by a drag of `dx`, `dy` points in a view `height` points tall.
    pub fn pan(&mut self, dx: f32, dy: f32, height: f32) {
        let cam = self.camera();
        let forward = (cam.target - cam.eye).normalize();
        let right = forward.cross(Vec3::Y).normalize_or(Vec3::X);
        let up = right.cross(forward);
        let per_point = 2.0 * self.distance * (self.fov.to_radians() / 2.0).tan() / height.max(1.0);
        self.target += (-right * dx + up * dy) * per_point;
    }

    /// Moves closer (factor < 1) or away.
    pub fn zoom(&mut self, factor: f32) {
        self.distance = (self.distance * factor).max(1e-6);
    }
}

/// A mesh ready to be looked at: coloured as asked, with its BVH.
pub struct Prepared {
    /// What it was prepared from (the source's identity and the colouring).
    pub key: (u64, Coloring),
    /// The mesh with the colours.
    pub mesh: Arc<Mesh>,
    /// Its triangles' BVH (for pictures and for picking).
    pub bvh: Arc<TriangleBvh>,
    /// The field's range shown, for the legend.
    pub range: Option<(f32, f32)>,
}

/// A finished picture.
pub struct Picture {
    /// RGB pixels, row by row.
    pub rgb: Vec<u8>,
    /// Size in pixels.
    pub width: u32,
    /// Size in pixels.
    pub height: u32,
    /// Seconds it took.
    pub secs: f64,
    /// The job it answers.
    pub id: u64,
}

struct Job {
    id: u64,
    key: (u64, Coloring),
    source: Arc<Mesh>,
    camera: Camera,
    width: u32,
    height: u32,
}

/// What the render thread publishes.
#[derive(Default)]
pub struct Published {
    /// The scene last prepared.
    pub prepared: Option<Arc<Prepared>>,
    /// The latest picture.
    pub picture: Option<Picture>,
}

/// The render thread.
pub struct Renderer {
    jobs: Option<Sender<Job>>,
    thread: Option<JoinHandle<()>>,
    published: Arc<Mutex<Published>>,
    next: u64,
}

impl Renderer {
    /// Starts the thread; `repaint` is called when a picture is ready.
    pub fn start(repaint: Arc<dyn Fn() + Send + Sync>) -> Self {
        let published = Arc::new(Mutex::new(Published::default()));
        let (tx, rx) = channel();
        let thread = {
            let published = published.clone();
            std::thread::Builder::new()
                .name("sample-render".into())
                .spawn(move || serve(rx, published, repaint))
                .expect("the system can start a thread")
        };
        Self {
            jobs: Some(tx),
            thread: Some(thread),
            published,
            next: 0,
        }
    }

    /// Asks for a picture (the newest request wins); returns its id.
    pub fn request(&mut self, source: Arc<Mesh>, key: (u64, Coloring), camera: Camera, width: u32, height: u32) -> u64 {
        self.next += 1;
        if let Some(jobs) = &self.jobs {
            let _ = jobs.send(Job {
                id: self.next,
                key,
                source,
                camera,
                width: width.max(1),
                height: height.max(1),
            });
        }
        self.next
    }

    /// What the thread published.
    pub fn published(&self) -> std::sync::MutexGuard<'_, Published> {
        self.published.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(jobs: Receiver<Job>, published: Arc<Mutex<Published>>, repaint: Arc<dyn Fn() + Send + Sync>) {
    let lock = || published.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let mut prepared: Option<Arc<Prepared>> = None;
    while let Ok(mut job) = jobs.recv() {
        while let Ok(newer) = jobs.try_recv() {
            job = newer;
        }
        if prepared.as_ref().is_none_or(|p| p.key != job.key) {
            let p = Arc::new(prepare(&job.source, job.key.clone(), prepared.as_deref()));
            lock().prepared = Some(p.clone());
            prepared = Some(p);
        }
        let p = prepared.as_ref().expect("prepared above");
        let t = Instant::now();
        let image = sample_render::render(
            &p.mesh,
            &Scene {
                bvh: &p.bvh,
                texture: None,
                textured: None,
            },
            &Settings {
                width: job.width,
                height: job.height,
                camera: job.camera,
                ambient: 0.3,
                background: [38, 40, 46],
            },
        );
        lock().picture = Some(Picture {
            rgb: image.into_raw(),
            width: job.width,
            height: job.height,
            secs: t.elapsed().as_secs_f64(),
            id: job.id,
        });
        repaint();
    }
}

/// Colours the mesh and builds its BVH, or takes the BVH of `previous` when that has the same
/// geometry (a new distance field or another colouring of the same surface: the usual case).
pub fn prepare(source: &Mesh, key: (u64, Coloring), previous: Option<&Prepared>) -> Prepared {
    let mut mesh = source.clone();
    let mut range = None;
    match &key.1 {
        Coloring::Plain => {
            let _ = mesh.set_colors(None);
        }
        Coloring::VertexColors => {}
        Coloring::Field(name) => {
            if let Some(values) = source.field(name) {
                let (lo, hi) = robust_range(values);
                range = Some((lo, hi));
                let colors = values
                    .iter()
                    .map(|&v| blue_to_red((v - lo) / (hi - lo).max(1e-30)))
                    .collect();
                let _ = mesh.set_colors(Some(colors));
            }
        }
    }
    let bvh = match previous {
        Some(p) if p.mesh.positions() == mesh.positions() && p.mesh.triangles() == mesh.triangles() => p.bvh.clone(),
        _ => Arc::new(TriangleBvh::build(&mesh)),
    };
    Prepared {
        key,
        mesh: Arc::new(mesh),
        bvh,
        range,
    }
}

/// The range a field is shown over: its minimum to its 98th percentile (so a few far
/// outliers do not wash the rest out), finite values only.
pub fn robust_range(values: &[f32]) -> (f32, f32) {
    let mut finite: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return (0.0, 1.0);
    }
    let k = ((finite.len() - 1) as f32 * 0.98) as usize;
    let (_, hi, _) = finite.select_nth_unstable_by(k, f32::total_cmp);
    let hi = *hi;
    let lo = finite.iter().copied().fold(f32::INFINITY, f32::min);
    (lo, if hi > lo { hi } else { lo + 1.0 })
}

/// Blue (0) through white-ish green to red (1); values outside are clamped.
pub fn blue_to_red(t: f32) -> Vec3 {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 };
    let stops = [
        Vec3::new(0.10, 0.25, 0.85),
        Vec3::new(0.20, 0.70, 0.90),
        Vec3::new(0.55, 0.85, 0.35),
        Vec3::new(0.95, 0.75, 0.20),
        Vec3::new(0.85, 0.15, 0.10),
    ];
    let x = t * (stops.len() - 1) as f32;
    let i = (x as usize).min(stops.len() - 2);
    stops[i].lerp(stops[i + 1], x - i as f32)
}

/// The vertex under a point of the picture: the hit triangle's corner closest to the hit.
pub fn pick(prepared: &Prepared, camera: &Camera, x: f32, y: f32, width: u32, height: u32) -> Option<u32> {
    let dir = camera.ray(x, y, width, height);
    let (t, prim) = prepared.bvh.closest_hit(camera.eye, dir, 0.0, f32::INFINITY)?;
    let hit = camera.eye + dir * t;
    let face = prepared.bvh.mesh_face(prim) as usize;
    let tri = prepared.mesh.triangles()[face];
    let positions = prepared.mesh.positions();
    tri.into_iter().min_by(|&a, &b| {
        let da = positions[a as usize].distance_squared(hit);
        let db = positions[b as usize].distance_squared(hit);
        da.total_cmp(&db)
    })
}

/// Whether a point is seen from the eye (nothing of the mesh in front of it).
pub fn visible(prepared: &Prepared, camera: &Camera, p: Vec3) -> bool {
    let d = p - camera.eye;
    let len = d.length();
    if len == 0.0 {
        return true;
    }
    match prepared.bvh.closest_hit(camera.eye, d / len, 0.0, len) {
        Some((t, _)) => t > len * (1.0 - 1e-3) - prepared.mesh.diagonal() * 1e-3,
        None => true,
    }
}
