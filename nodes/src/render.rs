//! `render`: a PNG of a mesh by the CPU ray tracer (`sample-render`): vertex colours, or a
//! texture through UVs on the propagated regions, head light plus ambient; the camera fitted
//! to the mesh from a preset, or given by eye and target.

use std::io::Cursor;
use std::sync::Arc;

use glam::Vec3;
use image::RgbImage;
use sample_descriptor::bvh::TriangleBvh;
use sample_engine::{
    Context, Fingerprint, KindSpec, NodeKind, ParamKind, ParamSpec, ParamValue, Params, PortSpec, PortValue, Value,
    downcast, fingerprint_of,
};
use sample_render::{Camera, Preset, Scene, Settings, checker, render};

use crate::save::{target, written_port};
use crate::{MeshValue, Written};

pub(crate) struct Render;

fn vec3(params: &Params, name: &str) -> Result<Option<Vec3>, String> {
    let s = params.text(name).unwrap_or("").trim();
    if s.is_empty() {
        return Ok(None);
    }
    let parts: Vec<f32> = s
        .split(',')
        .map(|x| x.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("parameter `{name}`: `{s}` is not `x, y, z`"))?;
    match parts[..] {
        [x, y, z] if x.is_finite() && y.is_finite() && z.is_finite() => Ok(Some(Vec3::new(x, y, z))),
        _ => Err(format!(
            "parameter `{name}`: `{s}` is not three finite numbers `x, y, z`"
        )),
    }
}

/// The texture a UV-mapped mesh is shown (or saved) with: the file given, or the checker.
pub(crate) fn texture(params: &Params) -> Result<RgbImage, String> {
    match params.text("texture").filter(|t| !t.is_empty()) {
        None => Ok(checker(512)),
        Some(path) => image::open(path)
            .map(|i| i.to_rgb8())
            .map_err(|e| format!("{path}: cannot read the texture: {e}")),
    }
}

/// An image as PNG bytes.
pub(crate) fn png(image: &RgbImage) -> Result<Vec<u8>, String> {
    let mut bytes = Vec::new();
    image
        .write_to(&mut Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| e.to_string())?;
    Ok(bytes)
}

/// The texture file a node reads, for `sample watch`.
pub(crate) fn texture_reads(params: &Params) -> Vec<std::path::PathBuf> {
    crate::save::named_file(params, "texture")
}

/// The texture file's content, for the cache key of a node that reads it.
pub(crate) fn texture_fingerprint(params: &Params) -> Result<Option<Fingerprint>, String> {
    match params.text("texture").filter(|t| !t.is_empty()) {
        None => Ok(None),
        Some(p) => {
            let bytes = sample_mesh_io::read_regular_file(std::path::Path::new(p)).map_err(|e| e.to_string())?;
            Ok(Some(fingerprint_of(&bytes[..])))
        }
    }
}

pub(crate) fn texture_param() -> ParamSpec {
    ParamSpec {
        name: "texture",
        kind: ParamKind::Path,
        default: ParamValue::Path(String::new()),
        doc: "an image for UV-mapped meshes (PNG; empty: a built-in checker)",
    }
}

fn float_param(name: &'static str, default: f64, min: f64, max: f64, doc: &'static str) -> ParamSpec {
    ParamSpec {
        name,
        kind: ParamKind::Float { min, max },
        default: ParamValue::Float(default),
        doc,
    }
}

impl NodeKind for Render {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "render",
            version: 1,
            doc: "A PNG picture of a mesh, ray traced on the CPU: vertex colours or a texture, head light and ambient.",
            inputs: vec![PortSpec {
                name: "mesh",
                ty: "Mesh",
                doc: "what to show",
            }],
            outputs: vec![written_port()],
            params: vec![
                ParamSpec {
                    name: "path",
                    kind: ParamKind::Path,
                    default: ParamValue::Path(String::new()),
                    doc: "the PNG to write, relative to the graph file",
                },
                ParamSpec {
                    name: "view",
                    kind: ParamKind::Text,
                    default: ParamValue::Text("iso".into()),
                    doc: "a camera fitted to the mesh: `front`, `side`, `top` or `iso`",
                },
                ParamSpec {
                    name: "eye",
                    kind: ParamKind::Text,
                    default: ParamValue::Text(String::new()),
                    doc: "`x, y, z`: the camera's position (with `target`; overrides `view`)",
                },
                ParamSpec {
                    name: "target",
                    kind: ParamKind::Text,
                    default: ParamValue::Text(String::new()),
                    doc: "`x, y, z`: the point looked at",
                },
                float_param("fov", 35.0, 1.0, 170.0, "vertical field of view, degrees"),
                ParamSpec {
                    name: "width",
                    kind: ParamKind::Int { min: 8, max: 8192 },
                    default: ParamValue::Int(1024),
                    doc: "pixels",
                },
                ParamSpec {
                    name: "height",
                    kind: ParamKind::Int { min: 8, max: 8192 },
                    default: ParamValue::Int(1024),
                    doc: "pixels",
                },
                float_param("ambient", 0.25, 0.0, 1.0, "the ambient share of the light"),
                texture_param(),
            ],
        }
    }
    fn has_effects(&self) -> bool {
        true
    }
    fn writes(&self, params: &Params) -> Vec<std::path::PathBuf> {
        crate::save::target_path(params)
    }
    fn reads(&self, params: &Params) -> Vec<std::path::PathBuf> {
        crate::render::texture_reads(params)
    }
    fn external_fingerprint(&self, params: &Params) -> Result<Option<sample_engine::Fingerprint>, String> {
        crate::render::texture_fingerprint(params)
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, String> {
        let m = downcast::<MeshValue>(&inputs[0]).ok_or("input `mesh` has the wrong type")?;
        let fov = params.float("fov").unwrap_or(35.0) as f32;
        let camera = match (vec3(params, "eye")?, vec3(params, "target")?) {
            (Some(eye), Some(target)) => Camera {
                eye,
                target,
                up: Vec3::Y,
                fov,
            },
            (None, None) => {
                let view = params.text("view").unwrap_or("iso");
                let preset = Preset::parse(view)
                    .ok_or_else(|| format!("parameter `view`: `{view}` is not front, side, top or iso"))?;
                Camera::fit(&m.mesh, preset, fov)
            }
            _ => return Err("parameters `eye` and `target` go together".into()),
        };
        let tex = if m.mesh.uvs().is_some() {
            Some(texture(params)?)
        } else {
            None
        };
        ctx.check()?;
        let bvh = TriangleBvh::build(&m.mesh);
        let scene = Scene {
            bvh: &bvh,
            texture: tex.as_ref(),
            textured: m.mesh.field("region"),
        };
        let settings = Settings {
            width: params.int("width").unwrap_or(1024) as u32,
            height: params.int("height").unwrap_or(1024) as u32,
            camera,
            ambient: params.float("ambient").unwrap_or(0.25) as f32,
            background: [255, 255, 255],
        };
        let png = png(&render(&m.mesh, &scene, &settings))?;
        let path = target(params)?;
        sample_mesh_io::write_atomically(&path, &png).map_err(|e| e.to_string())?;
        let mut content = sample_engine::value::FingerprintHasher::default();
        std::hash::Hash::hash(&m.fingerprint(), &mut content);
        std::hash::Hash::hash(&png, &mut content);
        Ok(vec![Arc::new(Written::of_bytes(path, content.finish128(), &png))])
    }
}
