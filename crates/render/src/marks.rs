//! What is drawn over a rendered picture: rings on the query and the matches (with their rank,
//! dashed where the surface hides them) and a colour legend for a field. Text is a 3 x 5 pixel
//! font of digits and a few signs, scaled, drawn with a white outline so that it reads on any
//! colour.

use glam::{Vec2, Vec3};
use image::{Rgb, RgbImage};
use sample_descriptor::bvh::TriangleBvh;

use crate::{Camera, Rays};

/// A region to ring: its centre, its radius (mesh units) and a label.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mark {
    /// The region's centre.
    pub centre: Vec3,
    /// Its radius, in mesh units (eps for a match).
    pub radius: f32,
    /// The number written beside the ring (a match's rank); `None` for the query.
    pub rank: Option<u32>,
}

/// The query's colour and the matches'.
const QUERY: Rgb<u8> = Rgb([220, 20, 60]);
const MATCH: Rgb<u8> = Rgb([20, 20, 20]);
const OUTLINE: Rgb<u8> = Rgb([255, 255, 255]);

/// Draws every mark: a ring of the region's projected radius (at least 8 pixels), solid where
/// the centre is visible from the eye and dashed where the surface hides it; the query ring
/// red and doubled, each match's rank beside its ring unless it would overlap a label drawn
/// before it (marks come best first: where hundreds crowd a picture the later ones keep their
/// rings and lose their numbers, which would be unreadable on top of each other).
pub fn draw_marks(image: &mut RgbImage, marks: &[Mark], camera: &Camera, bvh: &TriangleBvh) {
    let rays = Rays::new(camera, image.width(), image.height());
    let scale = text_scale(image);
    let mut labels: Vec<(Vec2, Vec2)> = Vec::new();
    for mark in marks {
        let Some(at) = rays.project(mark.centre) else { continue };
        let edge = rays.project(mark.centre + rays.right * mark.radius);
        let radius = edge.map_or(8.0, |e| e.distance(at)).max(8.0);
        let to = mark.centre - camera.eye;
        let distance = to.length();
        let visible = bvh
            .closest_hit(camera.eye, to / distance, 0.0, distance * 2.0)
            .is_none_or(|(t, _)| t >= distance - mark.radius * 0.25);
        let colour = if mark.rank.is_none() { QUERY } else { MATCH };
        let width = (scale as f32 * 0.8).max(2.0);
        ring(image, at, radius + width, width + 2.0, OUTLINE, visible);
        ring(image, at, radius + width, width, colour, visible);
        if mark.rank.is_none() {
            ring(image, at, radius + 3.0 * width, width, colour, visible);
        }
        if let Some(rank) = mark.rank {
            let label = rank.to_string();
            let corner = at + Vec2::new(radius * 0.75 + 2.0, -radius * 0.75 - 5.0 * scale as f32);
            // The label's box with its outline.
            let size = Vec2::new((4 * label.len() as u32) as f32, 6.0) * scale as f32;
            let (lo, hi) = (corner - 1.0, corner + size + 1.0);
            if !labels.iter().any(|&(a, b)| lo.cmplt(b).all() && a.cmplt(hi).all()) {
                labels.push((lo, hi));
                text(image, &label, corner, scale, colour);
            }
        }
    }
}

/// A colour legend: a bar from the ramp's low end to its high end with the field's values at
/// five points, and the field's name.
#[derive(Clone, Debug, PartialEq)]
pub struct Legend {
    /// The field's name, written above the bar.
    pub name: String,
    /// The values at 0%, 25%, 50%, 75% and 100% of the bar.
    pub ticks: [f32; 5],
}

/// Draws a legend in the picture's bottom left corner with the colours `ramp` gives for 0..=1.
pub fn draw_legend(image: &mut RgbImage, legend: &Legend, ramp: impl Fn(f32) -> Vec3) {
    let scale = text_scale(image);
    let (w, h) = (image.width() as f32, image.height() as f32);
    let bar_w = (w * 0.35).max(40.0);
    let bar_h = (6 * scale) as f32;
    let x0 = (6 * scale) as f32;
    let y0 = h - bar_h - (14 * scale) as f32;
    for x in 0..bar_w as u32 {
        let c = ramp(x as f32 / (bar_w - 1.0).max(1.0));
        let rgb = Rgb(c.to_array().map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8));
        for y in 0..bar_h as u32 {
            put(image, x0 as i64 + x as i64, y0 as i64 + y as i64, rgb);
        }
    }
    for (k, value) in legend.ticks.iter().enumerate() {
        let x = x0 + bar_w * k as f32 / 4.0;
        for y in 0..(2 * scale) {
            put(image, x as i64, (y0 + bar_h) as i64 + y as i64, MATCH);
        }
        let label = number(*value);
        let width = (label.len() as u32 * 4 * scale) as f32;
        let left = (x - width / 2.0).clamp(0.0, w - width);
        text(
            image,
            &label,
            Vec2::new(left, y0 + bar_h + (3 * scale) as f32),
            scale,
            MATCH,
        );
    }
    text(
        image,
        &legend.name,
        Vec2::new(x0, y0 - (7 * scale) as f32),
        scale,
        MATCH,
    );
}

/// A number in at most about six characters: `0.0123`, `12.5`, `3.1e-5`.
fn number(x: f32) -> String {
    let a = x.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{x:.1e}")
    } else if a >= 100.0 {
        format!("{x:.0}")
    } else if a >= 1.0 {
        format!("{x:.2}")
    } else {
        format!("{x:.3}")
    }
}

/// Pixels per font pixel: 2 at 512 pixels high, 3 at 1024.
fn text_scale(image: &RgbImage) -> u32 {
    (image.height() / 340).clamp(1, 8)
}

fn put(image: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < image.width() && (y as u32) < image.height() {
        image.put_pixel(x as u32, y as u32, c);
    }
}

/// A ring of `radius` and line `width` (pixels), dashed unless `solid`.
fn ring(image: &mut RgbImage, centre: Vec2, radius: f32, width: f32, c: Rgb<u8>, solid: bool) {
    let outer = radius + width / 2.0;
    let inner = (radius - width / 2.0).max(0.0);
    let (x0, x1) = ((centre.x - outer).floor() as i64, (centre.x + outer).ceil() as i64);
    let (y0, y1) = ((centre.y - outer).floor() as i64, (centre.y + outer).ceil() as i64);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let d = Vec2::new(x as f32 + 0.5, y as f32 + 0.5) - centre;
            let r = d.length();
            if r < inner || r > outer {
                continue;
            }
            // Twelve dashes around a hidden ring.
            let dash = ((d.y.atan2(d.x) / std::f32::consts::TAU + 0.5) * 24.0) as i64 % 2 == 0;
            if solid || dash {
                put(image, x, y, c);
            }
        }
    }
}

/// The 3 x 5 glyph of a character, rows top to bottom, bit 2 the leftmost column.
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        '_' => [0, 0, 0, 0, 7],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        ' ' => [0, 0, 0, 0, 0],
        c if c.is_ascii_alphabetic() => letter(c.to_ascii_lowercase())?,
        _ => return None,
    })
}

/// Lower-case letters, for field names.
fn letter(c: char) -> Option<[u8; 5]> {
    Some(match c {
        'a' => [2, 5, 7, 5, 5],
        'b' => [6, 5, 6, 5, 6],
        'c' => [3, 4, 4, 4, 3],
        'd' => [6, 5, 5, 5, 6],
        'e' => [7, 4, 6, 4, 7],
        'f' => [7, 4, 6, 4, 4],
        'g' => [3, 4, 5, 5, 3],
        'h' => [5, 5, 7, 5, 5],
        'i' => [7, 2, 2, 2, 7],
        'j' => [1, 1, 1, 5, 2],
        'k' => [5, 5, 6, 5, 5],
        'l' => [4, 4, 4, 4, 7],
        'm' => [5, 7, 7, 5, 5],
        'n' => [6, 5, 5, 5, 5],
        'o' => [2, 5, 5, 5, 2],
        'p' => [6, 5, 6, 4, 4],
        'q' => [2, 5, 5, 6, 3],
        'r' => [6, 5, 6, 5, 5],
        's' => [3, 4, 2, 1, 6],
        't' => [7, 2, 2, 2, 2],
        'u' => [5, 5, 5, 5, 7],
        'v' => [5, 5, 5, 5, 2],
        'w' => [5, 5, 7, 7, 5],
        'x' => [5, 5, 2, 5, 5],
        'y' => [5, 5, 2, 2, 2],
        'z' => [7, 1, 2, 4, 7],
        _ => return None,
    })
}

/// Writes `s` with its top-left corner at `at`, outlined in white.
fn text(image: &mut RgbImage, s: &str, at: Vec2, scale: u32, c: Rgb<u8>) {
    let s = s.to_string();
    let draw = |image: &mut RgbImage, offset: (i64, i64), colour: Rgb<u8>| {
        for (i, ch) in s.chars().enumerate() {
            let Some(rows) = glyph(ch) else { continue };
            for (row, bits) in rows.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) == 0 {
                        continue;
                    }
                    for dy in 0..scale {
                        for dx in 0..scale {
                            let x = at.x as i64 + ((i as u32 * 4 + col) * scale + dx) as i64 + offset.0;
                            let y = at.y as i64 + (row as u32 * scale + dy) as i64 + offset.1;
                            put(image, x, y, colour);
                        }
                    }
                }
            }
        }
    };
    let o = scale.div_ceil(2) as i64;
    for offset in [(-o, 0), (o, 0), (0, -o), (0, o), (-o, -o), (o, o), (-o, o), (o, -o)] {
        draw(image, offset, OUTLINE);
    }
    draw(image, (0, 0), c);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_stay_short() {
        assert_eq!(number(0.01234), "0.012");
        assert_eq!(number(12.345), "12.35");
        assert_eq!(number(0.0), "0.000");
        assert_eq!(number(3.1e-5), "3.1e-5");
        assert_eq!(number(250.0), "250");
    }

    #[test]
    fn every_character_of_a_number_or_field_name_has_a_glyph() {
        for c in "0123456789.-+e_() abcdefghijklmnopqrstuvwxyz".chars() {
            assert!(glyph(c).is_some(), "{c:?}");
        }
    }
}
