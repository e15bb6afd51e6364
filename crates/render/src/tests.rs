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

#[test]
fn a_square_seen_head_on_covers_its_projection_in_its_colour() {
    let mesh = square(true);
    let bvh = TriangleBvh::build(&mesh);
    let scene = Scene {
        bvh: &bvh,
        texture: None,
        textured: None,
    };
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
    let plain = Scene {
        bvh: &bvh,
        texture: None,
        textured: None,
    };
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
