//! The editor's window: a menu bar (save, undo, redo, copy, paste, delete, add), the node
//! canvas in the middle, the 3D view and the inspector on the right, a status bar below.
//! The document is evaluated whenever its text (or a value being dragged) changes; the
//! worker and the render thread do the heavy work, so a frame only draws.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use egui::emath::TSTransform;
use egui::{Color32, Id, Pos2, RichText};
use egui_snarl::Snarl;
use egui_snarl::ui::{SnarlStyle, SnarlWidget};
use sample_engine::{ParamValue, Status, Value, downcast};
use sample_graph_edit::{Clipboard, Document};
use sample_nodes::{Groups, Matches, MeshValue};
use sample_nodes::{port_type, similar_names};

use crate::canvas::{self, NodeStatus, NodeView, PinRects, Viewer};
use crate::inspector::{Inspected, InspectorPanel};
use crate::view3d::{Coloring, Marks, Renderer, ViewEvent, ViewPanel};
use crate::worker::{Outcome, Request, Worker};

/// How the editor starts.
#[derive(Clone, Debug, Default)]
pub struct Options {
    /// The graph file (created on the first save when it does not exist).
    pub graph: PathBuf,
    /// The disk cache (`None`: in memory only).
    pub cache_dir: Option<PathBuf>,
    /// Recompute and compare every cache hit.
    pub verify: bool,
}

/// The canvas widget's id (selection lives in egui memory under it).
pub const CANVAS: &str = "sample-canvas";

/// The editor, as a state the window (or a test harness) draws every frame.
pub struct Editor {
    /// The document edited.
    pub doc: Document,
    snarl: Snarl<NodeView>,
    worker: Worker,
    renderer: Renderer,
    /// The graph (nodes) and overrides last sent for evaluation.
    submitted: Option<(Vec<sample_engine::NodeSpec>, Vec<String>)>,
    /// Each node's status.
    pub status: BTreeMap<String, NodeStatus>,
    /// The last refusal, error or notice, for the status bar.
    pub message: Option<String>,
    search: String,
    add_open: bool,
    clipboard: Option<Clipboard>,
    transform: TSTransform,
    /// Where each pin was drawn in the last frame (canvas coordinates).
    pub pins: PinRects,
    /// Where each node was drawn in the last frame, in canvas coordinates.
    pub node_rects: HashMap<String, egui::Rect>,
    view: ViewPanel,
    /// Whether the 3D view had no mesh to show at its last frame.
    view_empty: bool,
    /// Fit the graph into the canvas on the next frame.
    fit_view: bool,
    /// The node last clicked: what copy and delete act on when nothing is selected.
    clicked: Option<String>,
    /// The inspector, with tau while it is being dragged (evaluated, not yet in the document).
    inspector: InspectorPanel,
    outcome: Option<Arc<Outcome>>,
    frame_secs: VecDeque<f32>,
    /// The group of the `repeats` node shown by itself in the 3D view (its index, largest
    /// first), if one is.
    pub viewed_group: Option<usize>,
}

impl Editor {
    /// Opens a graph file (or starts an empty one where none exists yet).
    pub fn open(options: &Options, ctx: &egui::Context) -> Result<Self, crate::EditorError> {
        let registry = sample_nodes::registry();
        let mut doc = if options.graph.exists() {
            let file = sample_graph_file::read(&options.graph)?;
            Document::from_file(file, registry.clone())
        } else {
            Document::new(&options.graph, registry.clone())
        };
        let repaint: Arc<dyn Fn() + Send + Sync> = {
            let ctx = ctx.clone();
            Arc::new(move || ctx.request_repaint())
        };
        let worker = Worker::start(registry, options.cache_dir.as_deref(), options.verify, repaint.clone());
        doc.place_unplaced();
        let snarl = canvas::rebuild(&doc);
        Ok(Self {
            doc,
            snarl,
            worker,
            renderer: Renderer::start(repaint),
            submitted: None,
            status: BTreeMap::new(),
            message: None,
            search: String::new(),
            add_open: false,
            clipboard: None,
            transform: TSTransform::IDENTITY,
            pins: Arc::new(Mutex::new(Default::default())),
            node_rects: HashMap::new(),
            view: ViewPanel::default(),
            view_empty: true,
            fit_view: true,
            clicked: None,
            inspector: InspectorPanel::default(),
            outcome: None,
            frame_secs: VecDeque::new(),
            viewed_group: None,
        })
    }

    /// The canvas-to-screen transform of the last frame.
    pub fn transform(&self) -> TSTransform {
        self.transform
    }

    /// Whether the latest edit has been evaluated and its outcome taken into the statuses.
    pub fn is_idle(&self) -> bool {
        self.submitted.is_some()
            && self.worker.is_idle()
            && self
                .outcome
                .as_ref()
                .is_some_and(|o| o.generation == self.worker.generation())
    }

    /// The latest finished evaluation.
    pub fn outcome(&self) -> Option<&Arc<Outcome>> {
        self.outcome.as_ref()
    }

    /// Whether the 3D view shows a full-size picture of the current scene, or has no mesh to
    /// show from the latest evaluation (a picture requested before that evaluation took the
    /// mesh away is never delivered: waiting for it would wait for ever).
    pub fn view_settled(&self) -> bool {
        let polled = self
            .outcome
            .as_ref()
            .is_some_and(|o| o.generation == self.worker.generation());
        self.view.settled() || (polled && self.view_empty)
    }

    /// Turns the 3D view's camera a little, as a drag would (for measuring).
    pub fn nudge_view(&mut self) {
        self.view.nudge();
    }

    /// The newest pictures the 3D view showed (at most 4096): (width in pixels, seconds to trace).
    pub fn pictures(&self) -> &[(u32, f64)] {
        self.view.pictures()
    }

    /// The mesh the 3D view shows: (vertices, faces).
    pub fn viewed_size(&self) -> Option<(usize, usize)> {
        let (n, k) = self.view.source.as_ref()?;
        let m = downcast::<MeshValue>(self.value(n, *k)?)?;
        Some((m.mesh.vertex_count(), m.mesh.triangle_count()))
    }

    /// Median seconds the last frames took to build.
    pub fn frame_secs(&self) -> Option<f32> {
        let mut v: Vec<f32> = self.frame_secs.iter().copied().collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f32::total_cmp);
        Some(v[v.len() / 2])
    }

    /// Writes the document through a temporary file renamed into place.
    pub fn save(&mut self) -> Result<(), crate::EditorError> {
        let text = self.doc.text();
        sample_mesh_io::write_atomically(self.doc.path(), text.as_bytes()).map_err(|source| {
            crate::EditorError::Save {
                path: self.doc.path().to_owned(),
                source,
            }
        })?;
        self.doc.mark_saved();
        self.message = Some(format!("saved {}", self.doc.path().display()));
        Ok(())
    }

    fn edited(&mut self) {
        self.snarl = canvas::rebuild(&self.doc);
    }

    /// Undoes the last edit.
    pub fn undo(&mut self) {
        if self.doc.undo() {
            self.edited();
        }
    }

    /// Redoes the last undone edit.
    pub fn redo(&mut self) {
        if self.doc.redo() {
            self.edited();
        }
    }

    /// The nodes selected on the canvas (shift-click, shift-drag), or else the one last
    /// clicked.
    fn selected(&self, ctx: &egui::Context) -> Vec<String> {
        let selected: Vec<String> = egui_snarl::ui::get_selected_nodes(Id::new(CANVAS), ctx)
            .into_iter()
            .filter_map(|n| self.snarl.get_node(n).map(|v| v.id.clone()))
            .collect();
        if selected.is_empty() {
            self.clicked
                .iter()
                .filter(|id| self.doc.node(id).is_some())
                .cloned()
                .collect()
        } else {
            selected
        }
    }

    /// Copies the selected nodes.
    pub fn copy(&mut self, ctx: &egui::Context) {
        let ids = self.selected(ctx);
        if ids.is_empty() {
            return;
        }
        let refs: Vec<&str> = ids.iter().map(String::as_str).collect();
        self.clipboard = Some(self.doc.copy(&refs));
        self.message = Some(format!("copied {}", ids.join(", ")));
    }

    /// Pastes what was copied, beside the originals.
    pub fn paste(&mut self) {
        let Some(clip) = self.clipboard.clone() else { return };
        match self.doc.paste(&clip, (40.0, 40.0)) {
            Ok(ids) => {
                self.message = Some(format!("pasted {}", ids.join(", ")));
                self.edited();
            }
            Err(e) => self.message = Some(e.to_string()),
        }
    }

    fn delete_selected(&mut self, ctx: &egui::Context) {
        let ids = self.selected(ctx);
        for id in &ids {
            if let Err(e) = self.doc.remove_node(id) {
                self.message = Some(e.to_string());
            }
        }
        if !ids.is_empty() {
            self.edited();
        }
    }

    /// Adds a node of a kind at a canvas position; returns its id.
    pub fn add(&mut self, kind: &str, at: Pos2) -> Result<String, sample_graph_edit::EditError> {
        let id = self.doc.add_node(kind, (at.x, at.y))?;
        self.edited();
        Ok(id)
    }

    /// The first `similar` node: the one the 3D view, the picking and the inspector drive.
    pub fn similar_node(&self) -> Option<String> {
        self.doc
            .nodes()
            .iter()
            .find(|n| n.kind == similar_names::KIND)
            .map(|n| n.id.clone())
    }

    pub(crate) fn value(&self, node: &str, output: usize) -> Option<&Value> {
        self.outcome.as_ref()?.values.get(node)?.get(output)
    }

    fn input_value(&self, node: &str, port: &str) -> Option<&Value> {
        let r = self.doc.node(node)?.inputs.get(port)?;
        self.value(&r.node, self.doc.source_output(r)?)
    }

    fn param(&self, node: &str, name: &str) -> Option<ParamValue> {
        let n = self.doc.node(node)?;
        n.params.get(name).cloned().or_else(|| {
            let kind = self.doc.registry().get(&n.kind)?;
            kind.param(name).map(|p| p.default.clone())
        })
    }

    /// Sends the document for evaluation when its graph (or a dragged value) changed; moving
    /// nodes changes neither.
    fn evaluate_if_changed(&mut self) {
        let mut sets = Vec::new();
        if let (Some(tau), Some(similar)) = (self.inspector.tau_preview, self.similar_node()) {
            sets.push(format!("{similar}.{}={tau:e}", similar_names::THRESHOLD));
        }
        let unchanged = self
            .submitted
            .as_ref()
            .is_some_and(|(nodes, s)| nodes.as_slice() == self.doc.nodes() && *s == sets);
        if !unchanged {
            self.worker.submit(Request {
                path: self.doc.path().to_owned(),
                text: self.doc.text(),
                sets: sets.clone(),
            });
            self.submitted = Some((self.doc.nodes().to_vec(), sets));
        }
    }

    /// Reads the worker's state into the node statuses.
    fn poll(&mut self) {
        let (outcome, running, progress) = {
            let s = self.worker.shared();
            (s.outcome.clone(), s.running, s.progress.clone())
        };
        if let Some(o) = outcome
            && self.outcome.as_ref().is_none_or(|old| old.generation != o.generation)
        {
            self.status.clear();
            for e in &o.log {
                let st = match e.status {
                    Status::Failed => NodeStatus::Failed(e.error.clone().unwrap_or_default()),
                    Status::Skipped => {
                        NodeStatus::Failed(format!("skipped: {}", e.error.as_deref().unwrap_or_default()))
                    }
                    Status::Cancelled => NodeStatus::Cancelled,
                    other => NodeStatus::Done(other.name(), e.secs),
                };
                self.status.insert(e.node.clone(), st);
            }
            if let Some(e) = o.errors.first() {
                self.message = Some(e.clone());
            }
            self.outcome = Some(o);
        }
        if running.is_some() {
            for (node, (f, start)) in progress {
                if f < 1.0 {
                    self.status
                        .insert(node, NodeStatus::Computing(f, start.elapsed().as_secs_f64()));
                }
            }
        }
    }

    /// Draws one frame.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let start = Instant::now();
        let ctx = ui.ctx().clone();
        let ctx = &ctx;
        self.poll();
        self.shortcuts(ctx);
        self.menu_bar(ui);
        self.status_bar(ui);
        egui::Panel::right("view-panel")
            .resizable(true)
            .default_size(420.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| {
                    self.view_ui(ui);
                    ui.separator();
                    self.inspector_ui(ui);
                    self.groups_ui(ui);
                });
            });
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE)
            .show(ui, |ui| self.canvas_ui(ui));
        self.evaluate_if_changed();
        self.frame_secs.push_back(start.elapsed().as_secs_f32());
        if self.frame_secs.len() > 120 {
            self.frame_secs.pop_front();
        }
        if self.worker.shared().running.is_some() {
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
        }
    }

    fn shortcuts(&mut self, ctx: &egui::Context) {
        use egui::{Key, KeyboardShortcut, Modifiers};
        let typing = ctx.egui_wants_keyboard_input();
        let (redo, undo, redo2, save, delete) = ctx.input_mut(|i| {
            // Redo first: Ctrl+Z also matches Ctrl+Shift+Z.
            (
                i.consume_shortcut(&KeyboardShortcut::new(Modifiers::COMMAND | Modifiers::SHIFT, Key::Z)),
                i.consume_shortcut(&KeyboardShortcut::new(Modifiers::COMMAND, Key::Z)),
                i.consume_shortcut(&KeyboardShortcut::new(Modifiers::COMMAND, Key::Y)),
                i.consume_shortcut(&KeyboardShortcut::new(Modifiers::COMMAND, Key::S)),
                !typing && i.key_pressed(Key::Delete),
            )
        });
        let (copy, paste) = ctx.input(|i| {
            let copy = i
                .events
                .iter()
                .any(|e| matches!(e, egui::Event::Copy | egui::Event::Cut));
            let paste = i.events.iter().any(|e| matches!(e, egui::Event::Paste(_)));
            (copy, paste)
        });
        if save && let Err(e) = self.save() {
            self.message = Some(e.to_string());
        }
        if typing {
            return;
        }
        if redo || redo2 {
            self.redo();
        } else if undo {
            self.undo();
        }
        if copy {
            self.copy(ctx);
        }
        if paste {
            self.paste();
        }
        if delete {
            self.delete_selected(ctx);
        }
    }

    fn menu_bar(&mut self, ui: &mut egui::Ui) {
        egui::Panel::top("menu").show(ui, |ui| {
            ui.horizontal(|ui| {
                if ui.button("Save").on_hover_text("Ctrl+S").clicked()
                    && let Err(e) = self.save()
                {
                    self.message = Some(e.to_string());
                }
                if ui.add_enabled(self.doc.can_undo(), egui::Button::new("Undo")).clicked() {
                    self.undo();
                }
                if ui.add_enabled(self.doc.can_redo(), egui::Button::new("Redo")).clicked() {
                    self.redo();
                }
                if ui.button("Copy").clicked() {
                    self.copy(ui.ctx());
                }
                if ui
                    .add_enabled(self.clipboard.is_some(), egui::Button::new("Paste"))
                    .clicked()
                {
                    self.paste();
                }
                if ui.button("Delete").clicked() {
                    self.delete_selected(ui.ctx());
                }
                if ui.button("Fit").on_hover_text("show the whole graph").clicked() {
                    self.fit_view = true;
                }
                let add = ui.button("Add node");
                if add.clicked() {
                    self.add_open = !self.add_open;
                }
                ui.separator();
                let name = self.doc.path().display().to_string();
                let modified = if self.doc.is_modified() { " (modified)" } else { "" };
                ui.label(RichText::new(format!("{name}{modified}")).weak());
                if self.add_open {
                    let mut open = true;
                    egui::Window::new("Add a node")
                        .open(&mut open)
                        .default_pos(add.rect.left_bottom())
                        .collapsible(false)
                        .show(ui.ctx(), |ui| {
                            if let Some(kind) = canvas::add_menu(ui, &self.doc, &mut self.search) {
                                let near = self.transform.inverse() * Pos2::new(120.0, 120.0);
                                let at = canvas::free_spot(&self.node_rects, near);
                                match self.add(kind, at) {
                                    Ok(id) => self.message = Some(format!("added `{id}`")),
                                    Err(e) => self.message = Some(e.to_string()),
                                }
                                self.search.clear();
                                self.add_open = false;
                            }
                        });
                    self.add_open &= open;
                }
            });
        });
    }

    fn status_bar(&mut self, ui: &mut egui::Ui) {
        egui::Panel::bottom("status").show(ui, |ui| {
            ui.horizontal(|ui| {
                let running = self.worker.shared().running.is_some();
                if running {
                    ui.spinner();
                    ui.label("evaluating");
                } else if let Some(o) = &self.outcome {
                    let failed = o.log.iter().filter(|e| e.status == Status::Failed).count();
                    if !o.errors.is_empty() {
                        let text = RichText::new(format!("graph invalid ({} problems)", o.errors.len()));
                        ui.label(text.color(Color32::LIGHT_RED))
                            .on_hover_text(o.errors.join("\n"));
                    } else if failed > 0 {
                        let failures: Vec<String> = o
                            .log
                            .iter()
                            .filter_map(|e| Some(format!("{}: {}", e.node, e.error.as_ref()?)))
                            .collect();
                        let text = RichText::new(format!("{failed} nodes failed"));
                        ui.label(text.color(Color32::LIGHT_RED))
                            .on_hover_text(failures.join("\n"));
                    } else {
                        ui.label(format!("evaluated in {:.3} s", o.secs));
                    }
                    if !o.warnings.is_empty() {
                        ui.label(RichText::new(format!("{} warnings", o.warnings.len())).color(Color32::YELLOW))
                            .on_hover_text(o.warnings.join("\n"));
                    }
                }
                ui.separator();
                if let Some(m) = &self.message {
                    ui.label(m);
                }
                if let Some(s) = self.frame_secs() {
                    ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                        ui.label(RichText::new(format!("frame {:.1} ms", s * 1000.0)).weak());
                    });
                }
            });
        });
    }

    fn canvas_ui(&mut self, ui: &mut egui::Ui) {
        // Labels on nodes must not take the clicks and drags that select and move nodes.
        ui.style_mut().interaction.selectable_labels = false;
        let mut search = std::mem::take(&mut self.search);
        let mut transform = self.transform;
        let status = std::mem::take(&mut self.status);
        let reset_view = self.fit_view.then(|| canvas::fit(&self.doc, ui.max_rect()));
        self.node_rects.clear();
        let mut viewer = Viewer {
            doc: &mut self.doc,
            status: &status,
            changed: false,
            message: None,
            pins: self.pins.clone(),
            transform: &mut transform,
            search: &mut search,
            view_request: None,
            reset_view,
            clicked: None,
            node_rects: &mut self.node_rects,
        };
        self.fit_view = false;
        // Node frames without the window shadow: a blurred shadow per node is most of the
        // fill work of a frame on a software rasterizer.
        let style = SnarlStyle {
            pin_placement: Some(egui_snarl::ui::PinPlacement::Edge),
            collapsible: Some(true),
            node_frame: Some(egui::Frame::window(ui.style()).shadow(egui::Shadow::NONE)),
            ..SnarlStyle::new()
        };
        SnarlWidget::new()
            .id(Id::new(CANVAS))
            .style(style)
            .show(&mut self.snarl, &mut viewer, ui);
        let (changed, message, view_request) = (viewer.changed, viewer.message, viewer.view_request);
        if let Some(id) = viewer.clicked {
            self.clicked = Some(id);
        }
        self.status = status;
        self.search = search;
        self.transform = transform;
        if let Some(m) = message {
            self.message = Some(m);
        }
        if let Some(id) = view_request {
            self.view.source = Some((id.clone(), self.mesh_output(&id).unwrap_or(0)));
            self.view.coloring = None;
        }
        // Moves are recorded once the drag ends.
        let dragging = ui.input(|i| i.pointer.any_down());
        if !dragging && !changed {
            let moved: Vec<(String, (f32, f32))> = self
                .snarl
                .nodes_info()
                .filter(|n| {
                    let (x, y) = self.doc.position(&n.value.id);
                    (n.pos.x - x).abs() > 0.01 || (n.pos.y - y).abs() > 0.01
                })
                .map(|n| (n.value.id.clone(), (n.pos.x, n.pos.y)))
                .collect();
            for (id, at) in moved {
                let _ = self.doc.move_node(&id, at);
            }
        }
        if changed {
            self.edited();
        }
    }

    fn mesh_output(&self, node: &str) -> Option<usize> {
        let n = self.doc.node(node)?;
        let kind = self.doc.registry().get(&n.kind)?;
        let outputs = kind.outputs();
        // A similar node's mesh output is its distance field.
        outputs.iter().position(|o| o.ty == port_type::MESH)
    }

    /// The mesh outputs a 3D view can show: (node, output index, label).
    fn mesh_sources(&self) -> Vec<(String, usize, String)> {
        let mut out = Vec::new();
        for n in self.doc.nodes() {
            let Some(kind) = self.doc.registry().get(&n.kind) else {
                continue;
            };
            for (k, o) in kind.outputs().iter().enumerate() {
                if o.ty == port_type::MESH {
                    out.push((n.id.clone(), k, format!("{}.{}", n.id, o.name)));
                }
            }
        }
        out
    }

    fn default_source(&self) -> Option<(String, usize)> {
        if let Some(s) = self.similar_node()
            && let Some(k) = self.mesh_output(&s)
        {
            return Some((s, k));
        }
        self.mesh_sources().last().map(|(n, k, _)| (n.clone(), *k))
    }

    fn view_ui(&mut self, ui: &mut egui::Ui) {
        let sources = self.mesh_sources();
        if self
            .view
            .source
            .as_ref()
            .is_none_or(|(n, _)| self.doc.node(n).is_none())
        {
            self.view.source = self.default_source();
        }
        self.view.source_ui(ui, &sources);
        let shown = self.view.source.as_ref().and_then(|(n, k)| {
            let v = self.value(n, *k)?;
            let f = v.fingerprint().0;
            Some((downcast::<MeshValue>(v)?.mesh.clone(), (f as u64) ^ ((f >> 64) as u64)))
        });
        self.view_empty = shown.is_none();
        let Some((mesh, fp)) = shown else {
            ui.label(RichText::new("no mesh evaluated yet").weak());
            return;
        };
        let marks = self.viewed_group_marks().or_else(|| {
            self.similar_node().map(|similar| Marks {
                matches: self
                    .value(&similar, 0)
                    .and_then(|v| downcast::<Matches>(v))
                    .map(|m| m.matches.iter().map(|x| x.vertex).collect())
                    .unwrap_or_default(),
                query: self.query_vertex(&similar),
            })
        });
        match self.view.ui(ui, &mut self.renderer, mesh, fp, marks.as_ref()) {
            Some(ViewEvent::Picked(v)) => self.pick(v),
            Some(ViewEvent::NothingUnderPointer) => self.message = Some("nothing under the pointer".into()),
            None => {}
        }
    }

    /// The `similar` node's query vertex: its index parameter, or for a point the vertex its
    /// last evaluation picked there.
    fn query_vertex(&self, similar: &str) -> Option<u32> {
        match self.param(similar, similar_names::QUERY) {
            Some(ParamValue::Int(q)) => u32::try_from(q).ok(),
            _ => self
                .value(similar, 0)
                .and_then(|v| downcast::<Matches>(v))
                .map(|m| m.query),
        }
    }

    /// Makes a vertex the `similar` node's query.
    pub fn pick(&mut self, v: u32) {
        let Some(similar) = self.similar_node() else {
            self.message = Some(format!("picked vertex {v}: no `similar` node to query"));
            return;
        };
        match self
            .doc
            .set_param(&similar, similar_names::QUERY, ParamValue::Int(v as i64))
        {
            Ok(()) => {
                self.message = Some(format!("query = vertex {v}"));
                // The marks go back to the query's matches.
                self.viewed_group = None;
                self.edited();
            }
            Err(e) => self.message = Some(e.to_string()),
        }
    }

    fn inspector_ui(&mut self, ui: &mut egui::Ui) {
        let Some(similar) = self.similar_node() else {
            ui.label(RichText::new("add a `similar` node to inspect queries").weak());
            return;
        };
        let query = self.query_vertex(&similar).unwrap_or(0);
        ui.label(RichText::new(format!("`{similar}`: query vertex {query}")).strong());
        let inspected = Inspected {
            query,
            matches: self.value(&similar, 0).cloned(),
            frames: self.input_value(&similar, "heightmaps").cloned(),
            descriptors: self.input_value(&similar, "descriptors").cloned(),
            distances: self.value(&similar, 1).cloned(),
            tau: match self.param(&similar, similar_names::THRESHOLD) {
                Some(ParamValue::Float(t)) => t as f32,
                _ => f32::INFINITY,
            },
            k: match self.param(&similar, similar_names::K) {
                Some(ParamValue::Int(k)) => k,
                _ => 0,
            },
        };
        if let Some(t) = self.inspector.ui(ui, &inspected) {
            match self
                .doc
                .set_param(&similar, similar_names::THRESHOLD, ParamValue::Float(t as f64))
            {
                Ok(()) => self.edited(),
                Err(e) => self.message = Some(e.to_string()),
            }
        }
    }

    /// The node output the 3D view shows.
    pub fn viewed_source(&self) -> Option<&(String, usize)> {
        self.view.source.as_ref()
    }

    /// The first `repeats` node of the graph.
    fn repeats_node(&self) -> Option<String> {
        self.doc
            .nodes()
            .iter()
            .find(|n| n.kind == "repeats")
            .map(|n| n.id.clone())
    }

    /// The members of the group viewed by itself ([`Editor::viewed_group`]) as the view's
    /// marks: the group's first member as the query, the others as its matches.
    pub fn viewed_group_marks(&self) -> Option<Marks> {
        let repeats = self.repeats_node()?;
        let groups = downcast::<Groups>(self.value(&repeats, 0)?)?;
        let group = groups.groups.get(self.viewed_group?)?;
        Some(Marks {
            matches: group.members[1..].iter().map(|m| m.vertex).collect(),
            query: group.members.first().map(|m| m.vertex),
        })
    }

    /// The groups of the first `repeats` node, largest first, each with a toggle that shows
    /// it by itself in the 3D view (the `repeats` mesh in its group colours, the group's
    /// members marked, the first as the query) and a button that makes its first member the
    /// `similar` node's query (so the copies of that feature are then ranked, inspected and
    /// propagated from there).
    fn groups_ui(&mut self, ui: &mut egui::Ui) {
        let Some(repeats) = self.repeats_node() else {
            return;
        };
        ui.separator();
        ui.label(RichText::new(format!("`{repeats}`: groups of repeated regions")).strong());
        let Some(groups) = self.value(&repeats, 0).and_then(|v| downcast::<Groups>(v)) else {
            ui.label(RichText::new("not evaluated").weak());
            return;
        };
        if groups.groups.is_empty() {
            ui.label("no group found");
            return;
        }
        let mut query = None;
        let mut viewed = self.viewed_group;
        for (i, g) in groups.groups.iter().enumerate() {
            ui.horizontal(|ui| {
                ui.label(format!(
                    "group {}: {} members, eps {:.4}",
                    i + 1,
                    g.members.len(),
                    g.eps
                ));
                let on = viewed == Some(i);
                if ui.selectable_label(on, format!("view group {}", i + 1)).clicked() {
                    viewed = (!on).then_some(i);
                }
                if ui.button(format!("query from group {}", i + 1)).clicked() {
                    query = g.members.first().map(|m| m.vertex);
                }
            });
        }
        if viewed != self.viewed_group {
            self.viewed_group = viewed;
            if viewed.is_some() {
                self.view.source = self.mesh_output(&repeats).map(|k| (repeats, k));
                self.view.coloring = Some(Coloring::VertexColors);
            }
        }
        if let Some(v) = query {
            self.pick(v);
        }
    }
}

/// The path a graph's default cache lives at: `.sample-cache` beside it.
pub fn default_cache_dir(graph: &Path) -> PathBuf {
    graph
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .join(".sample-cache")
}
