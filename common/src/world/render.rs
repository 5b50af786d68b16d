//! Turns a [`Layout`] into RGB pixels: textured terrain colours, then one sprite per object
//! with a class-specific shape and colour (what a detector — and the CGM — learn to tell apart).

use image::{Rgb, RgbImage};

use super::{
    layout::Layout,
    noise::{hash01, mix64},
    objects::{ObjectKind, WorldObject},
    terrain::Terrain,
};

/// Renders the layout's terrain and objects.
pub fn render(layout: &Layout) -> RgbImage {
    let map = &layout.terrain;
    let seed = layout.texture_seed;
    let mut img = RgbImage::new(map.width, map.height);
    for (i, t) in map.pixels().iter().enumerate() {
        let (x, y) = ((i as u32 % map.width) as i64, (i as u32 / map.width) as i64);
        img.put_pixel(x as u32, y as u32, terrain_colour(*t, seed, x, y));
    }
    for obj in &layout.objects {
        draw_sprite(&mut img, obj);
    }
    img
}

fn terrain_colour(t: Terrain, seed: u64, x: i64, y: i64) -> Rgb<u8> {
    let jitter = (hash01(seed, x, y) - 0.5) * 16.0;
    let base: [f32; 3] = match t {
        Terrain::Water => [32.0, 72.0, 118.0],
        Terrain::Grass => [98.0, 128.0, 62.0],
        Terrain::Forest => {
            let clump = hash01(seed ^ 2, x / 2, y / 2) * 24.0;
            [34.0 + clump, 74.0 + clump, 36.0]
        }
        Terrain::Field => {
            // Each parcel has its own crop colour.
            let crop = hash01(seed ^ 3, x / 6, y / 5);
            [130.0 + 60.0 * crop, 125.0 + 30.0 * crop, 60.0 + 20.0 * (1.0 - crop)]
        }
        Terrain::Urban => {
            // Roof tiles, 3 px blocks: red tile, grey concrete, or a yard.
            match (hash01(seed ^ 4, x / 3, y / 3) * 3.0) as u8 {
                0 => [168.0, 92.0, 72.0],
                1 => [150.0, 146.0, 140.0],
                _ => [112.0, 124.0, 84.0],
            }
        }
        Terrain::Road => [72.0, 72.0, 74.0],
        Terrain::Runway => [58.0, 58.0, 62.0],
        Terrain::Apron => [164.0, 162.0, 156.0],
        Terrain::Dock => [128.0, 120.0, 106.0],
        Terrain::Industrial => {
            let shed = hash01(seed ^ 5, x / 5, y / 4);
            [120.0 + 30.0 * shed, 122.0 + 30.0 * shed, 134.0 + 20.0 * shed]
        }
        Terrain::Parking => {
            if x % 3 == 0 {
                [150.0, 150.0, 150.0]
            } else {
                [92.0, 92.0, 96.0]
            }
        }
        Terrain::Sand => [204.0, 188.0, 142.0],
    };
    Rgb(base.map(|c| (c + jitter).clamp(0.0, 255.0) as u8))
}

/// Colour of the object at local box coordinates `(u, v)`, each in `[-0.5, 0.5]` of length and
/// width; `None` where the pixel shows the ground beneath.
fn sprite_colour(obj: &WorldObject, u: f32, v: f32) -> Option<[u8; 3]> {
    let (au, av) = (u.abs(), v.abs());
    let pick = |palette: &[[u8; 3]]| palette[(mix64(obj.variant as u64) % palette.len() as u64) as usize];
    match obj.kind {
        ObjectKind::Ship => {
            // Hull that narrows to a bow at +u, with a darker superstructure aft.
            let half = if u > 0.2 { 0.5 * (0.5 - u) / 0.3 } else { 0.5 };
            (av <= half).then(
                || {
                    if (-0.35..-0.05).contains(&u) && av < 0.25 { [120, 120, 128] } else { [226, 226, 230] }
                },
            )
        }
        ObjectKind::Harbor => {
            (au <= 0.5 && av <= 0.5).then_some(if av > 0.3 { [168, 160, 146] } else { [136, 128, 112] })
        }
        ObjectKind::Plane => {
            // Fuselage along u; wings across v near the centre; a small tailplane.
            let body = av < 0.09 && au < 0.5;
            let wings = (-0.05..0.15).contains(&u) && av < 0.5;
            let tail = (-0.5..-0.35).contains(&u) && av < 0.2;
            (body || wings || tail).then_some([236, 236, 240])
        }
        ObjectKind::Helicopter => {
            let r = u.hypot(v);
            let rotor = (au < 0.06 || av < 0.06) && r < 0.5;
            if r < 0.22 {
                Some([70, 84, 64])
            } else if rotor {
                Some([40, 40, 40])
            } else {
                None
            }
        }
        ObjectKind::LargeVehicle => {
            Some(if u > 0.3 { [60, 60, 70] } else { pick(&[[222, 222, 222], [200, 96, 44], [180, 180, 170]]) })
        }
        ObjectKind::SmallVehicle => {
            Some(pick(&[[200, 34, 34], [34, 48, 180], [236, 236, 236], [20, 20, 22], [210, 190, 40]]))
        }
        ObjectKind::StorageTank => {
            let r = u.hypot(v);
            if r < 0.38 {
                Some([228, 228, 218])
            } else if r < 0.5 {
                Some([140, 140, 136])
            } else {
                None
            }
        }
        ObjectKind::SwimmingPool => {
            (au < 0.5 && av < 0.5).then_some(if au > 0.4 || av > 0.35 { [230, 230, 226] } else { [62, 196, 226] })
        }
        ObjectKind::TennisCourt => {
            Some(if au > 0.44 || av > 0.4 || au < 0.03 { [240, 240, 240] } else { [58, 124, 96] })
        }
        ObjectKind::Roundabout => {
            let r = u.hypot(v);
            if r < 0.25 {
                Some([84, 140, 64])
            } else if r < 0.5 {
                Some([72, 72, 74])
            } else {
                None
            }
        }
        ObjectKind::Bridge => Some(if av > 0.36 { [160, 160, 160] } else { [80, 80, 82] }),
    }
}

fn draw_sprite(img: &mut RgbImage, obj: &WorldObject) {
    let (s, c) = obj.angle.sin_cos();
    let r = (obj.length.hypot(obj.width) * 0.5).ceil() as i32 + 1;
    let (cx, cy) = (obj.centre.x, obj.centre.y);
    for y in (cy as i32 - r).max(0)..=(cy as i32 + r).min(img.height() as i32 - 1) {
        for x in (cx as i32 - r).max(0)..=(cx as i32 + r).min(img.width() as i32 - 1) {
            let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
            let (u, v) = ((dx * c + dy * s) / obj.length, (-dx * s + dy * c) / obj.width);
            if u.abs() > 0.5 || v.abs() > 0.5 {
                continue;
            }
            if let Some(rgb) = sprite_colour(obj, u, v) {
                img.put_pixel(x as u32, y as u32, Rgb(rgb));
            }
        }
    }
}
