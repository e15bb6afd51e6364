//! The default scene: each triangle primitive decoded once in its own space (strips and fans
//! converted), then every node that instances it merged with its transform applied, with
//! bounds against scenes that instance a subtree exponentially often.

use super::*;

/// Bound on node visits, against scenes that instance a subtree exponentially often.
pub(super) const MAX_NODE_VISITS: usize = 1 << 20;
/// Bound on the merged mesh, against the same.
pub(super) const MAX_OUTPUT_VERTICES: usize = 1 << 28;

/// One primitive decoded in its own space, shared by every node that instances it.
pub(super) struct Prim {
    positions: Vec<Vec3>,
    normals: Option<Vec<Vec3>>,
    uvs: Option<Vec<Vec2>>,
    colors: Option<Vec<Vec3>>,
    fields: Vec<(String, Vec<f32>)>,
    triangles: Vec<[u32; 3]>,
}

pub(super) const F32: (ComponentType, bool) = (ComponentType::F32, false);
pub(super) const U8N: (ComponentType, bool) = (ComponentType::U8, true);
pub(super) const U16N: (ComponentType, bool) = (ComponentType::U16, true);

pub(super) fn vec3s(v: &View) -> Vec<Vec3> {
    (0..v.count)
        .map(|i| Vec3::new(v.component(i, 0), v.component(i, 1), v.component(i, 2)))
        .collect()
}

pub(super) fn decode_primitive(
    root: &Root,
    buffers: &[Vec<u8>],
    m: usize,
    p: usize,
    warnings: &mut Vec<String>,
) -> Parse<Option<Prim>> {
    let prim = &root.meshes[m].primitives[p];
    let place = format!("meshes[{m}].primitives[{p}]");
    let mode = match prim.mode {
        Checked::Valid(m) => m,
        Checked::Invalid => return Err(malformed(&place, "invalid mode")),
    };
    if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
        warnings.push(format!("{place}: {mode:?} primitive skipped (not triangles)"));
        return Ok(None);
    }
    let attr = |s: Semantic| prim.attributes.get(&Checked::Valid(s)).map(|i| i.value());
    let pos_index = attr(Semantic::Positions).ok_or_else(|| malformed(&place, "no POSITION attribute"))?;
    let pos = view(root, buffers, pos_index, &[Type::Vec3], &[F32], "POSITION")?;
    let positions = vec3s(&pos);
    if let Some(v) = positions.iter().position(|p| !p.is_finite()) {
        return Err(malformed(
            format!("{place}, vertex {v}"),
            format!("non-finite position {}", positions[v]),
        ));
    }
    let n = positions.len();
    let same_count = |v: &View, what: &str| {
        if v.count == n {
            Ok(())
        } else {
            Err(malformed(
                &place,
                format!("{what} has {} elements, POSITION has {n}", v.count),
            ))
        }
    };
    let normals = match attr(Semantic::Normals) {
        Some(i) => {
            let v = view(root, buffers, i, &[Type::Vec3], &[F32], "NORMAL")?;
            same_count(&v, "NORMAL")?;
            let normals = vec3s(&v);
            let bad = normals
                .iter()
                .filter(|q| !(q.is_finite() && q.length_squared() > 1e-12))
                .count();
            if bad > 0 {
                warnings.push(format!(
                    "{place}: {bad} of {} NORMAL values have zero length or are not finite \
                     (sample estimates its own normals from the faces)",
                    normals.len()
                ));
            }
            Some(normals)
        }
        None => None,
    };
    let uvs = match attr(Semantic::TexCoords(0)) {
        Some(i) => {
            let v = view(root, buffers, i, &[Type::Vec2], &[F32, U8N, U16N], "TEXCOORD_0")?;
            same_count(&v, "TEXCOORD_0")?;
            Some(
                (0..v.count)
                    .map(|k| Vec2::new(v.component(k, 0), v.component(k, 1)))
                    .collect(),
            )
        }
        None => None,
    };
    let colors = match attr(Semantic::Colors(0)) {
        Some(i) => {
            let v = view(
                root,
                buffers,
                i,
                &[Type::Vec3, Type::Vec4],
                &[F32, U8N, U16N],
                "COLOR_0",
            )?;
            same_count(&v, "COLOR_0")?;
            Some(vec3s(&v))
        }
        None => None,
    };
    let mut fields = Vec::new();
    for (sem, acc) in &prim.attributes {
        if let Checked::Valid(Semantic::Extras(name)) = sem {
            let v = view(root, buffers, acc.value(), &[Type::Scalar], &[F32], &format!("_{name}"))?;
            same_count(&v, name)?;
            fields.push((name.clone(), (0..v.count).map(|k| v.component(k, 0)).collect()));
        }
    }
    let indices: Vec<u32> = match prim.indices {
        Some(i) => {
            let idx = view(
                root,
                buffers,
                i.value(),
                &[Type::Scalar],
                &[
                    (ComponentType::U8, false),
                    (ComponentType::U16, false),
                    (ComponentType::U32, false),
                ],
                "indices",
            )?;
            (0..idx.count).map(|k| idx.index(k)).collect()
        }
        None => (0..n as u32).collect(),
    };
    let mut triangles = Vec::with_capacity(indices.len() / 3);
    match mode {
        Mode::Triangles => {
            if !indices.len().is_multiple_of(3) {
                warnings.push(format!(
                    "{place}: {} indices is not a multiple of 3; the rest ignored",
                    indices.len()
                ));
            }
            triangles.extend(indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        }
        Mode::TriangleStrip => strip(&indices, None, &mut triangles),
        _ => fan(&indices, &mut triangles),
    }
    if mode != Mode::Triangles && indices.len() < 3 {
        warnings.push(format!(
            "{place}: a {mode:?} of {} indices makes no triangle",
            indices.len()
        ));
    }
    for (f, t) in triangles.iter().enumerate() {
        if let Some(&bad) = t.iter().find(|&&i| i as usize >= n) {
            return Err(malformed(
                format!("{place}, face {f}"),
                format!("vertex index {bad} out of range ({n} vertices)"),
            ));
        }
    }
    Ok(Some(Prim {
        positions,
        normals,
        uvs,
        colors,
        fields,
        triangles,
    }))
}

pub(super) fn local_matrix(node: &js::Node) -> Mat4 {
    if let Some(m) = node.matrix {
        return Mat4::from_cols_array(&m);
    }
    let t = node.translation.map_or(Vec3::ZERO, Vec3::from_array);
    let r = node
        .rotation
        .map_or(Quat::IDENTITY, |q| Quat::from_array(q.0).normalize());
    let s = node.scale.map_or(Vec3::ONE, Vec3::from_array);
    Mat4::from_scale_rotation_translation(s, r, t)
}

pub(super) fn merge_scene(root: &Root, buffers: &[Vec<u8>]) -> Parse<RawMesh> {
    let mut raw = RawMesh::default();
    // Roots: the default scene, else the first scene, else every node no other node names.
    let roots: Vec<usize> = match root
        .scene
        .map(|s| s.value())
        .or(if root.scenes.is_empty() { None } else { Some(0) })
    {
        Some(s) => root
            .scenes
            .get(s)
            .ok_or_else(|| malformed("scene", format!("scene {s} does not exist")))?
            .nodes
            .iter()
            .map(|n| n.value())
            .collect(),
        None => {
            let mut child = vec![false; root.nodes.len()];
            for n in &root.nodes {
                for c in n.children.iter().flatten() {
                    if let Some(x) = child.get_mut(c.value()) {
                        *x = true;
                    }
                }
            }
            (0..root.nodes.len()).filter(|&i| !child[i]).collect()
        }
    };
    let mut cache: HashMap<(usize, usize), Option<Prim>> = HashMap::new();
    let mut instances: Vec<(Mat4, usize, usize)> = Vec::new();
    let mut visits = 0usize;
    let mut path: Vec<usize> = Vec::new();
    fn walk(
        root: &Root,
        node: usize,
        parent: Mat4,
        path: &mut Vec<usize>,
        visits: &mut usize,
        out: &mut Vec<(Mat4, usize, usize)>,
    ) -> Parse<()> {
        let place = format!("nodes[{node}]");
        let n = root
            .nodes
            .get(node)
            .ok_or_else(|| malformed(&place, "does not exist"))?;
        if path.contains(&node) {
            return Err(malformed(place, "the node hierarchy has a loop"));
        }
        *visits += 1;
        if *visits > MAX_NODE_VISITS {
            return Err(malformed(place, format!("more than {MAX_NODE_VISITS} node instances")));
        }
        let local = local_matrix(n);
        // A zero scale (or a singular matrix) would flatten the mesh to a plane, a line or a
        // point, with no normal to speak of; say which node's transform does it.
        let det = local.determinant();
        if !local.is_finite() || det == 0.0 || !det.is_finite() {
            let what = match (n.matrix, n.scale) {
                (Some(_), _) => "its `matrix` is singular or not finite".to_owned(),
                (None, Some(s)) => format!("its `scale` {s:?} has a zero or non-finite factor"),
                (None, None) => "its transform is not finite".to_owned(),
            };
            return Err(malformed(place, format!("{what}: the mesh would collapse")));
        }
        let world = parent * local;
        if let Some(m) = n.mesh {
            let mesh = root
                .meshes
                .get(m.value())
                .ok_or_else(|| malformed(&place, "its mesh does not exist"))?;
            for p in 0..mesh.primitives.len() {
                out.push((world, m.value(), p));
            }
        }
        path.push(node);
        for c in n.children.iter().flatten() {
            walk(root, c.value(), world, path, visits, out)?;
        }
        path.pop();
        Ok(())
    }
    for r in roots {
        walk(root, r, Mat4::IDENTITY, &mut path, &mut visits, &mut instances)?;
    }

    let (mut all_normals, mut all_uvs, mut all_colors) = (true, true, true);
    let mut field_names: Option<Vec<String>> = None;
    for &(_, m, p) in &instances {
        if let std::collections::hash_map::Entry::Vacant(e) = cache.entry((m, p)) {
            e.insert(decode_primitive(root, buffers, m, p, &mut raw.warnings)?);
        }
        if let Some(prim) = &cache[&(m, p)] {
            all_normals &= prim.normals.is_some();
            all_uvs &= prim.uvs.is_some();
            all_colors &= prim.colors.is_some();
            let names: Vec<String> = prim.fields.iter().map(|f| f.0.clone()).collect();
            field_names = Some(match field_names {
                None => names,
                Some(prev) => prev.into_iter().filter(|n| names.contains(n)).collect(),
            });
        }
    }
    let field_names = field_names.unwrap_or_default();
    let (mut normals, mut uvs, mut colors) = (Vec::new(), Vec::new(), Vec::new());
    let mut fields: Vec<Vec<f32>> = vec![Vec::new(); field_names.len()];
    let mut dropped = Vec::new();
    for &(world, m, p) in &instances {
        let Some(prim) = &cache[&(m, p)] else { continue };
        let base = raw.positions.len();
        if base + prim.positions.len() > MAX_OUTPUT_VERTICES {
            return Err(malformed(
                "scene",
                format!("instancing expands to more than {MAX_OUTPUT_VERTICES} vertices"),
            ));
        }
        raw.positions
            .extend(prim.positions.iter().map(|&q| world.transform_point3(q)));
        let normal_matrix = Mat3::from_mat4(world).inverse().transpose();
        let flip = world.determinant() < 0.0;
        raw.triangles.extend(prim.triangles.iter().map(|t| {
            let t = t.map(|i| i + base as u32);
            if flip { [t[0], t[2], t[1]] } else { t }
        }));
        if all_normals {
            // Untransformed instances keep their normals bit for bit (a file's own values).
            if world == Mat4::IDENTITY {
                normals.extend(prim.normals.iter().flatten());
            } else {
                normals.extend(
                    prim.normals
                        .iter()
                        .flatten()
                        .map(|&nn| (normal_matrix * nn).normalize_or_zero()),
                );
            }
        }
        if all_uvs {
            uvs.extend(prim.uvs.iter().flatten());
        }
        if all_colors {
            colors.extend(prim.colors.iter().flatten());
        }
        for (k, name) in field_names.iter().enumerate() {
            let f = prim
                .fields
                .iter()
                .find(|f| &f.0 == name)
                .expect("name in every primitive");
            fields[k].extend(&f.1);
        }
    }
    let any = |f: fn(&Prim) -> bool| cache.values().flatten().any(f);
    if !all_normals && any(|p| p.normals.is_some()) {
        dropped.push("NORMAL");
    }
    if !all_uvs && any(|p| p.uvs.is_some()) {
        dropped.push("TEXCOORD_0");
    }
    if !all_colors && any(|p| p.colors.is_some()) {
        dropped.push("COLOR_0");
    }
    if !dropped.is_empty() {
        raw.warnings.push(format!(
            "{} present on some primitives only; dropped",
            dropped.join(", ")
        ));
    }
    let has_any = !raw.positions.is_empty();
    raw.normals = (all_normals && has_any).then_some(normals);
    raw.uvs = (all_uvs && has_any).then_some(uvs);
    raw.colors = (all_colors && has_any).then_some(colors);
    raw.fields = field_names.into_iter().zip(fields).collect();
    if instances.is_empty() {
        raw.warnings.push("the scene has no meshes".into());
    }
    Ok(raw)
}
