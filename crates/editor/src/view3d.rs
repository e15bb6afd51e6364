//! The 3D view: an orbit camera over a mesh output, pictures traced on the CPU by
//! `sample-render` on a thread of their own (coarse while the camera moves, full size when it
//! rests, so the UI never waits for a picture), vertices coloured by a per-vertex field from
//! blue (low) to red (high), and picking by a ray through the same BVH.

use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use egui::{Color32, Pos2, RichText, Sense, Stroke, Vec2};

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
        let c = Camera::fit(mesh, Preset::Front, glam::Vec3::Y, 35.0);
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

/// The 3D view panel, owning what it shows and how: the source (a node's mesh output), the
/// colouring, the orbit camera, the newest picture and the one asked for, and the time each
/// picture took.
#[derive(Default)]
pub struct ViewPanel {
    /// The node and output index shown.
    pub source: Option<(String, usize)>,
    /// The colouring chosen, when one was.
    pub coloring: Option<Coloring>,
    orbit: Option<Orbit>,
    texture: Option<egui::TextureHandle>,
    /// The id of the picture shown.
    shown: u64,
    /// The last picture asked for: its id, then what it shows.
    requested: Option<(u64, Shot)>,
    last_motion: Option<Instant>,
    /// The pictures shown, newest last (at most 4096): (width in pixels, seconds to trace).
    pictures: Vec<(u32, f64)>,
}

/// What a picture of the 3D view shows: the mesh (by fingerprint), its colouring, the size in
/// pixels and the camera.
#[derive(Clone, PartialEq)]
struct Shot {
    mesh: u64,
    coloring: Coloring,
    size: [u32; 2],
    camera: Camera,
}

/// The vertices marked on the view: a query's matches (ranked) and the query itself.
pub struct Marks {
    /// Match centres, best first.
    pub matches: Vec<u32>,
    /// The query vertex.
    pub query: Option<u32>,
}

/// What a click on the view did.
pub enum ViewEvent {
    /// The vertex under the pointer.
    Picked(u32),
    /// The click hit no surface.
    NothingUnderPointer,
}

impl ViewPanel {
    /// Whether a full-size picture of the current scene is on screen.
    pub fn settled(&self) -> bool {
        self.texture.is_some()
            && self.last_motion.is_none()
            && self.requested.as_ref().is_some_and(|(id, _)| self.shown == *id)
    }

    /// Turns the camera a little, as a drag would (for measuring).
    pub fn nudge(&mut self) {
        if let Some(o) = &mut self.orbit {
            o.rotate(3.0, 0.0);
            self.last_motion = Some(Instant::now());
        }
    }

    /// The newest pictures shown (at most 4096): (width in pixels, seconds to trace).
    pub fn pictures(&self) -> &[(u32, f64)] {
        &self.pictures
    }

    /// The menu of mesh outputs to show: (node, output, label).
    pub fn source_ui(&mut self, ui: &mut egui::Ui, sources: &[(String, usize, String)]) {
        ui.horizontal(|ui| {
            ui.label("3D view of");
            let current = self
                .source
                .as_ref()
                .and_then(|(n, k)| sources.iter().find(|s| &s.0 == n && s.1 == *k))
                .map_or("nothing".to_owned(), |s| s.2.clone());
            egui::ComboBox::from_id_salt("view-source")
                .selected_text(current)
                .show_ui(ui, |ui| {
                    for (n, k, label) in sources {
                        if ui.selectable_label(false, label).clicked() {
                            self.source = Some((n.clone(), *k));
                            self.coloring = None;
                        }
                    }
                });
        });
    }

    /// The view of `mesh` (fingerprint `fp`) with its marks; a click reports what it picked.
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        renderer: &mut Renderer,
        mesh: Arc<Mesh>,
        fp: u64,
        marks: Option<&Marks>,
    ) -> Option<ViewEvent> {
        let coloring = self.coloring_ui(ui, &mesh);
        let width = ui.available_width().max(120.0);
        let size = Vec2::new(width, (width * 0.75).min(520.0));
        let (rect, response) = ui.allocate_exact_size(size, Sense::click_and_drag());
        let orbit = self.orbit.get_or_insert_with(|| Orbit::fit(&mesh));
        let mut moved = false;
        if response.dragged_by(egui::PointerButton::Primary) && !ui.input(|i| i.modifiers.shift) {
            let d = response.drag_delta();
            orbit.rotate(d.x, d.y);
            moved = true;
        } else if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
            || (response.dragged_by(egui::PointerButton::Primary) && ui.input(|i| i.modifiers.shift))
        {
            let d = response.drag_delta();
            orbit.pan(d.x, d.y, rect.height());
            moved = true;
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                orbit.zoom((-scroll * 0.002).exp());
                moved = true;
            }
        }
        if response.double_clicked() {
            *orbit = Orbit::fit(&mesh);
            moved = true;
        }
        let orbit = *orbit;
        let camera = orbit.camera();
        if moved {
            self.last_motion = Some(Instant::now());
        }
        let resting = self.last_motion.is_none_or(|t| t.elapsed().as_secs_f32() > 0.25);
        if resting {
            self.last_motion = None;
        } else {
            ui.ctx().request_repaint_after(std::time::Duration::from_millis(60));
        }
        // Coarse pictures while the camera moves; full size (up to 1024 wide) at rest.
        let ppp = ui.ctx().pixels_per_point();
        let full = (rect.size() * ppp).min(Vec2::new(1024.0, 768.0));
        let px = if resting { full } else { full / 3.0 };
        let px = [px.x.max(1.0) as u32, px.y.max(1.0) as u32];
        let wanted = Shot {
            mesh: fp,
            coloring: coloring.clone(),
            size: px,
            camera,
        };
        if self.requested.as_ref().is_none_or(|(_, w)| *w != wanted) {
            let id = renderer.request(mesh.clone(), (fp, coloring.clone()), camera, px[0], px[1]);
            self.requested = Some((id, wanted));
        }
        // Show the newest picture.
        let (prepared, picture) = {
            let mut p = renderer.published();
            let picture = p.picture.take();
            (p.prepared.clone(), picture)
        };
        if let Some(pic) = picture {
            let image = egui::ColorImage::from_rgb([pic.width as usize, pic.height as usize], &pic.rgb);
            match &mut self.texture {
                Some(t) => t.set(image, egui::TextureOptions::LINEAR),
                None => {
                    self.texture = Some(ui.ctx().load_texture("view3d", image, egui::TextureOptions::LINEAR));
                }
            }
            self.shown = pic.id;
            // The newest few thousand are plenty for any measurement; a long session must
            // not grow without end.
            if self.pictures.len() >= 4096 {
                self.pictures.drain(..2048);
            }
            self.pictures.push((pic.width, pic.secs));
        }
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, Color32::from_rgb(38, 40, 46));
        if let Some(t) = &self.texture {
            painter.image(
                t.id(),
                rect,
                egui::Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                Color32::WHITE,
            );
        }
        let prepared = prepared.filter(|p| p.key == (fp, coloring.clone()));
        // Matches and the query, marked where they are (hollow when hidden behind the mesh).
        if let (Some(p), Some(marks)) = (&prepared, marks) {
            let to_screen = |v: u32| {
                let pos = *p.mesh.positions().get(v as usize)?;
                let s = camera.project(pos, rect.width() as u32, rect.height() as u32)?;
                Some((rect.min + Vec2::new(s.x, s.y), visible(p, &camera, pos)))
            };
            for (rank, &v) in marks.matches.iter().enumerate() {
                if let Some((s, seen)) = to_screen(v) {
                    let c = Color32::from_rgb(255, 230, 60);
                    if seen {
                        painter.circle_filled(s, 4.0, c);
                    } else {
                        painter.circle_stroke(s, 4.0, Stroke::new(1.0, c));
                    }
                    painter.text(
                        s + Vec2::new(5.0, -5.0),
                        egui::Align2::LEFT_BOTTOM,
                        format!("{}", rank + 1),
                        egui::FontId::proportional(10.0),
                        c,
                    );
                }
            }
            if let Some((s, _)) = marks.query.and_then(to_screen) {
                painter.circle_stroke(s, 7.0, Stroke::new(2.5, Color32::from_rgb(255, 60, 200)));
            }
        }
        // A click (not a drag) picks the vertex and makes it the query.
        let mut event = None;
        if response.clicked()
            && let (Some(p), Some(pos)) = (&prepared, response.interact_pointer_pos())
        {
            let local = pos - rect.min;
            event = Some(
                match pick(p, &camera, local.x, local.y, rect.width() as u32, rect.height() as u32) {
                    Some(v) => ViewEvent::Picked(v),
                    None => ViewEvent::NothingUnderPointer,
                },
            );
        }
        ui.horizontal(|ui| {
            ui.label(
                RichText::new(format!(
                    "{} vertices, {} faces · picture {:.0} ms · drag: orbit, shift/right-drag: pan, scroll: zoom, click: pick, double-click: fit",
                    mesh.vertex_count(),
                    mesh.triangle_count(),
                    self.pictures.last().map_or(0.0, |p| p.1 * 1000.0)
                ))
                .small()
                .weak(),
            );
        });
        if let Some((lo, hi)) = prepared.and_then(|p| p.range) {
            ui.label(RichText::new(format!("blue {lo:.3} … red {hi:.3}")).small());
        }
        event
    }

    fn coloring_ui(&mut self, ui: &mut egui::Ui, mesh: &Mesh) -> Coloring {
        let mut options = vec![Coloring::Plain];
        if mesh.colors().is_some() {
            options.push(Coloring::VertexColors);
        }
        options.extend(mesh.fields().keys().map(|k| Coloring::Field(k.clone())));
        let default = options
            .iter()
            .find(|c| matches!(c, Coloring::Field(f) if f == "distance"))
            .or_else(|| options.iter().find(|c| **c == Coloring::VertexColors))
            .or_else(|| options.iter().find(|c| matches!(c, Coloring::Field(_))))
            .unwrap_or(&Coloring::Plain)
            .clone();
        let mut current = self.coloring.clone().filter(|c| options.contains(c)).unwrap_or(default);
        ui.horizontal(|ui| {
            ui.label("coloured by");
            egui::ComboBox::from_id_salt("view-coloring")
                .selected_text(current.label())
                .show_ui(ui, |ui| {
                    for c in &options {
                        ui.selectable_value(&mut current, c.clone(), c.label());
                    }
                });
        });
        self.coloring = Some(current.clone());
        current
    }
}
