//! `sample bench --retrieval`: the retrieval benchmark of the default pipeline (automatic
//! scale, separation and number of matches; `sample_descriptor::retrieval`): the generated
//! family, then real CAD parts of `../shared/data/repeated/` and the bundled DIP-40, whose
//! copies are the welded parts congruent to the query's. Prints field R-precision, match
//! precision and recall and the eps chosen per case.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use sample_descriptor::retrieval::{Config, FeatureSpace, PartTruth, PinRows, family, run_case};
use sample_descriptor::scales::Sampling;
use sample_mesh::Mesh;

/// Where a real part's copies are.
enum Truth {
    /// Two rows of pins (DIP, header).
    Rows(PinRows),
    /// Separate congruent patches (the BGA's balls).
    Patches,
}

/// The real parts: file (under the data folder, or the repository for `graphs/`), a point the
/// query is picked nearest to (mesh units), and where the copies are.
fn parts() -> Vec<(&'static str, glam::Vec3, Truth)> {
    let dip = PinRows {
        per_row: 20,
        pitch: 1.0,
        centre: glam::Vec2::new(3.0, -9.5),
        mirrored: true,
    };
    let header = PinRows {
        per_row: 20,
        pitch: 1.0,
        centre: glam::Vec2::new(0.5, -9.5),
        mirrored: true,
    };
    vec![
        (
            "graphs/meshes/dip40.obj",
            glam::Vec3::new(-0.05, -2.3, 0.0),
            Truth::Rows(dip),
        ),
        (
            "repeated/kicad_DIP-40_W15.24mm.obj",
            glam::Vec3::new(0.0, -5.0, -1.3),
            Truth::Rows(dip),
        ),
        (
            "repeated/kicad_PinHeader_2x20_P2.54mm_Vertical.obj",
            glam::Vec3::new(0.0, -3.0, 3.4),
            Truth::Rows(header),
        ),
        (
            "repeated/kicad_BGA-256_17.0x17.0mm_Layout16x16_P1.0mm_Ball0.5mm_Pad0.4mm_NSMD.obj",
            glam::Vec3::new(-3.0, -3.0, 0.0),
            Truth::Patches,
        ),
    ]
}

/// Runs the benchmark: `per_feature` vertices per feature disc for the generated family,
/// `data` the shared data folder (skipped with a notice when absent), `exact` the paper's
/// single scale at every vertex instead of the ladder, `signed_m0` the moments' option.
pub(crate) fn run(
    per_feature: f32,
    data: &Path,
    exact: Option<f32>,
    signed_m0: bool,
    say: &dyn Fn(String),
) -> Result<()> {
    let config = |diagonal: f32| Config {
        eps: exact.map(|f| f * diagonal),
        sampling: if exact.is_some() {
            Sampling::Every
        } else {
            Sampling::Thinned
        },
        signed_m0,
    };
    if !signed_m0 {
        say("m = 0 moments: magnitudes only".into());
    }
    match exact {
        Some(f) => say(format!(
            "pipeline: single scale eps = {f} x diagonal, every vertex (the paper)"
        )),
        None => say("pipeline: default (automatic scale, separation, count)".into()),
    }
    say(format!(
        "{:<16} {:>7} {:>8} {:>6} {:>6} {:>8} {:>10} {:>9} {:>7}",
        "case", "verts", "fieldRP", "P", "R", "matches", "eps/feat", "eps/diag", "secs"
    ));
    let rungs = std::env::var_os("SAMPLE_BENCH_RUNGS").is_some();
    let mut sums = (0.0, 0.0, 0.0, 0usize);
    for case in family(per_feature) {
        let t = Instant::now();
        let fixture_diag = {
            let f = sample_descriptor::fixture::Fixture::from_layout(&case.layout());
            f.mesh.diagonal()
        };
        let r = run_case(&case, &config(fixture_diag))?;
        let s = r.scores;
        sums = (
            sums.0 + s.field_r_precision,
            sums.1 + s.precision,
            sums.2 + s.recall,
            sums.3 + 1,
        );
        say(format!(
            "{:<16} {:>7} {:>8.3} {:>6.3} {:>6.3} {:>4}/{:<3} {:>10.2} {:>9.4} {:>7.1}",
            case.name,
            r.vertices,
            s.field_r_precision,
            s.precision,
            s.recall,
            s.matches,
            s.copies,
            r.eps_over_feature,
            r.eps_over_diagonal,
            t.elapsed().as_secs_f64()
        ));
        if rungs {
            for l in &r.levels {
                let cut = l.cut.map_or("no jump".to_owned(), |c| {
                    format!("jump {:.3} after {}", c.score, c.count)
                });
                say(format!(
                    "    eps/feat {:>5.2}: {cut:<20} fieldRP {:.3} P {:.3} R {:.3}{}",
                    l.eps_over_feature,
                    l.scores.field_r_precision,
                    l.scores.precision,
                    l.scores.recall,
                    if l.chosen { "  (chosen)" } else { "" }
                ));
            }
        }
    }
    let n = sums.3.max(1) as f32;
    say(format!(
        "{:<16} {:>7} {:>8.3} {:>6.3} {:>6.3}",
        "mean",
        "",
        sums.0 / n,
        sums.1 / n,
        sums.2 / n
    ));
    say(String::new());
    say(format!(
        "{:<58} {:>6} {:>7} {:>7} {:>7} {:>6} {:>7} {:>9}",
        "part (query)", "copies", "matches", "on copy", "at spot", "found", "at spot", "eps/diag"
    ));
    for (file, pick, truth) in parts() {
        let path = if file.starts_with("graphs/") {
            Path::new(file).to_path_buf()
        } else {
            data.join(file)
        };
        if !path.exists() {
            say(format!("notice: {} is absent: skipped", path.display()));
            continue;
        }
        let mesh = sample_mesh_io::load(&path)
            .with_context(|| path.display().to_string())?
            .mesh;
        let query = nearest_vertex(&mesh, pick).context("an empty mesh")?;
        let space = FeatureSpace::build(&mesh, &config(mesh.diagonal()))?;
        let result = space.query(&mesh, query)?;
        if rungs {
            let (levels, best) = sample_descriptor::scales::choose(mesh.positions(), &space.views(&mesh), query);
            for (k, l) in levels.iter().enumerate() {
                let cut = l
                    .cut
                    .map_or("none".to_owned(), |c| format!("score {:.3} count {}", c.score, c.count));
                if k + 1 < levels.len() {
                    let pts = |l: &sample_descriptor::scales::LevelChoice| -> Vec<glam::Vec3> {
                        let n = l.cut.map_or(0, |c| c.count);
                        let mut p: Vec<glam::Vec3> = l.ranked[..n]
                            .iter()
                            .map(|&(v, _)| mesh.positions()[v as usize])
                            .collect();
                        p.push(mesh.positions()[query]);
                        p
                    };
                    let (a, b) = (pts(l), pts(&levels[k + 1]));
                    let cover = |from: &[glam::Vec3], by: &[glam::Vec3]| {
                        from.iter()
                            .map(|p| by.iter().map(|q| p.distance(*q)).fold(f32::MAX, f32::min))
                            .fold(0.0f32, f32::max)
                    };
                    say(format!(
                        "      fine->coarse {:.4} coarse->fine {:.4}",
                        cover(&a, &b),
                        cover(&b, &a)
                    ));
                }
                say(format!(
                    "    rung eps {:.4}: {cut}{}",
                    l.eps,
                    if Some(k) == best { " (chosen)" } else { "" }
                ));
            }
        }
        let found: Vec<(u32, glam::Vec3)> = result.result.matches.iter().map(|m| (m.vertex, m.position)).collect();
        let s = match truth {
            Truth::Rows(rows) => {
                let positions: Vec<glam::Vec3> = found.iter().map(|&(_, p)| p).collect();
                rows.score(mesh.positions()[query], &positions)
            }
            Truth::Patches => PartTruth::new(&mesh, query).score(&found),
        };
        let name = Path::new(file).file_name().map_or(file.into(), |n| n.to_string_lossy());
        say(format!(
            "{:<58} {:>6} {:>7} {:>7} {:>7} {:>6} {:>7} {:>9.4}",
            format!("{name} ({query})"),
            s.copies,
            s.matches,
            s.on_copy,
            s.at_spot,
            s.copies_found,
            s.copies_at_spot,
            result.eps / mesh.diagonal()
        ));
    }
    Ok(())
}

/// The vertex nearest a point (ties: the lower index).
fn nearest_vertex(mesh: &Mesh, p: glam::Vec3) -> Option<usize> {
    (0..mesh.vertex_count()).min_by(|&a, &b| {
        let (pa, pb) = (mesh.positions()[a], mesh.positions()[b]);
        pa.distance_squared(p)
            .total_cmp(&pb.distance_squared(p))
            .then(a.cmp(&b))
    })
}
