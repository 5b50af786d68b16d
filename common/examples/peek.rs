use diffvas_common::{Category, viz, world::*};
fn main() {
    let w = World::new(WorldConfig::default());
    let mut m = image::RgbImage::new(4 * 330, 3 * 330);
    for i in 0..12 {
        let s = w.gridded(i + 20);
        let t: Vec<Category> = ["ship", "plane", "large-vehicle", "storage-tank"]
            .iter()
            .map(|n| Category::new(n))
            .collect();
        let img = viz::draw_scene(&s, &t, 4);
        image::imageops::replace(&mut m, &img, (i % 4) as i64 * 330, (i / 4) as i64 * 330);
    }
    m.save("/tmp/viz/montage.png").unwrap();
}
