//! `render`: a PNG of a mesh by the CPU ray tracer (`sample-render`): vertex colours, or a
//! texture through UVs on the propagated regions, head light plus ambient; the camera fitted
//! to the mesh from a preset, or given by eye and target.

use std::sync::Arc;

use glam::Vec3;
use sample_descriptor::bvh::TriangleBvh;
use sample_engine::{Context, KindSpec, NodeKind, ParamSpec, Params, PortSpec, PortValue, Value, downcast};
use sample_render::{Camera, Preset, Scene, Settings, render};

use crate::files::{png, target, texture, texture_param, written_port};
use crate::port_type;
use crate::{MeshValue, Written};

pub(crate) struct Render;

fn vec3(params: &Params, name: &str) -> Result<Option<Vec3>, String> {
    let s = params.text(name)?.trim();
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

impl NodeKind for Render {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "render",
            version: 1,
            doc: "A PNG picture of a mesh, ray traced on the CPU: vertex colours or a texture, head light and ambient.",
            inputs: vec![PortSpec {
                name: "mesh",
                ty: port_type::MESH,
                doc: "what to show",
            }],
            outputs: vec![written_port()],
            params: vec![
                ParamSpec::path("path", "the PNG to write, relative to the graph file"),
                ParamSpec::text(
                    "view",
                    "iso",
                    "a camera fitted to the mesh: `front`, `side`, `top` or `iso`",
                ),
                ParamSpec::text(
                    "eye",
                    "",
                    "`x, y, z`: the camera's position (with `target`; overrides `view`)",
                ),
                ParamSpec::text("target", "", "`x, y, z`: the point looked at"),
                ParamSpec::float("fov", 35.0, 1.0..=170.0, "vertical field of view, degrees"),
                ParamSpec::int("width", 1024, 8..=8192, "pixels"),
                ParamSpec::int("height", 1024, 8..=8192, "pixels"),
                ParamSpec::float("ambient", 0.25, 0.0..=1.0, "the ambient share of the light"),
                texture_param(),
            ],
        }
    }
    crate::files::writes_path_reads_texture!();
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, String> {
        let m = downcast::<MeshValue>(&inputs[0]).ok_or("input `mesh` has the wrong type")?;
        let fov = params.float("fov")? as f32;
        let camera = match (vec3(params, "eye")?, vec3(params, "target")?) {
            (Some(eye), Some(target)) => Camera {
                eye,
                target,
                up: Vec3::Y,
                fov,
            },
            (None, None) => {
                let view = params.text("view")?;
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
            width: params.int("width")? as u32,
            height: params.int("height")? as u32,
            camera,
            ambient: params.float("ambient")? as f32,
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
