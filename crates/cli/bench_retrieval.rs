//! `sample bench --retrieval`: the retrieval benchmark of the default pipeline (automatic
//! scale, separation and number of matches; `sample_descriptor::retrieval`): the generated
//! family, then real CAD parts of `../shared/data/repeated/` and the bundled DIP-40, whose
//! copies are the welded parts congruent to the query's. Prints field R-precision, match
//! precision and recall and the eps chosen per case.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use sample_descriptor::retrieval::{Config, FeatureSpace, family, nearest_vertex, real_parts, run_case};
use sample_descriptor::scales::Sampling;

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
    bundled_keys(&config, say)?;
    say(String::new());
    say(format!(
        "{:<58} {:>6} {:>7} {:>7} {:>7} {:>6} {:>7} {:>9}",
        "part (query)", "copies", "matches", "on copy", "at spot", "found", "at spot", "eps/diag"
    ));
    for part in real_parts() {
        let file = part.file;
        let path = part.path(Path::new(""), data);
        if !path.exists() {
            say(format!("notice: {} is absent: skipped", path.display()));
            continue;
        }
        let mesh = sample_mesh_io::load(&path)
            .with_context(|| path.display().to_string())?
            .mesh;
        let query = nearest_vertex(&mesh, part.pick).context("an empty mesh")?;
        let space = FeatureSpace::build(&mesh, &config(mesh.diagonal()))?;
        let result = space.query(&mesh, query)?;
        if rungs {
            let (levels, best) = sample_descriptor::scales::choose(mesh.positions(), &space.views(), query);
            for (k, l) in levels.iter().enumerate() {
                let cut = l
                    .cut
                    .map_or("none".to_owned(), |c| format!("score {:.3} count {}", c.score, c.count));
                say(format!(
                    "    rung eps {:.4}: {cut}{}{}",
                    l.eps,
                    if l.featureless { " (featureless)" } else { "" },
                    if Some(k) == best { " (chosen)" } else { "" }
                ));
            }
        }
        let s = part.truth.score(&mesh, query, &result.result.matches);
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

/// The bundled planted mesh (`graphs/meshes/keys.ply`: the fixture of seed 7, 8 keys and 8
/// distractors, 25,000 vertices requested), scored as the generated cases are; skipped with
/// a notice when the file is absent or no longer the fixture it was saved from.
fn bundled_keys(config: &dyn Fn(f32) -> Config, say: &dyn Fn(String)) -> Result<()> {
    let path = Path::new("graphs/meshes/keys.ply");
    if !path.exists() {
        say(format!("notice: {} is absent: skipped", path.display()));
        return Ok(());
    }
    let t = Instant::now();
    let mesh = sample_mesh_io::load(path)
        .with_context(|| path.display().to_string())?
        .mesh;
    let fixture = sample_descriptor::fixture::Fixture::generate(7, 8, 8, 25_000);
    let same = fixture.mesh.vertex_count() == mesh.vertex_count()
        && fixture
            .mesh
            .positions()
            .iter()
            .zip(mesh.positions())
            .all(|(a, b)| a.distance(*b) <= 1e-5 * mesh.diagonal());
    if !same {
        say(format!("notice: {} is not the seed-7 fixture: skipped", path.display()));
        return Ok(());
    }
    let query = sample_descriptor::retrieval::query_feature(&fixture).context("no key")?;
    let space = FeatureSpace::build(&mesh, &config(mesh.diagonal()))?;
    let result = space.query(&mesh, fixture.centres[query])?;
    let positions: Vec<glam::Vec3> = result.result.matches.iter().map(|m| m.position).collect();
    let s = sample_descriptor::retrieval::score_planted(&fixture, query, &result.result.distances, &positions);
    let radius = sample_descriptor::fixture::FEATURE_RADIUS;
    say(format!(
        "{:<16} {:>7} {:>8.3} {:>6.3} {:>6.3} {:>4}/{:<3} {:>10.2} {:>9.4} {:>7.1}",
        "keys.ply",
        mesh.vertex_count(),
        s.field_r_precision,
        s.precision,
        s.recall,
        s.matches,
        s.copies,
        result.eps / radius,
        result.eps / mesh.diagonal(),
        t.elapsed().as_secs_f64()
    ));
    Ok(())
}
