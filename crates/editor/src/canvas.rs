//! The node canvas: the document's graph drawn by egui-snarl. The snarl is a view, rebuilt
//! from the [`Document`] after every edit; every gesture on it (a wire, a parameter, a new or
//! deleted node) becomes a document edit, which asks the engine's own rules, so a wire the
//! engine refuses never appears. Ports are coloured by type; parameter widgets come from the
//! parameter metadata (sliders for bounded ranges, drag values, checkboxes, text and path
//! fields); each node's header shows its evaluation status.

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

use egui::emath::TSTransform;
use egui::{Color32, Pos2, Rect, RichText, Ui};
use egui_snarl::ui::{PinInfo, PinWireInfo, SnarlPin, SnarlStyle, SnarlViewer};
use egui_snarl::{InPin, InPinId, NodeId, OutPin, OutPinId, Snarl};
use sample_engine::{ParamKind, ParamSpec, ParamValue};
use sample_graph_edit::Document;
use sample_nodes::port_type;

/// A node on the canvas: the document's node id.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeView {
    /// The node's id in the document.
    pub id: String,
}

/// One node's evaluation status, as its header shows it.
#[derive(Clone, Debug, PartialEq)]
pub enum NodeStatus {
    /// Not evaluated yet (or the graph is invalid).
    Pending,
    /// Computing now, with the fraction done and seconds so far.
    Computing(f32, f64),
    /// Done: `cached`, `computed`, `cutoff`, with seconds.
    Done(&'static str, f64),
    /// Failed with a message.
    Failed(String),
    /// Cancelled by a newer edit.
    Cancelled,
}

impl NodeStatus {
    /// One short line.
    pub fn text(&self) -> String {
        match self {
            NodeStatus::Pending => "pending".into(),
            NodeStatus::Computing(f, s) => format!("computing {:.0}% {s:.1} s", f * 100.0),
            NodeStatus::Done(what, s) => format!("{what} {}", seconds(*s)),
            NodeStatus::Failed(_) => "failed".into(),
            NodeStatus::Cancelled => "cancelled".into(),
        }
    }

    fn color(&self) -> Color32 {
        match self {
            NodeStatus::Pending | NodeStatus::Cancelled => Color32::GRAY,
            NodeStatus::Computing(..) => Color32::from_rgb(240, 200, 80),
            NodeStatus::Done("computed", _) => Color32::from_rgb(120, 200, 255),
            NodeStatus::Done(..) => Color32::from_rgb(130, 210, 130),
            NodeStatus::Failed(_) => Color32::from_rgb(255, 110, 100),
        }
    }
}

fn seconds(s: f64) -> String {
    if s < 1.0 {
        format!("{:.0} ms", s * 1000.0)
    } else {
        format!("{s:.2} s")
    }
}

/// A port type's colour: fixed for the catalogue's types, hashed for others.
pub fn type_color(ty: &str) -> Color32 {
    match ty {
        port_type::MESH => Color32::from_rgb(90, 170, 255),
        port_type::FRAMES => Color32::from_rgb(240, 170, 60),
        port_type::MOMENTS => Color32::from_rgb(200, 120, 255),
        port_type::MATCHES => Color32::from_rgb(255, 100, 120),
        port_type::EXEMPLAR => Color32::from_rgb(100, 220, 160),
        port_type::FIELD => Color32::from_rgb(230, 230, 90),
        port_type::WRITTEN => Color32::from_rgb(170, 170, 170),
        _ => {
            let h = ty
                .bytes()
                .fold(2166136261u32, |h, b| (h ^ b as u32).wrapping_mul(16777619));
            egui::ecolor::Hsva::new((h % 360) as f32 / 360.0, 0.6, 0.9, 1.0).into()
        }
    }
}

/// Where a port's pin was drawn, in canvas coordinates (the editor's tests drag between them).
pub type PinRects = Arc<Mutex<HashMap<(String, String, Side), Rect>>>;

/// Which side of a node a pin is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Side {
    /// An input, on the left.
    Input,
    /// An output, on the right.
    Output,
}

/// A pin that remembers where it was drawn.
struct RecordedPin {
    info: PinInfo,
    key: (String, String, Side),
    rects: PinRects,
}

impl SnarlPin for RecordedPin {
    fn draw(self, snarl_style: &SnarlStyle, style: &egui::Style, rect: Rect, painter: &egui::Painter) -> PinWireInfo {
        if let Ok(mut r) = self.rects.lock() {
            r.insert(self.key, rect);
        }
        self.info.draw(snarl_style, style, rect, painter)
    }
}

/// Rebuilds the snarl from the document: every node at its layout position, every wire.
pub fn rebuild(doc: &Document) -> Snarl<NodeView> {
    let mut snarl = Snarl::new();
    let mut ids: HashMap<&str, NodeId> = HashMap::new();
    for n in doc.nodes() {
        let (x, y) = doc.position(&n.id);
        let id = snarl.insert_node(Pos2::new(x, y), NodeView { id: n.id.clone() });
        ids.insert(&n.id, id);
    }
    let registry = doc.registry();
    for n in doc.nodes() {
        let Some(kind) = registry.get(&n.kind) else { continue };
        for (k, input) in kind.inputs().iter().enumerate() {
            let Some(r) = n.inputs.get(input.name) else { continue };
            if let (Some(&from), Some(out)) = (ids.get(r.node.as_str()), doc.source_output(r)) {
                snarl.connect(
                    OutPinId {
                        node: from,
                        output: out,
                    },
                    InPinId {
                        node: ids[n.id.as_str()],
                        input: k,
                    },
                );
            }
        }
    }
    snarl
}

/// The viewer egui-snarl calls back while drawing: it turns gestures into document edits.
pub struct Viewer<'a> {
    /// The document edited.
    pub doc: &'a mut Document,
    /// Each node's status.
    pub status: &'a BTreeMap<String, NodeStatus>,
    /// Set when the document changed (the snarl is then rebuilt).
    pub changed: bool,
    /// The last refusal or error, for the status bar.
    pub message: Option<String>,
    /// Where pins were drawn.
    pub pins: PinRects,
    /// The canvas-to-screen transform of this frame.
    pub transform: &'a mut TSTransform,
    /// The add menu's search text.
    pub search: &'a mut String,
    /// A node whose 3D view was asked for from its menu.
    pub view_request: Option<String>,
    /// A transform to impose this frame (fitting the graph into view).
    pub reset_view: Option<TSTransform>,
    /// The node clicked this frame (what copy acts on when nothing is selected).
    pub clicked: Option<String>,
    /// Where each node was drawn this frame, in canvas coordinates (new nodes go where none is).
    pub node_rects: &'a mut HashMap<String, Rect>,
}

impl Viewer<'_> {
    fn kind_of(&self, node: &NodeView) -> Option<sample_engine::KindSpec> {
        let n = self.doc.node(&node.id)?;
        Some(self.doc.registry().get(&n.kind)?.spec().clone())
    }

    fn report(&mut self, r: Result<(), sample_graph_edit::EditError>) {
        match r {
            Ok(()) => self.changed = true,
            Err(e) => self.message = Some(e.to_string()),
        }
    }

    fn param_widget(&mut self, ui: &mut Ui, node: &str, p: &ParamSpec, current: ParamValue) {
        ui.label(p.name).on_hover_text(p.doc);
        let mut result = None;
        let mut continuing = false;
        match (&p.kind, current) {
            (ParamKind::Bool, ParamValue::Bool(mut b)) => {
                if ui.checkbox(&mut b, "").changed() {
                    result = Some(ParamValue::Bool(b));
                }
            }
            (ParamKind::Int { min, max }, ParamValue::Int(mut v)) => {
                let r = if max - min <= 64 {
                    ui.add(egui::Slider::new(&mut v, *min..=*max))
                } else {
                    ui.add(egui::DragValue::new(&mut v).range(*min..=*max))
                };
                if r.changed() {
                    continuing = r.dragged();
                    result = Some(ParamValue::Int(v));
                }
            }
            (ParamKind::Float { min, max }, ParamValue::Float(mut v)) => {
                let r = if max - min <= 1000.0 {
                    ui.add(
                        egui::Slider::new(&mut v, *min..=*max).logarithmic(*min >= 0.0 && *max / min.max(1e-9) > 100.0),
                    )
                } else {
                    let speed = v.abs() * 0.01 + 1e-3;
                    ui.add(
                        egui::DragValue::new(&mut v)
                            .range(*min..=*max)
                            .speed(speed)
                            .custom_formatter(|v, _| match v.abs() {
                                a if a >= 1e29 => "∞".into(),
                                a if a >= 1e5 || (a > 0.0 && a < 1e-3) => format!("{v:.3e}"),
                                _ => format!("{v:.4}"),
                            }),
                    )
                };
                if r.changed() {
                    continuing = r.dragged();
                    result = Some(ParamValue::Float(v));
                }
            }
            (ParamKind::Text | ParamKind::Path, ParamValue::Text(mut s) | ParamValue::Path(mut s)) => {
                let r = ui.add(egui::TextEdit::singleline(&mut s).desired_width(160.0));
                if r.changed() {
                    continuing = true;
                    result = Some(if p.kind == ParamKind::Path {
                        ParamValue::Path(s)
                    } else {
                        ParamValue::Text(s)
                    });
                }
            }
            (ParamKind::Vertex, ParamValue::Int(mut v)) => {
                let r = ui.add(egui::DragValue::new(&mut v).range(0..=i64::from(u32::MAX)));
                if r.changed() {
                    continuing = r.dragged();
                    result = Some(ParamValue::Int(v));
                }
            }
            (ParamKind::Vertex, ParamValue::Point(mut point)) => {
                ui.horizontal(|ui| {
                    for i in 0..3 {
                        let r = ui.add(egui::DragValue::new(&mut point[i]).speed(1e-3).max_decimals(6));
                        if r.changed() {
                            continuing = r.dragged();
                            result = Some(ParamValue::Point(point));
                        }
                    }
                });
            }
            (_, other) => {
                ui.label(other.to_string());
            }
        }
        ui.end_row();
        if let Some(v) = result {
            let r = if continuing {
                self.doc.set_param_continuing(node, p.name, v)
            } else {
                self.doc.set_param(node, p.name, v)
            };
            self.report(r);
        }
    }

    fn pin(&self, node: &NodeView, port: &str, ty: &str, side: Side) -> RecordedPin {
        RecordedPin {
            info: PinInfo::circle().with_fill(type_color(ty)),
            key: (node.id.clone(), port.to_owned(), side),
            rects: self.pins.clone(),
        }
    }

    /// A port's label (its type and doc on hover) and its coloured pin.
    fn port(&self, view: &NodeView, index: usize, side: Side, ui: &mut Ui) -> RecordedPin {
        let kind = self.kind_of(view);
        let port = kind.as_ref().and_then(|k| match side {
            Side::Input => k.inputs.get(index).cloned(),
            Side::Output => k.outputs.get(index).cloned(),
        });
        match port {
            Some(p) => {
                ui.label(p.name).on_hover_text(format!("{}: {}", p.ty, p.doc));
                self.pin(view, p.name, p.ty, side)
            }
            None => self.pin(view, "?", "?", side),
        }
    }

    fn ports(&self, from: &OutPin, to: &InPin, snarl: &Snarl<NodeView>) -> Option<(String, String, String)> {
        let src = &snarl[from.id.node];
        let dst = &snarl[to.id.node];
        let out_kind = self.kind_of(src)?;
        let in_kind = self.kind_of(dst)?;
        let out = out_kind.outputs.get(from.id.output)?;
        let input = in_kind.inputs.get(to.id.input)?;
        let from_ref = if out_kind.outputs.len() == 1 {
            src.id.clone()
        } else {
            format!("{}.{}", src.id, out.name)
        };
        Some((from_ref, dst.id.clone(), input.name.to_owned()))
    }
}

/// The kinds matching a search: id or doc containing every word, case-insensitively.
pub fn matching_kinds(doc: &Document, search: &str) -> Vec<(&'static str, &'static str)> {
    let words: Vec<String> = search.split_whitespace().map(str::to_lowercase).collect();
    let mut kinds: Vec<(&'static str, &'static str)> = doc
        .registry()
        .kinds()
        .map(|k| (k.id(), k.doc()))
        .filter(|(id, doc)| {
            let hay = format!("{id} {doc}").to_lowercase();
            words.iter().all(|w| hay.contains(w))
        })
        .collect();
    kinds.sort_unstable();
    kinds
}

/// The searchable list of kinds; returns the one clicked.
pub fn add_menu(ui: &mut Ui, doc: &Document, search: &mut String) -> Option<&'static str> {
    let r = ui.add(
        egui::TextEdit::singleline(search)
            .hint_text("search kinds")
            .desired_width(220.0),
    );
    r.request_focus();
    let kinds = matching_kinds(doc, search);
    let enter = r.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
    if enter && let Some((id, _)) = kinds.first() {
        return Some(id);
    }
    let mut chosen = None;
    egui::ScrollArea::vertical().max_height(320.0).show(ui, |ui| {
        for (id, doc) in kinds {
            if ui.button(id).on_hover_text(doc).clicked() {
                chosen = Some(id);
            }
        }
    });
    chosen
}

impl SnarlViewer<NodeView> for Viewer<'_> {
    fn title(&mut self, node: &NodeView) -> String {
        node.id.clone()
    }

    fn show_header(
        &mut self,
        node: NodeId,
        _inputs: &[InPin],
        _outputs: &[OutPin],
        ui: &mut Ui,
        snarl: &mut Snarl<NodeView>,
    ) {
        let view = &snarl[node];
        let kind = self.doc.node(&view.id).map(|n| n.kind.clone()).unwrap_or_default();
        let status = self.status.get(&view.id).cloned().unwrap_or(NodeStatus::Pending);
        ui.vertical(|ui| {
            ui.horizontal(|ui| {
                ui.label(RichText::new(&view.id).strong());
                ui.label(RichText::new(&kind).weak());
            });
            let r = ui.label(RichText::new(status.text()).color(status.color()).small());
            if let NodeStatus::Failed(msg) = &status {
                r.on_hover_text(msg);
                ui.label(RichText::new(short(msg, 48)).color(status.color()).small());
            }
            if let NodeStatus::Computing(f, _) = status {
                ui.add(egui::ProgressBar::new(f).desired_width(120.0).desired_height(4.0));
            }
        });
    }

    fn inputs(&mut self, node: &NodeView) -> usize {
        self.kind_of(node).map_or(0, |k| k.inputs.len())
    }

    fn outputs(&mut self, node: &NodeView) -> usize {
        self.kind_of(node).map_or(0, |k| k.outputs.len())
    }

    fn show_input(&mut self, pin: &InPin, ui: &mut Ui, snarl: &mut Snarl<NodeView>) -> impl SnarlPin + 'static {
        self.port(&snarl[pin.id.node].clone(), pin.id.input, Side::Input, ui)
    }

    fn show_output(&mut self, pin: &OutPin, ui: &mut Ui, snarl: &mut Snarl<NodeView>) -> impl SnarlPin + 'static {
        self.port(&snarl[pin.id.node].clone(), pin.id.output, Side::Output, ui)
    }

    fn has_body(&mut self, node: &NodeView) -> bool {
        self.kind_of(node).is_some_and(|k| !k.params.is_empty())
    }

    fn show_body(
        &mut self,
        node: NodeId,
        _inputs: &[InPin],
        _outputs: &[OutPin],
        ui: &mut Ui,
        snarl: &mut Snarl<NodeView>,
    ) {
        let view = snarl[node].clone();
        let Some(kind) = self.kind_of(&view) else { return };
        let values = self.doc.node(&view.id).map(|n| n.params.clone()).unwrap_or_default();
        egui::Grid::new(("params", &view.id)).num_columns(2).show(ui, |ui| {
            for p in &kind.params {
                let current = values.get(p.name).cloned().unwrap_or_else(|| p.default.clone());
                self.param_widget(ui, &view.id, p, current);
            }
        });
    }

    fn has_graph_menu(&mut self, _pos: Pos2, _snarl: &mut Snarl<NodeView>) -> bool {
        true
    }

    fn show_graph_menu(&mut self, pos: Pos2, ui: &mut Ui, _snarl: &mut Snarl<NodeView>) {
        ui.label("Add a node");
        if let Some(kind) = add_menu(ui, self.doc, self.search) {
            let r = self.doc.add_node(kind, (pos.x, pos.y)).map(|_| ());
            self.report(r);
            self.search.clear();
            ui.close();
        }
    }

    fn has_node_menu(&mut self, _node: &NodeView) -> bool {
        true
    }

    fn show_node_menu(
        &mut self,
        node: NodeId,
        _inputs: &[InPin],
        _outputs: &[OutPin],
        ui: &mut Ui,
        snarl: &mut Snarl<NodeView>,
    ) {
        let id = snarl[node].id.clone();
        let has_mesh = self
            .kind_of(&snarl[node])
            .is_some_and(|k| k.outputs.iter().any(|o| o.ty == port_type::MESH));
        if has_mesh && ui.button("Show in 3D view").clicked() {
            self.view_request = Some(id.clone());
            ui.close();
        }
        if ui.button("Duplicate").clicked() {
            let clip = self.doc.copy(&[&id]);
            let r = self.doc.paste(&clip, (30.0, 30.0)).map(|_| ());
            self.report(r);
            ui.close();
        }
        if ui.button("Delete").clicked() {
            let r = self.doc.remove_node(&id);
            self.report(r);
            ui.close();
        }
    }

    fn connect(&mut self, from: &OutPin, to: &InPin, snarl: &mut Snarl<NodeView>) {
        let Some((from_ref, node, port)) = self.ports(from, to, snarl) else {
            return;
        };
        let r = self.doc.connect(&from_ref, &node, &port);
        self.report(r);
    }

    fn disconnect(&mut self, from: &OutPin, to: &InPin, snarl: &mut Snarl<NodeView>) {
        let Some((_, node, port)) = self.ports(from, to, snarl) else {
            return;
        };
        let r = self.doc.disconnect(&node, &port);
        self.report(r);
    }

    fn drop_inputs(&mut self, pin: &InPin, snarl: &mut Snarl<NodeView>) {
        let view = snarl[pin.id.node].clone();
        let Some(port) = self.kind_of(&view).and_then(|k| k.inputs.get(pin.id.input).cloned()) else {
            return;
        };
        if self
            .doc
            .node(&view.id)
            .is_some_and(|n| n.inputs.contains_key(port.name))
        {
            let r = self.doc.disconnect(&view.id, port.name);
            self.report(r);
        }
    }

    fn drop_outputs(&mut self, pin: &OutPin, snarl: &mut Snarl<NodeView>) {
        for remote in pin.remotes.clone() {
            let to = snarl.in_pin(remote);
            self.disconnect(pin, &to, snarl);
        }
    }

    fn final_node_rect(&mut self, node: NodeId, rect: Rect, ui: &mut Ui, snarl: &mut Snarl<NodeView>) {
        self.node_rects.insert(snarl[node].id.clone(), rect);
        let on_screen = *self.transform * rect;
        let clicked = ui
            .input(|i| i.pointer.primary_released() && i.pointer.interact_pos().is_some_and(|p| on_screen.contains(p)));
        if clicked {
            self.clicked = Some(snarl[node].id.clone());
        }
    }

    fn current_transform(&mut self, to_global: &mut TSTransform, _snarl: &mut Snarl<NodeView>) {
        if let Some(t) = self.reset_view.take() {
            *to_global = t;
        }
        *self.transform = *to_global;
    }
}

fn short(s: &str, n: usize) -> String {
    let line = s.lines().next().unwrap_or("");
    if line.chars().count() <= n {
        line.to_owned()
    } else {
        format!("{}…", line.chars().take(n).collect::<String>())
    }
}

/// Where a new node goes: the free spot nearest `near` (canvas coordinates) on a grid, so
/// that it covers no node drawn and every pin stays reachable; below everything when the
/// neighbourhood is full.
pub fn free_spot(drawn: &HashMap<String, Rect>, near: Pos2) -> Pos2 {
    const SIZE: egui::Vec2 = egui::vec2(240.0, 160.0);
    const GAP: f32 = 20.0;
    const STEP: f32 = 40.0;
    const REACH: i32 = 24;
    let free = |at: Pos2| {
        let r = Rect::from_min_size(at, SIZE).expand(GAP);
        drawn.values().all(|d| !d.intersects(r))
    };
    let mut candidates: Vec<(i32, i32)> = (0..=REACH)
        .flat_map(|row| (0..=REACH).map(move |col| (col, row)))
        .collect();
    // Nearest first; ties broken by row, then column, so the choice is the same every time.
    candidates.sort_by_key(|&(col, row)| (col * col + row * row, row, col));
    candidates
        .into_iter()
        .map(|(col, row)| near + egui::vec2(col as f32, row as f32) * STEP)
        .find(|&at| free(at))
        .unwrap_or_else(|| {
            let bottom = drawn.values().map(|r| r.max.y).fold(near.y, f32::max);
            Pos2::new(near.x, bottom + 2.0 * GAP)
        })
}

/// The transform that shows every node (positions plus a typical node's size) inside `view`,
/// at most at scale 1 and at least at 0.3.
pub fn fit(doc: &Document, view: Rect) -> TSTransform {
    let node = egui::vec2(340.0, 200.0);
    let mut bounds = Rect::NOTHING;
    for n in doc.nodes() {
        let (x, y) = doc.position(&n.id);
        bounds = bounds.union(Rect::from_min_size(Pos2::new(x, y), node));
    }
    if !bounds.is_positive() {
        return TSTransform::from_translation(view.min.to_vec2() + egui::vec2(40.0, 40.0));
    }
    let margin = 30.0;
    let scale = ((view.width() - 2.0 * margin) / bounds.width())
        .min((view.height() - 2.0 * margin) / bounds.height())
        .clamp(0.3, 1.0);
    let translation = view.min.to_vec2() + egui::vec2(margin, margin) - bounds.min.to_vec2() * scale;
    TSTransform::new(translation, scale)
}
