//! The renderer against geometry it can be checked on: a square seen head-on covers the
//! pixels its projection says, colours and textures come through, and the picture does not
//! depend on the thread count.

use glam::{Vec2, Vec3};
use image::Rgb;
use sample_descriptor::bvh::TriangleBvh;
use sample_mesh::Mesh;

use super::*;

fn square(colors: bool) -> Mesh {
    let mut m = Mesh::new(
        vec![
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    )
    .unwrap();
    if colors {
        m.set_colors(Some(vec![Vec3::new(1.0, 0.0, 0.0); 4])).unwrap();
    }
    m.set_uvs(Some(vec![
        Vec2::new(0.0, 0.0),
        Vec2::new(1.0, 0.0),
        Vec2::new(1.0, 1.0),
        Vec2::new(0.0, 1.0),
    ]))
    .unwrap();
    m
}

fn settings(size: u32) -> Settings {
    Settings {
        width: size,
        height: size,
        camera: Camera {
            eye: Vec3::new(0.0, 0.0, 4.0),
            target: Vec3::ZERO,
            up: Vec3::Y,
            fov: 45.0,
        },
        ambient: 0.2,
        background: [0, 0, 0],
    }
}

/// A scene of the BVH's triangles in their vertex colours.
fn untextured(bvh: &TriangleBvh) -> Scene<'_> {
    Scene {
        bvh,
        texture: None,
        textured: None,
    }
}

#[test]
fn a_square_seen_head_on_covers_its_projection_in_its_colour() {
    let mesh = square(true);
    let bvh = TriangleBvh::build(&mesh);
    let scene = untextured(&bvh);
    let s = settings(200);
    let img = render(&mesh, &scene, &s);
    // The square spans tan^-1(1/4) either side: a fraction (1/4)/tan(22.5 deg) of the half-width.
    let expected = (0.25 / 22.5f32.to_radians().tan()).powi(2);
    let lit = img.pixels().filter(|p| p.0 != [0, 0, 0]).count() as f32 / (200.0 * 200.0);
    assert!((lit - expected).abs() < 0.01, "covered {lit}, expected {expected}");
    // Head-on, fully lit: pure red.
    assert_eq!(img.get_pixel(100, 100), &Rgb([255, 0, 0]));
}

#[test]
fn a_texture_comes_through_the_uvs_and_threads_do_not_change_the_picture() {
    let mesh = square(false);
    let bvh = TriangleBvh::build(&mesh);
    let tex = RgbImage::from_fn(2, 2, |x, y| {
        if (x + y) % 2 == 0 {
            Rgb([0, 255, 0])
        } else {
            Rgb([0, 0, 255])
        }
    });
    let scene = Scene {
        bvh: &bvh,
        texture: Some(&tex),
        textured: None,
    };
    let s = settings(128);
    let img = render(&mesh, &scene, &s);
    // Top-left quarter of the square has v near 1, u near 0: texel (0, 0), green.
    let q = (64.0 - 64.0 * 0.25 / 22.5f32.to_radians().tan() / 2.0) as u32;
    let p = img.get_pixel(q, q).0;
    assert!(p[1] > 200 && p[2] < 60, "{p:?}");
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| render(&mesh, &scene, &s));
    assert_eq!(one, img);
    // Without the texture or colours: grey.
    let plain = untextured(&bvh);
    let g = render(&mesh, &plain, &s).get_pixel(64, 64).0;
    assert_eq!(g[0], g[1]);
}

#[test]
fn projecting_a_point_on_a_pixel_ray_gives_that_pixel() {
    let cam = Camera {
        eye: Vec3::new(1.0, 2.0, 5.0),
        target: Vec3::new(0.2, -0.1, 0.0),
        up: Vec3::Y,
        fov: 40.0,
    };
    for (x, y) in [(0.5, 0.5), (320.0, 120.0), (639.5, 479.5), (17.25, 400.0)] {
        let p = cam.eye + cam.ray(x, y, 640, 480) * 3.7;
        let back = cam.project(p, 640, 480).unwrap();
        assert!((back - Vec2::new(x, y)).length() < 1e-2, "{x},{y} -> {back}");
    }
    assert!(
        cam.project(cam.eye - (cam.target - cam.eye), 640, 480).is_none(),
        "behind the eye"
    );
}

#[test]
fn views_are_named_relative_to_the_detected_up_axis() {
    // A flat plate in the xy plane (a board): z up; standing in the xz plane... y up.
    let plate = square(false);
    assert_eq!(up_axis(&plate), Vec3::Z);
    let wall = Mesh::new(
        vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z, Vec3::new(1.0, 1.0, 1.0)],
        vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 4, 2]],
    )
    .unwrap();
    assert_eq!(up_axis(&wall), Vec3::Y, "no axis dominates: y");
    // y up: the classic views (front from +z).
    let front = Camera::fit(&plate, Preset::Front, Vec3::Y, 35.0);
    assert!(
        front.eye.z > 0.0 && front.eye.x.abs() < 1e-4 && front.up == Vec3::Y,
        "{front:?}"
    );
    // z up: top looks down along -z, front along +y, the picture's up the mesh's up.
    let top = Camera::fit(&plate, Preset::Top, Vec3::Z, 35.0);
    assert!(
        top.eye.z > 0.0 && top.eye.x.abs() < 1e-4 && top.eye.y.abs() < 1e-4,
        "{top:?}"
    );
    let front = Camera::fit(&plate, Preset::Front, Vec3::Z, 35.0);
    assert!(
        front.eye.y < 0.0 && front.eye.z.abs() < 1e-4 && front.up == Vec3::Z,
        "{front:?}"
    );
    assert_eq!(parse_up("auto", &plate), Some(Vec3::Z));
    assert_eq!(parse_up("-y", &plate), Some(-Vec3::Y));
    assert_eq!(parse_up("w", &plate), None);
}

#[test]
fn marks_ring_the_query_in_red_and_are_dashed_where_hidden() {
    let mesh = square(false);
    let bvh = TriangleBvh::build(&mesh);
    let s = settings(200);
    let mut image = render(&mesh, &untextured(&bvh), &s);
    let before = image.clone();
    // The query at the centre, on the surface; a match behind the square.
    let marks = [
        Mark {
            centre: Vec3::ZERO,
            radius: 0.2,
            rank: None,
        },
        Mark {
            centre: Vec3::new(0.5, 0.5, -1.0),
            radius: 0.2,
            rank: Some(1),
        },
    ];
    draw_marks(&mut image, &marks, &s.camera, &bvh);
    let at = s.camera.project(Vec3::ZERO, 200, 200).unwrap();
    let edge = s.camera.project(Vec3::new(0.2, 0.0, 0.0), 200, 200).unwrap();
    let r = edge.distance(at);
    // Somewhere on the query's ring (just outside its radius) is red.
    let red = (0..360).filter(|d| {
        let a = (*d as f32).to_radians();
        let p = at + Vec2::new(a.cos(), a.sin()) * (r + 1.5);
        image.get_pixel(p.x as u32, p.y as u32).0 == [220, 20, 60]
    });
    assert!(red.count() > 300, "a solid red ring around the query");
    // The hidden match's ring is dashed: about half of it drawn.
    let hidden = s.camera.project(Vec3::new(0.5, 0.5, -1.0), 200, 200).unwrap();
    let hr = s
        .camera
        .project(Vec3::new(0.7, 0.5, -1.0), 200, 200)
        .unwrap()
        .distance(hidden)
        .max(8.0);
    let drawn = (0..360)
        .filter(|d| {
            let a = (*d as f32).to_radians();
            let p = hidden + Vec2::new(a.cos(), a.sin()) * (hr + 1.5);
            image.get_pixel(p.x as u32, p.y as u32).0 != before.get_pixel(p.x as u32, p.y as u32).0
        })
        .count();
    assert!((100..300).contains(&drawn), "dashed: {drawn} of 360");
}

/// Two marks at one centre: the second keeps its ring and loses its number, so ranks 1 and 8
/// draw the same picture as ranks 1 and 1 (overlaid, the 8 would show). Far apart, both
/// numbers are drawn: there 1 and 8 differ from 1 and 1.
#[test]
fn a_label_that_would_overlap_an_earlier_one_is_left_out() {
    let mesh = square(false);
    let bvh = TriangleBvh::build(&mesh);
    let s = settings(200);
    let base = render(&mesh, &untextured(&bvh), &s);
    let mark = |x: f32, rank: u32| Mark {
        centre: Vec3::new(x, 0.0, 0.0),
        radius: 0.05,
        rank: Some(rank),
    };
    let drawn = |marks: &[Mark]| {
        let mut image = base.clone();
        draw_marks(&mut image, marks, &s.camera, &bvh);
        image
    };
    assert_eq!(
        drawn(&[mark(0.0, 1), mark(0.0, 8)]),
        drawn(&[mark(0.0, 1), mark(0.0, 1)])
    );
    assert_ne!(
        drawn(&[mark(-0.6, 1), mark(0.6, 8)]),
        drawn(&[mark(-0.6, 1), mark(0.6, 1)])
    );
}

#[test]
fn a_render_reports_its_rows_and_stops_when_asked() {
    let mesh = square(true);
    let bvh = TriangleBvh::build(&mesh);
    let scene = untextured(&bvh);
    let s = settings(200);
    let seen = std::sync::Mutex::new(Vec::new());
    let image = render_with_progress(&mesh, &scene, &s, &|f| {
        seen.lock().unwrap().push(f);
        true
    })
    .unwrap();
    assert_eq!(image, render(&mesh, &scene, &s));
    let seen = seen.into_inner().unwrap();
    assert_eq!(seen.len(), 100, "a report every two of the 200 rows");
    assert_eq!(seen.iter().copied().fold(0.0, f32::max), 1.0);
    assert!(render_with_progress(&mesh, &scene, &s, &|f| f < 0.5).is_none());
}
