//! The inspector of a `similar` node: the picked (query) vertex's heightmap as an image and
//! its 25 region-descriptor magnitudes as bars, and the histogram of every vertex's feature
//! distance to it with tau as a line that can be dragged, beside the match count.

use egui::{Color32, Pos2, Rect, RichText, Sense, Stroke, Ui, Vec2};
use sample_descriptor::heightmap::{Grid, LocalFrame, MISS, heightmap};
use sample_engine::{Value, downcast};
use sample_nodes::{FramesValue, Matches, MeshValue, MomentsValue};

use crate::view3d::blue_to_red;

/// One vertex's heightmap at a level of the field, in eps units, or `None` where the vertex
/// has no frame.
pub fn vertex_heightmap(field: &FramesValue, level: usize, v: usize) -> Option<(Grid, Vec<f32>)> {
    if v >= field.mesh.vertex_count() {
        return None;
    }
    let level = field.levels.get(level)?;
    let grid = Grid::new(field.resolution);
    let frame = LocalFrame::of_vertex(&level.frames, field.mesh.positions(), v, level.eps)?;
    let mut out = vec![0.0; grid.cells()];
    heightmap(&field.bvh, &grid, &frame, true, &mut out);
    Some((grid, out))
}

/// The heightmap as an image: heights from -MISS (blue) to +MISS (red), grey outside the disc.
pub fn heightmap_image(grid: &Grid, heights: &[f32]) -> egui::ColorImage {
    let n = grid.resolution();
    let mut pixels = Vec::with_capacity(n * n);
    // Grid rows run along +v; images run down: flip so up is +v.
    for row in (0..n).rev() {
        for col in 0..n {
            let k = row * n + col;
            pixels.push(if grid.in_disc(k) {
                let c = blue_to_red((heights[k] + MISS) / (2.0 * MISS));
                Color32::from_rgb((c.x * 255.0) as u8, (c.y * 255.0) as u8, (c.z * 255.0) as u8)
            } else {
                Color32::from_gray(60)
            });
        }
    }
    egui::ColorImage::new([n, n], pixels)
}

/// Bars of the 25 magnitudes, labelled by (n, m) on hover.
pub fn moment_bars(ui: &mut Ui, values: &[f32]) {
    let size = Vec2::new(ui.available_width().clamp(200.0, 360.0), 90.0);
    let (rect, response) = ui.allocate_exact_size(size, Sense::hover());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_gray(30));
    let max = values.iter().copied().fold(1e-12f32, f32::max);
    let w = rect.width() / values.len().max(1) as f32;
    let orders = sample_descriptor::zernike::orders();
    for (k, &v) in values.iter().enumerate() {
        let h = (v / max).clamp(0.0, 1.0) * (rect.height() - 4.0);
        let x = rect.left() + k as f32 * w;
        let bar = Rect::from_min_max(
            Pos2::new(x + 1.0, rect.bottom() - h),
            Pos2::new(x + w - 1.0, rect.bottom()),
        );
        let (n, _) = orders[k.min(orders.len() - 1)];
        let c = blue_to_red(n as f32 / 8.0);
        painter.rect_filled(
            bar,
            0.0,
            Color32::from_rgb((c.x * 255.0) as u8, (c.y * 255.0) as u8, (c.z * 255.0) as u8),
        );
    }
    if let Some(p) = response.hover_pos() {
        let k = (((p.x - rect.left()) / w) as usize).min(values.len().saturating_sub(1));
        if let (Some(v), Some((n, m))) = (values.get(k), orders.get(k)) {
            response.on_hover_text(format!("moment {k}: n = {n}, m = {m}, |A| = {v:.4}"));
        }
    }
}

/// A histogram of distances, drawn with tau as a vertical line.
pub struct Histogram {
    /// Bin counts.
    pub bins: Vec<u32>,
    /// The range the bins cover.
    pub max: f32,
}

impl Histogram {
    /// Bins finite distances over [0, their 99th percentile], excluding the query itself.
    pub fn new(distances: &[f32], bins: usize) -> Self {
        let mut finite: Vec<f32> = distances.iter().copied().filter(|d| d.is_finite()).collect();
        let max = if finite.is_empty() {
            1.0
        } else {
            let k = ((finite.len() - 1) as f32 * 0.99) as usize;
            *finite.select_nth_unstable_by(k, f32::total_cmp).1
        }
        .max(1e-12);
        let mut counts = vec![0u32; bins.max(1)];
        for d in finite {
            let b = ((d / max) * counts.len() as f32) as usize;
            if b < counts.len() {
                counts[b] += 1;
            }
        }
        Self { bins: counts, max }
    }

    /// Draws it with a line at `tau`; a drag on it moves the line. Returns the new tau while
    /// dragging and `true` once the drag ends.
    pub fn show(&self, ui: &mut Ui, tau: f32) -> (Option<f32>, bool) {
        let size = Vec2::new(ui.available_width().clamp(200.0, 360.0), 110.0);
        let (rect, response) = ui.allocate_exact_size(size, Sense::click_and_drag());
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 2.0, Color32::from_gray(30));
        // Heights on a log scale: the near tail (the interesting part) is a few vertices.
        let top = self.bins.iter().map(|&c| ((c + 1) as f32).ln()).fold(1e-6, f32::max);
        let w = rect.width() / self.bins.len() as f32;
        for (k, &c) in self.bins.iter().enumerate() {
            if c == 0 {
                continue;
            }
            let h = ((c + 1) as f32).ln() / top * (rect.height() - 4.0);
            let x = rect.left() + k as f32 * w;
            painter.rect_filled(
                Rect::from_min_max(Pos2::new(x, rect.bottom() - h), Pos2::new(x + w, rect.bottom())),
                0.0,
                Color32::from_rgb(110, 150, 210),
            );
        }
        let x_of = |t: f32| rect.left() + (t / self.max).clamp(0.0, 1.0) * rect.width();
        let mut dragged = None;
        if let Some(p) = response.interact_pointer_pos()
            && (response.dragged() || response.clicked())
        {
            dragged = Some(((p.x - rect.left()) / rect.width()).clamp(0.0, 1.0) * self.max);
        }
        let shown = dragged.unwrap_or(tau);
        let x = x_of(shown);
        let off_scale = shown > self.max;
        painter.line_segment(
            [Pos2::new(x, rect.top()), Pos2::new(x, rect.bottom())],
            Stroke::new(
                2.0,
                if off_scale {
                    Color32::GRAY
                } else {
                    Color32::from_rgb(255, 120, 90)
                },
            ),
        );
        let ended = response.drag_stopped() || response.clicked();
        (dragged, ended)
    }
}

/// The inspector panel, owning what it keeps between frames: the query's heightmap texture
/// (rebuilt when the query, the field or the level changes), the histogram of distances, and
/// tau while it is being dragged.
#[derive(Default)]
pub struct InspectorPanel {
    inspected: Option<(u32, u128, usize, egui::TextureHandle)>,
    histogram: Option<(u128, Histogram)>,
    /// tau while a drag is under way (evaluated as an override, written when the drag ends).
    pub tau_preview: Option<f32>,
}

/// What the inspector shows: a `similar` node's query and the values around it.
pub struct Inspected {
    /// The query vertex.
    pub query: u32,
    /// The node's `matches` output.
    pub matches: Option<Value>,
    /// What its `heightmaps` input holds (a `FramesValue`).
    pub frames: Option<Value>,
    /// What its `descriptors` input holds (a `MomentsValue`).
    pub descriptors: Option<Value>,
    /// Its `distances` output (a mesh with the `distance` field).
    pub distances: Option<Value>,
    /// Its `threshold` parameter.
    pub tau: f32,
    /// Its `k` parameter.
    pub k: i64,
}

impl InspectorPanel {
    /// The heightmap, the descriptor's bars and the distance histogram; returns the tau to set
    /// when a drag of the tau line ends.
    pub fn ui(&mut self, ui: &mut Ui, x: &Inspected) -> Option<f32> {
        // The scale the query chose (or the only one), from the matches when evaluated.
        let query = x.query;
        let chosen = x.matches.as_ref().and_then(|v| downcast::<Matches>(v));
        let level = chosen.map_or(0, |m| m.level as usize);
        if let Some(m) = chosen {
            let tau = if m.tau.is_finite() {
                format!("{:.4}", m.tau)
            } else {
                "none".into()
            };
            ui.label(format!(
                "scale: eps = {:.4} (level {} of the field), tau = {tau}, {} matches",
                m.eps,
                m.level,
                m.matches.len()
            ));
        }
        ui.horizontal_top(|ui| {
            // The heightmap of the query vertex.
            ui.vertical(|ui| {
                ui.label("heightmap");
                let field = x
                    .frames
                    .as_ref()
                    .and_then(|v| Some((downcast::<FramesValue>(v)?, v.fingerprint().0)));
                match field {
                    Some((field, fp)) => {
                        if self
                            .inspected
                            .as_ref()
                            .is_none_or(|(q, f, l, _)| *q != query || *f != fp || *l != level)
                        {
                            self.inspected = vertex_heightmap(field, level, query as usize).map(|(grid, h)| {
                                let image = heightmap_image(&grid, &h);
                                let t = ui.ctx().load_texture("heightmap", image, egui::TextureOptions::NEAREST);
                                (query, fp, level, t)
                            });
                        }
                        match &self.inspected {
                            Some((_, _, _, t)) => {
                                ui.image((t.id(), Vec2::splat(128.0)));
                            }
                            None => {
                                ui.label("no frame at this vertex");
                            }
                        }
                    }
                    None => {
                        ui.label(RichText::new("not evaluated").weak());
                    }
                }
            });
            ui.vertical(|ui| {
                ui.label("region descriptor (25 Zernike magnitudes)");
                let moments = x
                    .descriptors
                    .as_ref()
                    .and_then(|v| downcast::<MomentsValue>(v))
                    .and_then(|m| m.levels.get(level)?.values.get(query as usize).copied());
                match moments {
                    Some(m) => moment_bars(ui, &m),
                    None => {
                        ui.label(RichText::new("not evaluated").weak());
                    }
                }
            });
        });
        // Distances and tau.
        ui.label("feature distance to the query (log counts); drag to set tau");
        let distances = x
            .distances
            .as_ref()
            .and_then(|v| Some((downcast::<MeshValue>(v)?.mesh.clone(), v.fingerprint().0)));
        let Some((mesh, fp)) = distances else {
            ui.label(RichText::new("not evaluated").weak());
            return None;
        };
        let d = mesh.field("distance")?;
        if self.histogram.as_ref().is_none_or(|(f, _)| *f != fp) {
            self.histogram = Some((fp, Histogram::new(d, 80)));
        }
        let tau = x.tau;
        let shown_tau = self.tau_preview.unwrap_or(tau);
        let (hist, max) = {
            let (_, h) = self.histogram.as_ref().expect("set above");
            (h, h.max)
        };
        let (dragged, ended) = hist.show(ui, shown_tau);
        if let Some(t) = dragged {
            self.tau_preview = Some(t);
        }
        let set = if ended { self.tau_preview.take() } else { None };
        let matches = chosen.map(|m| m.matches.len());
        let below = d.iter().filter(|&&v| v <= shown_tau).count();
        let k = x.k;
        ui.label(format!(
            "tau = {}  ·  {} matches (k = {k})  ·  {below} vertices within tau  ·  axis 0 … {max:.3}",
            if shown_tau > 1e29 {
                "∞".to_owned()
            } else {
                format!("{shown_tau:.4}")
            },
            matches.map_or("…".to_owned(), |m| m.to_string()),
        ));
        set
    }
}
