//! `render`, `render_matches` and `render_groups`: a PNG of a mesh by the CPU ray tracer (`sample-render`):
//! vertex colours, or a texture through UVs on the propagated regions, head light plus
//! ambient; the camera fitted to the mesh from a view named relative to its up axis
//! (detected, or set), or given by eye and target; optionally a colour legend for a field.
//! `render_matches` also rings the query (red, doubled) and every match (with its rank);
//! `render_groups` rings every member of every group of `repeats` (with its group's number).

use std::sync::Arc;

use glam::Vec3;
use sample_descriptor::bvh::TriangleBvh;
use sample_engine::value::Fingerprint;
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, PortValue, Value, input};
use sample_render::{
    Camera, Legend, Mark, Preset, Scene, Settings, draw_legend, draw_marks, parse_up, ramp, render_with_progress,
};

use crate::files::{png, target, texture, texture_param, written_port};
use crate::port_type;
use crate::{Groups, Matches, MeshValue, Written};

pub(crate) struct Render;

pub(crate) struct RenderMatches;

pub(crate) struct RenderGroups;

fn vec3(params: &Params, name: &str) -> Result<Option<Vec3>, NodeError> {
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
        _ => Err(format!("parameter `{name}`: `{s}` is not three finite numbers `x, y, z`").into()),
    }
}

/// The parameters both kinds take.
fn picture_params() -> Vec<ParamSpec> {
    vec![
        ParamSpec::path("path", "the PNG to write, relative to the graph file"),
        ParamSpec::text(
            "view",
            "iso",
            "a camera fitted to the whole mesh: `front`, `side`, `top` (down the up axis) or `iso`",
        ),
        ParamSpec::text(
            "up",
            "auto",
            "the mesh's up axis: `x`, `y`, `z` (a sign allowed), or `auto`: z where most of the area faces along z (CAD parts), else y",
        ),
        ParamSpec::text(
            "eye",
            "",
            "`x, y, z` in mesh units: the camera's position (with `target`; overrides `view`)",
        ),
        ParamSpec::text("target", "", "`x, y, z` in mesh units: the point looked at"),
        ParamSpec::float("fov", 35.0, 1.0..=170.0, "vertical field of view, degrees"),
        ParamSpec::int("width", 1024, 8..=8192, "pixels"),
        ParamSpec::int("height", 1024, 8..=8192, "pixels"),
        ParamSpec::float("ambient", 0.25, 0.0..=1.0, "the ambient share of the light"),
        ParamSpec::text(
            "legend",
            "",
            "a field to draw a colour legend for (as `colorize` coloured it); empty: none",
        ),
        ParamSpec::bool(
            "legend_rank",
            true,
            "the legend's colours follow the field's rank (as `colorize`'s default), not its value",
        ),
        texture_param(),
    ]
}

/// The legend's five values for a field coloured by rank or by value.
fn legend(mesh: &sample_mesh::Mesh, name: &str, by_rank: bool) -> Result<Legend, NodeError> {
    let f = mesh
        .field(name)
        .ok_or_else(|| format!("parameter `legend`: the mesh has no field `{name}`"))?;
    let mut finite: Vec<f32> = f.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.is_empty() {
        return Err(format!("parameter `legend`: field `{name}` has no finite value").into());
    }
    finite.sort_by(f32::total_cmp);
    let (lo, hi) = (finite[0], finite[finite.len() - 1]);
    let ticks = std::array::from_fn(|k| {
        let t = k as f32 / 4.0;
        if by_rank {
            finite[((finite.len() - 1) as f32 * t).round() as usize]
        } else {
            lo + (hi - lo) * t
        }
    });
    Ok(Legend {
        name: if by_rank {
            format!("{name} (by rank)")
        } else {
            name.to_owned()
        },
        ticks,
    })
}

/// Renders the picture, draws the marks and the legend, writes the PNG.
fn picture(
    m: &MeshValue,
    marks: Option<(Vec<Mark>, Fingerprint)>,
    params: &Params,
    ctx: &Context<'_>,
) -> Result<Vec<Value>, NodeError> {
    let fov = params.float("fov")? as f32;
    let camera = match (vec3(params, "eye")?, vec3(params, "target")?) {
        (Some(eye), Some(target)) => Camera {
            eye,
            target,
            up: parse_up(params.text("up")?, &m.mesh).unwrap_or(Vec3::Y),
            fov,
        },
        (None, None) => {
            let view = params.text("view")?;
            let preset = Preset::parse(view)
                .ok_or_else(|| format!("parameter `view`: `{view}` is not front, side, top or iso"))?;
            let up_text = params.text("up")?;
            let up = parse_up(up_text, &m.mesh)
                .ok_or_else(|| format!("parameter `up`: `{up_text}` is not x, y, z (with a sign) or auto"))?;
            Camera::fit(&m.mesh, preset, up, fov)
        }
        _ => return Err("parameters `eye` and `target` go together".into()),
    };
    let tex = if m.mesh.uvs().is_some() {
        Some(texture(params)?)
    } else {
        None
    };
    let legend = match params.text("legend")? {
        "" => None,
        name => Some(legend(&m.mesh, name, params.bool("legend_rank")?)?),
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
    let mut image = render_with_progress(&m.mesh, &scene, &settings, &|f| {
        ctx.progress(f);
        !ctx.is_cancelled()
    })
    .ok_or(NodeError::Cancelled)?;
    if let Some((all, _)) = &marks {
        draw_marks(&mut image, all, &camera, &bvh);
    }
    if let Some(legend) = &legend {
        draw_legend(&mut image, legend, ramp);
    }
    let png = png(&image)?;
    let path = target(params)?;
    sample_mesh_io::write_atomically(&path, &png).map_err(|e| e.to_string())?;
    let mut content = sample_engine::value::FingerprintHasher::default();
    std::hash::Hash::hash(&m.fingerprint(), &mut content);
    if let Some((_, marked)) = marks {
        std::hash::Hash::hash(&marked, &mut content);
    }
    std::hash::Hash::hash(&png, &mut content);
    Ok(vec![Arc::new(Written::of_bytes(path, content.finish128(), &png))])
}

impl NodeKind for Render {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "render",
            version: 2,
            doc: "A PNG picture of a mesh, ray traced on the CPU: vertex colours or a texture, head light and ambient, a view named relative to the up axis, an optional colour legend.",
            inputs: vec![PortSpec::new("mesh", port_type::MESH, "what to show")],
            outputs: vec![written_port()],
            params: picture_params(),
        }
    }
    crate::files::writes_path_reads_texture!();
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let m = input::<MeshValue>(inputs, 0, "mesh")?;
        picture(m, None, params, ctx)
    }
}

impl NodeKind for RenderMatches {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "render_matches",
            version: 1,
            doc: "`render` with the query ringed in red and every match ringed with its rank (rings of radius eps; dashed where the surface hides the centre).",
            inputs: vec![
                PortSpec::new(
                    "mesh",
                    port_type::MESH,
                    "what to show (the distances, a propagated mesh)",
                ),
                PortSpec::new("matches", port_type::MATCHES, "from `similar`"),
            ],
            outputs: vec![written_port()],
            params: picture_params(),
        }
    }
    crate::files::writes_path_reads_texture!();
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let m = input::<MeshValue>(inputs, 0, "mesh")?;
        let matches = input::<Matches>(inputs, 1, "matches")?;
        let ring = |centre: Vec3, rank| Mark {
            centre,
            radius: matches.eps,
            rank,
        };
        let mut all: Vec<Mark> = matches
            .matches
            .iter()
            .enumerate()
            .map(|(r, x)| ring(x.position, Some(r as u32 + 1)))
            .collect();
        all.push(ring(matches.query_position, None));
        picture(m, Some((all, matches.fingerprint())), params, ctx)
    }
}

impl NodeKind for RenderGroups {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "render_groups",
            version: 2,
            doc: "`render` with every member of the first `groups` groups of `repeats` ringed and labelled with its group's number (1: the largest; rings of radius the group's eps, dashed where the surface hides the centre; a label that would overlap another is left out).",
            inputs: vec![
                PortSpec::new(
                    "mesh",
                    port_type::MESH,
                    "what to show (`repeats`' mesh, coloured by group)",
                ),
                PortSpec::new("groups", port_type::GROUPS, "from `repeats`"),
            ],
            outputs: vec![written_port()],
            params: {
                let mut params = picture_params();
                params.push(ParamSpec::int(
                    "groups",
                    12,
                    0..=i64::from(u32::MAX),
                    "ring the members of this many groups, the largest first (0: every group); the others are still coloured",
                ));
                params
            },
        }
    }
    crate::files::writes_path_reads_texture!();
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let m = input::<MeshValue>(inputs, 0, "mesh")?;
        let groups = input::<Groups>(inputs, 1, "groups")?;
        let ringed = match params.int("groups")? {
            0 => usize::MAX,
            n => usize::try_from(n).unwrap_or(usize::MAX),
        };
        let all: Vec<Mark> = groups
            .groups
            .iter()
            .take(ringed)
            .enumerate()
            .flat_map(|(g, group)| {
                group.members.iter().map(move |x| Mark {
                    centre: x.position,
                    radius: group.eps,
                    rank: Some(g as u32 + 1),
                })
            })
            .collect();
        picture(m, Some((all, groups.fingerprint())), params, ctx)
    }
}
