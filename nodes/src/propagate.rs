//! `propagate`: an exemplar field carried onto every match of `similar` (and the exemplar
//! itself): UVs (the same texture on every match), displacements (the edit replicated, normals
//! recomputed), colours or a scalar field. The output mesh also has a `region` field (0 outside
//! every region, 1 on the exemplar, k + 2 on match k) and a `fallback` field (1 where the value
//! came from the nearest exemplar vertex because the point fell outside the projected patch).
//! Vertices outside every region keep UV (0, 0).

use std::sync::Arc;

use glam::{Vec2, Vec3};
use sample_engine::{Context, KindSpec, NodeError, NodeKind, ParamSpec, Params, PortSpec, Value, input};
use sample_propagate::transfer::{PlaneLocator, Source, Target, assign, interpolate};

use crate::exemplar::vertex_frame;
use crate::port_type;
use crate::{ExemplarValue, FieldKind, FieldValue, FramesValue, Matches, MeshValue, PortValue};

pub(crate) struct Propagate;

impl NodeKind for Propagate {
    fn spec(&self) -> KindSpec {
        KindSpec {
            id: "propagate",
            version: 2,
            doc: "Carries an exemplar field (UVs, displacement, colours, scalars) onto every match.",
            inputs: vec![
                PortSpec::new("heightmaps", port_type::FRAMES, "the mesh with its frames"),
                PortSpec::new("exemplar", port_type::EXEMPLAR, "from `exemplar`"),
                PortSpec::new(
                    "field",
                    port_type::FIELD,
                    "from `parameterize`, `displace` or `edit_difference`",
                ),
                PortSpec::new("matches", port_type::MATCHES, "from `similar`"),
            ],
            outputs: vec![PortSpec::new(
                "mesh",
                port_type::MESH,
                "the mesh with the field applied, and `region` and `fallback` fields",
            )],
            params: vec![ParamSpec::bool(
                "exemplar_too",
                true,
                "apply the field on the exemplar region as well",
            )],
        }
    }
    fn eval(&self, inputs: &[Value], params: &Params, ctx: &Context<'_>) -> Result<Vec<Value>, NodeError> {
        let h = input::<FramesValue>(inputs, 0, "heightmaps")?;
        let e = input::<ExemplarValue>(inputs, 1, "exemplar")?;
        let f = input::<FieldValue>(inputs, 2, "field")?;
        let m = input::<Matches>(inputs, 3, "matches")?;
        if f.exemplar != e.fingerprint() {
            return Err("the field was made on another exemplar than the one given".into());
        }
        if h.mesh_fp != e.mesh_fp {
            return Err("the exemplar lies on another mesh than the heightmaps'".into());
        }
        let mesh = &h.mesh;
        let level = h.level(m.level as usize)?;
        let mut targets = Vec::new();
        if params.bool("exemplar_too")? {
            targets.push(Target {
                centre: m.query,
                frame: e.frame,
                angle: 0.0,
                mirrored: false,
            });
        }
        let first_match = targets.len();
        for x in &m.matches {
            targets.push(Target {
                centre: x.vertex,
                frame: vertex_frame(h, level, x.vertex as usize)?,
                angle: x.angle,
                mirrored: x.mirrored,
            });
        }
        let positions: Vec<Vec3> = e.patch.vertices.iter().map(|&v| mesh.positions()[v as usize]).collect();
        let locator = PlaneLocator::new(&e.frame, &positions, &e.patch);
        ctx.check()?;
        let adjacency = mesh.vertex_faces();
        let assigned = assign(mesh, &adjacency, &locator, &targets, e.radius);
        ctx.check()?;
        let n = mesh.vertex_count();
        let dim = f.kind.dim();
        let mut region = vec![0f32; n];
        let mut fallback = vec![0f32; n];
        let mut out = (**mesh).clone();
        let mut uvs = vec![Vec2::ZERO; n];
        let mut moved = mesh.positions().to_vec();
        let mut colors = mesh
            .colors()
            .map_or_else(|| vec![Vec3::splat(0.78); n], <[Vec3]>::to_vec);
        let mut scalar = match &f.kind {
            FieldKind::Scalar(name) => mesh.field(name).map_or_else(|| vec![0.0; n], <[f32]>::to_vec),
            _ => Vec::new(),
        };
        for a in &assigned {
            let v = a.vertex as usize;
            let k = a.target as usize;
            region[v] = if k < first_match {
                1.0
            } else {
                (k - first_match + 2) as f32
            };
            fallback[v] = f32::from(u8::from(matches!(a.source, Source::Nearest(_))));
            let value = interpolate(&f.values, dim, &a.source);
            match &f.kind {
                // The unit disc to texture space [0, 1]^2.
                FieldKind::Uv => uvs[v] = (Vec2::new(value[0], value[1]) + Vec2::ONE) / 2.0,
                FieldKind::Displacement => {
                    moved[v] += targets[k].carry_vector(Vec3::new(value[0], value[1], value[2]));
                }
                FieldKind::Color => colors[v] = Vec3::new(value[0], value[1], value[2]),
                FieldKind::Scalar(_) => scalar[v] = value[0],
            }
        }
        match &f.kind {
            FieldKind::Uv => out.set_uvs(Some(uvs)).map_err(|x| x.to_string())?,
            FieldKind::Displacement => {
                out = out.with_positions(moved).map_err(|x| x.to_string())?;
                let normals = out.area_weighted_normals(&out.vertex_faces());
                out.set_normals(Some(normals)).map_err(|x| x.to_string())?;
            }
            FieldKind::Color => out.set_colors(Some(colors)).map_err(|x| x.to_string())?,
            FieldKind::Scalar(name) => out.set_field(name, scalar).map_err(|x| x.to_string())?,
        }
        out.set_field("region", region).map_err(|x| x.to_string())?;
        out.set_field("fallback", fallback).map_err(|x| x.to_string())?;
        Ok(vec![Arc::new(MeshValue::new(out))])
    }
}
