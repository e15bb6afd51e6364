//! The visual node editor, `sample edit`: the graph document of `sample-graph-edit` drawn by
//! egui-snarl, evaluated live by the engine on the graph's disk cache, with a 3D view that
//! picks query vertices and an inspector for tuning tau. The only crate that depends on egui:
//! the engine and the nodes stay free of it.
//!
//! - [`app`]: the window's layout and the [`Editor`] state a frame draws;
//! - [`canvas`]: the node canvas, every gesture an edit checked by the engine;
//! - [`worker`]: evaluation on a thread of its own, cancelled by newer edits;
//! - [`view3d`]: the orbit camera, CPU pictures on their own thread, picking;
//! - [`inspector`]: heightmap image, Zernike bars, the distance histogram.

pub mod app;
pub mod canvas;
pub mod inspector;
pub mod view3d;
pub mod worker;

use std::path::PathBuf;
use std::time::{Duration, Instant};

pub use app::{Editor, Options};

/// What the window does besides being used.
#[derive(Clone, Debug, Default)]
pub struct Run {
    /// Once the graph is evaluated and the 3D view has a full picture, write the window to
    /// this PNG and close.
    pub screenshot: Option<PathBuf>,
    /// Close after this long (a smoke test under Xvfb).
    pub exit_after: Option<Duration>,
    /// Pan the canvas every frame for this many frames, then print the frame rate and close.
    pub measure_pan: Option<u32>,
    /// While measuring, also turn the 3D view every frame (coarse pictures all along).
    pub measure_orbit: bool,
}

struct Window {
    editor: Editor,
    run: Run,
    started: Instant,
    screenshot_asked: bool,
    settled_frames: u32,
    pan: Option<(u32, Instant, Vec<f32>, Instant)>,
    /// When the pan measurement ended (the 3D view's is reported once it rests).
    panned: Option<Instant>,
}

impl eframe::App for Window {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let ctx = &ui.ctx().clone();
        self.editor.ui(ui);
        if let Some(limit) = self.run.exit_after {
            match limit.checked_sub(self.started.elapsed()) {
                Some(left) => ctx.request_repaint_after(left),
                None => ctx.send_viewport_cmd(egui::ViewportCommand::Close),
            }
        }
        if let Some(path) = self.run.screenshot.clone() {
            self.screenshot(ctx, &path);
        }
        if let Some(frames) = self.run.measure_pan
            && self.editor.is_idle()
        {
            self.measure_pan(ctx, frames);
        }
    }

    fn raw_input_hook(&mut self, _ctx: &egui::Context, raw: &mut egui::RawInput) {
        // The pan measurement drags the canvas background with the primary button.
        if let Some((done, _, _, _)) = &self.pan {
            let y = 300.0;
            let x = 200.0 + (*done % 100) as f32 * 3.0;
            if *done % 100 == 0 {
                raw.events.push(egui::Event::PointerButton {
                    pos: egui::pos2(x, y),
                    button: egui::PointerButton::Primary,
                    pressed: false,
                    modifiers: Default::default(),
                });
                raw.events.push(egui::Event::PointerMoved(egui::pos2(x, y)));
                raw.events.push(egui::Event::PointerButton {
                    pos: egui::pos2(x, y),
                    button: egui::PointerButton::Primary,
                    pressed: true,
                    modifiers: Default::default(),
                });
            } else {
                raw.events.push(egui::Event::PointerMoved(egui::pos2(x, y)));
            }
        }
    }
}

impl Window {
    fn screenshot(&mut self, ctx: &egui::Context, path: &std::path::Path) {
        let shot = ctx.input(|i| {
            i.events.iter().find_map(|e| match e {
                egui::Event::Screenshot { image, .. } => Some(image.clone()),
                _ => None,
            })
        });
        if let Some(image) = shot {
            let [w, h] = image.size;
            let rgba: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_array()).collect();
            let result = image::RgbaImage::from_raw(w as u32, h as u32, rgba)
                .ok_or_else(|| "the screenshot has the wrong size".to_owned())
                .and_then(|img| {
                    let mut png = Vec::new();
                    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
                        .map_err(|e| e.to_string())?;
                    sample_mesh_io::write_atomically(path, &png).map_err(|e| e.to_string())
                });
            match result {
                Ok(()) => eprintln!("wrote {} ({w}x{h})", path.display()),
                Err(e) => eprintln!("{}: cannot write the screenshot: {e}", path.display()),
            }
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            return;
        }
        if self.editor.is_idle() && self.editor.view_settled() {
            self.settled_frames += 1;
        } else {
            self.settled_frames = 0;
        }
        ctx.request_repaint_after(Duration::from_millis(50));
        if !self.screenshot_asked && self.settled_frames > 10 {
            self.screenshot_asked = true;
            ctx.send_viewport_cmd(egui::ViewportCommand::Screenshot(Default::default()));
        }
    }

    fn measure_pan(&mut self, ctx: &egui::Context, frames: u32) {
        ctx.request_repaint();
        let now = Instant::now();
        if let Some(since) = self.panned {
            // Then the 3D view's pictures, once the one of the resting camera is shown.
            if self.editor.view_settled() || since.elapsed() > Duration::from_secs(30) {
                let mut by_width: std::collections::BTreeMap<u32, Vec<f64>> = Default::default();
                for &(w, secs) in self.editor.pictures() {
                    by_width.entry(w).or_default().push(secs);
                }
                let (verts, faces) = self.editor.viewed_size().unwrap_or((0, 0));
                let groups: Vec<String> = by_width
                    .into_iter()
                    .map(|(w, mut v)| {
                        v.sort_by(f64::total_cmp);
                        format!("{} at {w} px wide, median {:.1} ms", v.len(), v[v.len() / 2] * 1000.0)
                    })
                    .collect();
                println!(
                    "3D view ({verts} vertices, {faces} faces) pictures: {}",
                    groups.join("; ")
                );
                self.run.measure_pan = None;
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
            return;
        }
        let (done, start, gaps, last) = self.pan.get_or_insert((0, now, Vec::new(), now));
        if *done > 0 {
            gaps.push(now.duration_since(*last).as_secs_f32());
        }
        *last = now;
        *done += 1;
        if self.run.measure_orbit {
            self.editor.nudge_view();
        }
        if *done == frames + 1 {
            let secs = start.elapsed().as_secs_f32();
            gaps.sort_by(f32::total_cmp);
            let p = |q: f32| gaps[((gaps.len() - 1) as f32 * q) as usize] * 1000.0;
            println!(
                "panned {} frames in {secs:.2} s: {:.1} fps; frame interval median {:.1} ms, p90 {:.1} ms, max {:.1} ms; UI build median {:.2} ms",
                gaps.len(),
                gaps.len() as f32 / secs,
                p(0.5),
                p(0.9),
                p(1.0),
                self.editor.frame_secs().unwrap_or(0.0) * 1000.0
            );
            self.panned = Some(now);
        }
    }
}

/// Why the editor could not open its graph, save it, or open its window.
#[derive(Debug, thiserror::Error)]
pub enum EditorError {
    /// The graph file could not be read (its place and problem).
    #[error(transparent)]
    Graph(#[from] sample_graph_file::FileError),
    /// The graph file could not be written.
    #[error("{}: cannot save: {source}", path.display())]
    Save {
        /// The graph file.
        path: std::path::PathBuf,
        /// What the write said.
        #[source]
        source: sample_mesh_io::SaveError,
    },
    /// The window system refused (no display, say).
    #[error("cannot open the editor's window: {0}")]
    Window(String),
}

/// Opens the editor's window and runs until it closes.
pub fn run(options: Options, run: Run) -> Result<(), EditorError> {
    let title = format!("sample edit — {}", options.graph.display());
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title(title)
            .with_inner_size([1440.0, 860.0]),
        renderer: eframe::Renderer::Glow,
        ..Default::default()
    };
    eframe::run_native(
        "sample edit",
        native,
        Box::new(|cc| {
            let editor = Editor::open(&options, &cc.egui_ctx)?;
            Ok(Box::new(Window {
                editor,
                run,
                started: Instant::now(),
                screenshot_asked: false,
                settled_frames: 0,
                pan: None,
                panned: None,
            }))
        }),
    )
    .map_err(|e| EditorError::Window(e.to_string()))
}

#[cfg(test)]
mod tests;
