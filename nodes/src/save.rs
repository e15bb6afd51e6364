//! `save`, `save_matches`, `save_groups` and `save_neighbours`: write a mesh (PLY, OBJ, GLB,
//! with its fields where the format holds them), a query's matches, the groups of repeats or
//! the k nearest neighbours (JSON), each through a temporary file renamed into place.

use std::sync::Arc;

use sample_engine::{Context, KindSpec, NodeError, NodeKind, Params, PortSpec, PortValue, Value, input};
use serde_json::json;

use crate::files::{path_param, png, target, target_path, texture, texture_param, written_port};
use crate::port_type;
use crate::{Groups, Matches, MeshValue, NeighboursValue, Written};

pub(crate) struct Save;
pub(crate) struct SaveMatches;
pub(crate) struct SaveGroups;
pub(crate) struct SaveNeighbours;

impl NodeKind for Save {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "save",
            // 2: the GLB's JSON is serialized by the gltf crate (other bytes, the same mesh).
            version: 2,
            doc: "Writes a mesh: .ply (every field as a float property), .obj (with MTL and texture when UV-mapped), or .glb.",
            inputs: vec![PortSpec::new("mesh", port_type::MESH, "what to write")],
            outputs: vec![written_port()],
            params: vec![path_param(), texture_param()],
        }
    }
    crate::files::writes_path_reads_texture!();
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let m = input::<MeshValue>(inputs, 0, "mesh")?;
        let path = target(params)?;
        let mut options = sample_mesh_io::SaveOptions::default();
        // A UV-mapped OBJ gets its texture beside it (the file given, or the checker), which
        // its MTL references.
        let is_obj = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj"));
        if is_obj && m.mesh.uvs().is_some() {
            let png = png(&texture(params)?)?;
            let stem = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let tex = path.with_file_name(format!("{stem}_texture.png"));
            sample_mesh_io::write_atomically(&tex, &png).map_err(|e| e.to_string())?;
            options.texture = Some(tex);
        }
        sample_mesh_io::save_with_progress(&m.mesh, &path, &options, &|f| ctx.progress(f))
            .map_err(|e| e.to_string())?;
        Ok(vec![Arc::new(Written::record(path, m.fingerprint())?)])
    }
}

impl NodeKind for SaveMatches {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "save_matches",
            version: 3,
            doc: "Writes a query's matches as JSON: query (the vertex), query_position, query_point (the point it was picked at, or null), eps (the scale used, mesh units), tau, and per match vertex, distance, position, angle (radians) and angle_degrees, mirrored.",
            inputs: vec![PortSpec::new("matches", port_type::MATCHES, "from `similar`")],
            outputs: vec![written_port()],
            params: vec![path_param()],
        }
    }
    fn has_effects(&self) -> bool {
        true
    }
    fn writes(&self, params: &Params) -> Vec<std::path::PathBuf> {
        target_path(params)
    }
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let m = input::<Matches>(inputs, 0, "matches")?;
        let path = target(params)?;
        let doc = json!({
            "query": m.query,
            "query_position": m.query_position.to_array(),
            "query_point": m.query_point.map(|p| p.to_array()),
            "eps": m.eps,
            "tau": m.tau.is_finite().then_some(m.tau),
            "matches": m.matches.iter().map(match_json).collect::<Vec<_>>(),
        });
        write_json(path, &doc, Layout::Pretty, m.fingerprint())
    }
}

/// How a JSON document is laid out.
#[derive(Clone, Copy, PartialEq)]
enum Layout {
    /// Indented, one value per line: for files people read.
    Pretty,
    /// One line: for lists of millions of numbers, which indented would be a line each.
    Compact,
}

/// Writes `doc` as JSON to `path` through a temporary file; the written record keeps the
/// fingerprint of what it was made from.
fn write_json(
    path: std::path::PathBuf,
    doc: &serde_json::Value,
    layout: Layout,
    from: sample_engine::value::Fingerprint,
) -> Result<Vec<Value>, NodeError> {
    let text = match layout {
        Layout::Pretty => serde_json::to_string_pretty(doc),
        Layout::Compact => serde_json::to_string(doc),
    }
    .map_err(|e| e.to_string())?;
    sample_mesh_io::write_atomically(&path, text.as_bytes()).map_err(|e| e.to_string())?;
    Ok(vec![Arc::new(Written::of_bytes(path, from, text.as_bytes()))])
}

/// A match or a group's member as JSON.
fn match_json(x: &sample_descriptor::Match) -> serde_json::Value {
    json!({
        "vertex": x.vertex,
        "distance": x.distance,
        "position": x.position.to_array(),
        "angle": x.angle,
        "angle_degrees": x.angle.to_degrees(),
        "mirrored": x.mirrored,
    })
}

impl NodeKind for SaveGroups {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "save_groups",
            version: 2,
            doc: "Writes the groups of `repeats` as JSON: eps (the largest group's scale, mesh units, null without groups) and groups, largest first, each with its eps, separation (the least distance between two members, mesh units: eps, or more where each member stands for an instance of a larger feature) and members (vertex, position, angle in radians and angle_degrees relative to the first member, mirrored, distance).",
            inputs: vec![PortSpec::new("groups", port_type::GROUPS, "from `repeats`")],
            outputs: vec![written_port()],
            params: vec![path_param()],
        }
    }
    fn has_effects(&self) -> bool {
        true
    }
    fn writes(&self, params: &Params) -> Vec<std::path::PathBuf> {
        target_path(params)
    }
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let g = input::<Groups>(inputs, 0, "groups")?;
        let path = target(params)?;
        let doc = json!({
            "eps": g.groups.first().map(|x| x.eps),
            "groups": g.groups.iter().map(|x| json!({
                "eps": x.eps,
                "separation": x.separation,
                "members": x.members.iter().map(match_json).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
        });
        write_json(path, &doc, Layout::Pretty, g.fingerprint())
    }
}

impl NodeKind for SaveNeighbours {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "save_neighbours",
            version: 1,
            doc: "Writes the k nearest neighbours of `knn` as one-line JSON: levels, finest first, each with eps and separation (mesh units), k, centres (vertex indices), and per centre its neighbours (vertex indices, nearest first) and their feature-space distances; shorter lists where fewer centres lie outside the separation.",
            inputs: vec![PortSpec::new("neighbours", port_type::NEIGHBOURS, "from `knn`")],
            outputs: vec![written_port()],
            params: vec![path_param()],
        }
    }
    fn has_effects(&self) -> bool {
        true
    }
    fn writes(&self, params: &Params) -> Vec<std::path::PathBuf> {
        target_path(params)
    }
    fn eval(&self, inputs: &[Value], params: &Params, _ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let n = input::<NeighboursValue>(inputs, 0, "neighbours")?;
        let path = target(params)?;
        let level = |l: &sample_descriptor::knn::Neighbours| {
            let lists = (0..l.centres.len()).map(|i| l.of(i));
            json!({
                "eps": l.eps,
                "separation": l.separation,
                "k": l.k,
                "centres": l.centres,
                "neighbours": lists.clone().map(|x| x.map(|(v, _)| v).collect::<Vec<_>>()).collect::<Vec<_>>(),
                "distances": lists.map(|x| x.map(|(_, d)| d).collect::<Vec<_>>()).collect::<Vec<_>>(),
            })
        };
        let doc = json!({ "levels": n.levels.iter().map(level).collect::<Vec<_>>() });
        write_json(path, &doc, Layout::Compact, n.fingerprint())
    }
}
