//! The propagation examples end to end: the texture lands on the exemplar and every match with
//! valid UVs and an OBJ + MTL + texture and a GLB; the crater and the edited copy's edit are
//! replicated onto every match and nowhere else; an exemplar that is not a disc is refused
//! with the reason.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use crate::run::graphs_copy;
use crate::support::run_sample;

fn run_graph(graph: &Path, extra: &[&str]) -> std::process::Output {
    let mut args: Vec<&std::ffi::OsStr> = vec!["run".as_ref(), graph.as_os_str()];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    run_sample(&args, Duration::from_secs(300))
}

/// Vertices per region id (0 = outside).
fn regions(mesh: &sample_mesh::Mesh) -> BTreeMap<u32, usize> {
    let mut out = BTreeMap::new();
    for &r in mesh.field("region").expect("a region field") {
        *out.entry(r as u32).or_default() += 1;
    }
    out
}

#[test]
fn texture_scales_maps_the_texture_onto_the_exemplar_and_every_match() {
    let (_dir, graphs) = graphs_copy();
    let out = run_graph(&graphs.join("texture_scales.ron"), &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let glb = sample_mesh_io::load(&graphs.join("out/texture_scales.glb"))
        .unwrap()
        .mesh;
    let r = regions(&glb);
    // The exemplar (1) and the 7 matches (2..=8), each a region of many vertices.
    assert_eq!(
        r.keys().copied().collect::<Vec<_>>(),
        (0..=8).collect::<Vec<u32>>(),
        "{r:?}"
    );
    let sizes: Vec<usize> = (1..=8).map(|k| r[&k]).collect();
    let (lo, hi) = (*sizes.iter().min().unwrap(), *sizes.iter().max().unwrap());
    assert!(lo > 50 && hi < 2 * lo, "region sizes {sizes:?}");
    let uvs = glb.uvs().expect("TEXCOORD_0");
    let region = glb.field("region").unwrap();
    for (uv, &k) in uvs.iter().zip(region) {
        if k > 0.0 {
            assert!(
                uv.x >= -1e-4 && uv.x <= 1.0001 && uv.y >= -1e-4 && uv.y <= 1.0001,
                "{uv}"
            );
        }
    }
    // OBJ + MTL + texture.
    let mtl = std::fs::read_to_string(graphs.join("out/texture_scales.mtl")).unwrap();
    assert!(mtl.contains("map_Kd texture_scales_texture.png"), "{mtl}");
    assert!(graphs.join("out/texture_scales_texture.png").is_file());
    let obj = sample_mesh_io::load(&graphs.join("out/texture_scales.obj"))
        .unwrap()
        .mesh;
    assert_eq!(obj.vertex_count(), glb.vertex_count());
    assert!(obj.uvs().is_some());
    let png = std::fs::read(graphs.join("out/texture_scales.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

#[test]
fn a_crater_and_an_edited_copys_edit_are_replicated_onto_every_match_only() {
    let (_dir, graphs) = graphs_copy();
    let original = sample_mesh_io::load(&graphs.join("meshes/keys.ply")).unwrap().mesh;
    let edited = sample_mesh_io::load(&graphs.join("meshes/keys_edited.ply"))
        .unwrap()
        .mesh;
    for (graph, result) in [
        ("detail_transfer.ron", "out/detail_transfer.ply"),
        ("edit_transfer.ron", "out/edit_transfer.ply"),
    ] {
        let out = run_graph(&graphs.join(graph), &[]);
        assert!(
            out.status.success(),
            "{graph}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let moved = sample_mesh_io::load(&graphs.join(result)).unwrap().mesh;
        let region = moved.field("region").unwrap();
        // Largest displacement per region; nothing moves outside every region.
        let mut largest: BTreeMap<u32, f32> = BTreeMap::new();
        for ((a, b), &k) in original.positions().iter().zip(moved.positions()).zip(region) {
            let d = a.distance(*b);
            if k == 0.0 {
                assert_eq!(d, 0.0, "{graph}: a vertex outside every region moved");
            } else {
                let e = largest.entry(k as u32).or_default();
                *e = e.max(d);
            }
        }
        assert_eq!(largest.len(), 8, "{graph}: {largest:?}");
        let exemplar = largest[&1];
        for (k, d) in &largest {
            assert!(
                *d > 0.6 * exemplar && *d < 1.5 * exemplar,
                "{graph}: region {k} moved at most {d}, the exemplar {exemplar}"
            );
        }
        if graph == "edit_transfer.ron" {
            // On the exemplar itself the edit is reproduced exactly.
            let worst = moved
                .positions()
                .iter()
                .zip(edited.positions())
                .zip(region)
                .filter(|(_, k)| **k == 1.0)
                .map(|((m, e), _)| m.distance(*e))
                .fold(0f32, f32::max);
            assert!(worst < 1e-4, "the exemplar's edit reproduced within {worst}");
        }
    }
}

#[test]
fn an_exemplar_that_is_not_a_disc_is_refused_with_the_reason() {
    let (_dir, graphs) = graphs_copy();
    // On the bundled pinion (a closed part) a radius of 100 eps around a tooth's vertex takes
    // in the whole part, and every radius down to a fifth of it still has no boundary: no
    // disc. (Until 2026-12-21 this test used the unwelded DIP-40, where each face is a part of
    // its own and the query's one triangle reached beyond the radius; now the radius is raised
    // to hold that triangle, which is a disc.)
    let out = run_graph(
        &graphs.join("texture_scales.ron"),
        &[
            "--set",
            "mesh.path=\"meshes/pinion.off\"",
            "--set",
            "similar.query=289",
            "--set",
            "exemplar.radius=100",
        ],
    );
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("exemplar at vertex 289"), "{stderr}");
    assert!(stderr.contains("closed"), "{stderr}");
}

#[test]
fn any_scalar_field_is_carried_onto_every_match() {
    let (_dir, graphs) = graphs_copy();
    let text = std::fs::read_to_string(graphs.join("detail_transfer.ron")).unwrap();
    // The planted surface's `centre` field (1 at each key's centre vertex) taken on the
    // exemplar and carried: every match's region gets a positive value near its centre.
    let graph = text
        .replace(
            "\"crater\": (kind: \"displace\", params: {\"shape\": \"crater\", \"radius\": 0.5, \"height\": 0.25}, inputs: {\"exemplar\": \"exemplar\"}),",
            "\"crater\": (kind: \"exemplar_field\", params: {\"field\": \"centre\"}, inputs: {\"exemplar\": \"exemplar\", \"mesh\": \"mesh\"}),",
        )
        .replace("out/detail_transfer", "out/scalar");
    assert_ne!(graph, text);
    let path = graphs.join("scalar.ron");
    std::fs::write(&path, graph).unwrap();
    let out = run_graph(&path, &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let original = sample_mesh_io::load(&graphs.join("meshes/keys.ply")).unwrap().mesh;
    let m = sample_mesh_io::load(&graphs.join("out/scalar.ply")).unwrap().mesh;
    let (region, centre, before) = (
        m.field("region").unwrap(),
        m.field("centre").unwrap(),
        original.field("centre").unwrap(),
    );
    let mut peak: BTreeMap<u32, f32> = BTreeMap::new();
    for i in 0..m.vertex_count() {
        if region[i] == 0.0 {
            assert_eq!(centre[i], before[i], "outside every region the field is untouched");
        } else {
            let p = peak.entry(region[i] as u32).or_default();
            *p = p.max(centre[i]);
        }
    }
    assert_eq!(peak.len(), 8, "{peak:?}");
    assert!(peak.values().all(|&p| p > 0.2), "{peak:?}");
    assert_eq!(peak[&1], 1.0, "the exemplar keeps its own values");
}

/// A scan's flaws at the exemplar (faces doubled; a fin standing on an edge at the query) do
/// not stop propagation: the patch steps around them. Faces doubled the other way round
/// cancel the normals, so that needs a `clean` node, and the run says what it changed.
#[test]
fn propagation_works_on_a_flawed_scan_and_clean_reports_what_it_changed() {
    let (_dir, graphs) = graphs_copy();
    let keys = sample_mesh_io::load(&graphs.join("meshes/keys.ply")).unwrap().mesh;
    let query = 4344u32;
    let flawed = |flip: bool, name: &str| {
        let mut positions = keys.positions().to_vec();
        let mut triangles = keys.triangles().to_vec();
        triangles.extend(
            keys.triangles()
                .iter()
                .map(|t| if flip { [t[0], t[2], t[1]] } else { *t }),
        );
        let at = *keys.triangles().iter().find(|t| t.contains(&query)).unwrap();
        positions.push(keys.positions()[query as usize] + glam::Vec3::Z * 0.3);
        triangles.push([at[0], at[1], positions.len() as u32 - 1]);
        let mesh = sample_mesh::Mesh::new(positions, triangles).unwrap();
        let stats = mesh.stats();
        assert!(stats.nonmanifold_edges > 0 && stats.duplicate_faces > 0, "{stats:?}");
        sample_mesh_io::save(
            &mesh,
            &graphs.join("meshes").join(name),
            &sample_mesh_io::SaveOptions::default(),
        )
        .unwrap();
    };
    flawed(false, "doubled.ply");
    flawed(true, "flipped.ply");
    let graph = graphs.join("detail_transfer.ron");
    let regions_moved = |out: &std::process::Output| {
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let moved = sample_mesh_io::load(&graphs.join("out/detail_transfer.ply"))
            .unwrap()
            .mesh;
        let mut regions: Vec<u32> = moved.field("region").unwrap().iter().map(|&r| r as u32).collect();
        regions.sort_unstable();
        regions.dedup();
        regions.len() - 1
    };
    let out = run_graph(&graph, &["--set", "mesh.path=\"meshes/doubled.ply\""]);
    assert_eq!(regions_moved(&out), 8, "every key edited, as on the clean mesh");

    let text = std::fs::read_to_string(&graph).unwrap().replace(
        r#""heightmap": (kind: "heightmap", inputs: {"mesh": "mesh"}),"#,
        r#""clean": (kind: "clean", inputs: {"mesh": "mesh"}),
        "heightmap": (kind: "heightmap", inputs: {"mesh": "clean"}),"#,
    );
    let cleaning = graphs.join("cleaning.ron");
    std::fs::write(&cleaning, text).unwrap();
    let out = run_graph(&cleaning, &["--set", "mesh.path=\"meshes/flipped.ply\""]);
    assert_eq!(regions_moved(&out), 8);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let faces = keys.triangle_count();
    assert!(
        stderr.contains(&format!(
            "warning: `clean`: cleaned: {faces} duplicate faces removed, 1 non-manifold edges split"
        )),
        "{stderr}"
    );
    // On a clean mesh it says nothing.
    let out = run_graph(&cleaning, &[]);
    assert_eq!(regions_moved(&out), 8);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("cleaned"));
}
