//! `sample info FILE...`: per file, the format, counts, bounding box and topology statistics,
//! as text or as a JSON array. Exit code 0 when every file loaded, 1 otherwise, with a
//! `path: reason` line on stderr for each failure.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use serde_json::{Value, json};

/// `X,Y,Z` as a point, or the reason it is not one.
fn parse_point(text: &str) -> Result<glam::Vec3, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let numbers: Option<Vec<f32>> = parts
        .iter()
        .map(|p| p.parse::<f32>().ok().filter(|x| x.is_finite()))
        .collect();
    match numbers.as_deref() {
        Some(&[x, y, z]) => Ok(glam::Vec3::new(x, y, z)),
        _ => Err(format!(
            "--pick `{text}`: expected three finite numbers X,Y,Z (mesh units)"
        )),
    }
}

fn describe(path: &std::path::Path, pick: Option<glam::Vec3>) -> Result<(Value, Vec<String>), String> {
    let loaded = sample_mesh_io::load(path).map_err(|e| e.to_string())?;
    let mesh = &loaded.mesh;
    let stats = mesh.stats();
    let bbox = mesh
        .bounding_box()
        .map(|b| json!([b.min.to_array(), b.max.to_array()]))
        .unwrap_or(Value::Null);
    let mut warnings = loaded.warnings.clone();
    let problems = [
        (
            stats.duplicate_faces,
            "duplicate faces (the same three vertices as another face): their edges look closed",
            "a `clean` node removes them",
        ),
        (
            stats.degenerate_faces,
            "degenerate faces (a repeated vertex or no area)",
            "a `clean` node removes them",
        ),
        (
            stats.nonmanifold_edges,
            "non-manifold edges (more than two faces on one edge)",
            "a `clean` node splits them",
        ),
        (
            stats.nonmanifold_vertices,
            "non-manifold vertices (sheets touching at a point)",
            "a `clean` node splits them",
        ),
        (
            stats.inconsistent_edges,
            "edges whose two faces run along them the same way (a face wound the other way round, or a duplicate)",
            "",
        ),
        (
            stats.isolated_vertices,
            "vertices on no face",
            "a `clean` node removes them",
        ),
        (
            stats.duplicate_positions,
            "vertices at exactly the position of another (the mesh is not welded there)",
            "a `clean` node with `weld: true` merges them",
        ),
    ];
    for (count, what, hint) in problems {
        if count > 0 {
            let hint = if hint.is_empty() {
                String::new()
            } else {
                format!("; {hint}")
            };
            warnings.push(format!("{count} {what}{hint}"));
        }
    }
    let picked = pick.and_then(|p| {
        let found = mesh.pick(p)?;
        let v = found.vertex as usize;
        let at = mesh.positions()[v];
        let coincident: Vec<usize> = (0..mesh.vertex_count())
            .filter(|&u| u != v && mesh.positions()[u] == at)
            .collect();
        Some(json!({
            "coincident_vertices": coincident,
            "point": p.to_array(),
            "vertex": found.vertex,
            "vertex_position": mesh.positions()[v].to_array(),
            "surface_point": found.surface_point.to_array(),
            "surface_distance": found.surface_distance,
            "vertex_distance": mesh.positions()[v].distance(p),
        }))
    });
    let mut value = json!({
        "path": path.display().to_string(),
        "format": loaded.format.to_string(),
        "vertices": mesh.vertex_count(),
        "faces": mesh.triangle_count(),
        "components": stats.components,
        "boundary_edges": stats.boundary_edges,
        "nonmanifold_edges": stats.nonmanifold_edges,
        "degenerate_faces": stats.degenerate_faces,
        "isolated_vertices": stats.isolated_vertices,
        "duplicate_positions": stats.duplicate_positions,
        "duplicate_faces": stats.duplicate_faces,
        "inconsistent_edges": stats.inconsistent_edges,
        "nonmanifold_vertices": stats.nonmanifold_vertices,
        "bbox": bbox,
        "diagonal": mesh.diagonal(),
        "normals": mesh.normals().is_some(),
        "uvs": mesh.uvs().is_some(),
        "colors": mesh.colors().is_some(),
        "fields": mesh.fields().keys().collect::<Vec<_>>(),
        "texture": loaded.texture.as_ref().map(|t| t.display().to_string()),
        "warnings": warnings,
    });
    if let Some(picked) = picked {
        value["pick"] = picked;
    }
    Ok((value, warnings))
}

pub(crate) fn run(files: &[PathBuf], as_json: bool, pick: Option<&str>) -> ExitCode {
    let pick = match pick.map(parse_point).transpose() {
        Ok(p) => p,
        Err(message) => {
            eprintln!("error: {message}");
            return ExitCode::from(2);
        }
    };
    let mut all_ok = true;
    let mut out = Vec::new();
    let stdout = std::io::stdout();
    let mut stdout = stdout.lock();
    for path in files {
        match describe(path, pick) {
            Ok((value, warnings)) => {
                for w in &warnings {
                    eprintln!("{}: warning: {w}", path.display());
                }
                if as_json {
                    out.push(value);
                } else {
                    let _ = writeln!(stdout, "{}", text(&value));
                }
            }
            Err(message) => {
                all_ok = false;
                eprintln!("error: {message}");
                if as_json {
                    out.push(json!({"path": path.display().to_string(), "error": message}));
                }
            }
        }
    }
    if as_json {
        let _ = writeln!(stdout, "{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    }
    if all_ok { ExitCode::SUCCESS } else { ExitCode::FAILURE }
}

fn text(v: &Value) -> String {
    let bbox = &v["bbox"];
    let mut attrs: Vec<&str> = ["normals", "uvs", "colors"]
        .into_iter()
        .filter(|k| v[*k].as_bool() == Some(true))
        .collect();
    let fields: Vec<String> = v["fields"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|f| f.as_str().map(str::to_owned))
        .collect();
    let field_text = fields.join(", ");
    if !fields.is_empty() {
        attrs.push(&field_text);
    }
    let texture = match v["texture"].as_str() {
        Some(t) => format!("\n  texture               {t}"),
        None => String::new(),
    };
    let pick = match &v["pick"] {
        Value::Null => String::new(),
        p => {
            let also = match p["coincident_vertices"].as_array() {
                Some(others) if !others.is_empty() => format!(
                    "\n                        also at this position (the mesh is not welded there): vertices {}",
                    others.iter().map(Value::to_string).collect::<Vec<_>>().join(", ")
                ),
                _ => String::new(),
            };
            format!(
                "\n  pick                  vertex {} at {}: the surface is {} from {} (at {}), the vertex {}{also}",
                p["vertex"],
                short(&p["vertex_position"]),
                short(&p["surface_distance"]),
                short(&p["point"]),
                short(&p["surface_point"]),
                short(&p["vertex_distance"])
            )
        }
    };
    format!(
        "{path}\n  format                {format}\n  vertices              {vertices}\n  faces                 {faces}\n  bounding box          {min} .. {max}\n  diagonal              {diag}\n  components            {components}\n  boundary edges        {boundary}\n  non-manifold edges    {nonmanifold}\n  non-manifold vertices {nm_vertices}\n  inconsistent edges    {inconsistent}\n  degenerate faces      {degenerate}\n  duplicate faces       {dup_faces}\n  isolated vertices     {isolated}\n  duplicate positions   {dup_positions}\n  attributes            {attrs}{texture}{pick}",
        path = v["path"].as_str().unwrap_or(""),
        format = v["format"].as_str().unwrap_or(""),
        vertices = v["vertices"],
        faces = v["faces"],
        min = short(&bbox[0]),
        max = short(&bbox[1]),
        diag = short(&v["diagonal"]),
        components = v["components"],
        boundary = v["boundary_edges"],
        nonmanifold = v["nonmanifold_edges"],
        degenerate = v["degenerate_faces"],
        nm_vertices = v["nonmanifold_vertices"],
        inconsistent = v["inconsistent_edges"],
        dup_faces = v["duplicate_faces"],
        isolated = v["isolated_vertices"],
        dup_positions = v["duplicate_positions"],
        attrs = if attrs.is_empty() {
            "none".to_owned()
        } else {
            attrs.join(", ")
        },
    )
}

/// A number or a list of numbers as the shortest text that reads back as the same `f32`
/// (the JSON holds them widened to `f64`).
fn short(v: &Value) -> String {
    match v {
        Value::Number(n) => n.as_f64().map_or_else(|| n.to_string(), |x| (x as f32).to_string()),
        Value::Array(items) => format!("[{}]", items.iter().map(short).collect::<Vec<_>>().join(", ")),
        other => other.to_string(),
    }
}
