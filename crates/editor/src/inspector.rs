//! The inspector of a `similar` node: the picked (query) vertex's heightmap as an image and
//! its 25 region-descriptor magnitudes as bars, and the histogram of every vertex's feature
//! distance to it with tau as a line that can be dragged, beside the match count.

use egui::{Color32, Pos2, Rect, Sense, Stroke, Ui, Vec2};
use sample_descriptor::heightmap::{Grid, LocalFrame, MISS, heightmap};
use sample_nodes::FramesValue;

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
