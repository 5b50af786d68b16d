use super::*;
use crate::category::{Category, WORLD_CATEGORIES};

#[test]
fn scenes_are_deterministic_and_distinct() {
    let world = World::new(WorldConfig::default());
    let (a, b) = (world.scene(3), world.scene(3));
    assert_eq!(a.image, b.image);
    assert_eq!(a.objects, b.objects);
    assert_ne!(world.scene(4).image, a.image);
    assert_eq!(a.image.dimensions(), (80, 80));
}

/// A randomised world changes how train scenes look, never what is in them, and leaves the
/// val and test scenes every representation is measured on as they were.
#[test]
fn randomised_appearance_repaints_train_scenes_only() {
    let plain = World::new(WorldConfig::default());
    let randomised = World::new(WorldConfig { appearance: Appearance::Randomised, ..WorldConfig::default() });
    for i in [0, 7, 1_000_000] {
        let (a, b) = (plain.train_scene(i), randomised.train_scene(i));
        assert_eq!(a.objects, b.objects);
        assert_eq!(a.terrain.as_ref().map(|t| t.pixels().to_vec()), b.terrain.as_ref().map(|t| t.pixels().to_vec()));
        let changed = a.image.pixels().zip(b.image.pixels()).filter(|(p, q)| p != q).count();
        assert!(changed > 80 * 80 / 2, "train scene {i}: only {changed} pixels repainted");
    }
    for i in plain.split(Split::Val).start..plain.split(Split::Val).start + 5 {
        assert_eq!(plain.scene(i).image, randomised.scene(i).image);
    }
    let test = plain.split(Split::Test).start;
    assert_eq!(plain.scene(test).image, randomised.scene(test).image);
}

#[test]
fn splits_partition_the_scenes() {
    let world = World::new(WorldConfig { scenes: 300, ..WorldConfig::default() });
    let (tr, va, te) = (world.split(Split::Train), world.split(Split::Val), world.split(Split::Test));
    assert_eq!((tr.start, tr.end, va.end, te.end), (0, 150, 201, 300));
    assert_eq!(te.len(), 99);
}

/// Every category occurs; many scenes have several target cells of a category, some have none.
#[test]
fn categories_vary_across_scenes() {
    let world = World::new(WorldConfig::default());
    let scenes: Vec<_> = (0..300).map(|i| world.gridded(i)).collect();
    for name in WORLD_CATEGORIES {
        let cat = Category::new(name);
        let counts: Vec<usize> = scenes.iter().map(|s| s.target_count(&cat)).collect();
        let none = counts.iter().filter(|&&c| c == 0).count();
        let several = counts.iter().filter(|&&c| c >= 2).count();
        println!("{name:>14}: absent in {none:3}/300, ≥2 target cells in {several:3}/300");
        assert!(none > 0, "{name} is in every scene");
        assert!(counts.iter().any(|&c| c > 0), "{name} never occurs");
    }
    for name in ["ship", "plane", "large-vehicle", "small-vehicle", "storage-tank"] {
        let cat = Category::new(name);
        let several = scenes.iter().filter(|s| s.target_count(&cat) >= 2).count();
        assert!(several >= 15, "{name}: only {several} scenes with ≥ 2 target cells");
    }
}

/// Objects sit on the terrain their context requires.
#[test]
fn objects_are_placed_by_context() {
    use terrain::Terrain;
    let world = World::new(WorldConfig::default());
    let mut checked = 0;
    for i in 0..200 {
        let scene = world.scene(i);
        let map = scene.terrain.as_ref().unwrap();
        for obj in &scene.objects {
            let c = crate::geometry::centroid(&obj.polygon);
            let t = map.get(c.x.floor() as i32, c.y.floor() as i32).expect("object centre outside the scene");
            let ok = match obj.category.as_str() {
                "ship" => t == Terrain::Water,
                "plane" | "helicopter" => t == Terrain::Apron,
                "storage-tank" => t == Terrain::Industrial,
                "swimming-pool" => t == Terrain::Urban,
                "harbor" => t == Terrain::Dock,
                _ => continue,
            };
            assert!(ok, "scene {i}: {} on {:?}", obj.category, t);
            checked += 1;
        }
    }
    assert!(checked > 300, "only {checked} objects checked");
}

/// FNV-1a over a scene's pixels, its labelled cells and its terrain fractions.
fn fingerprint(s: &crate::scene::GriddedScene) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h = (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3);
        }
    };
    eat(s.image.as_raw());
    for (cat, cells) in &s.labels {
        eat(cat.as_str().as_bytes());
        eat(&cells.iter().map(|&c| u8::from(c)).collect::<Vec<_>>());
    }
    if let Some(t) = &s.terrain {
        eat(format!("{t:?}").as_bytes());
    }
    h
}

/// The golden world: every number the README reports comes from these scenes, and every process
/// regenerates them, so a silent change of the generator must fail here first. Update the
/// pinned values only together with the README's tables.
#[test]
fn the_default_world_is_the_one_the_readme_reports() {
    let world = World::new(WorldConfig::default());
    let pinned = [(0usize, GOLDEN[0]), (1, GOLDEN[1]), (1777, GOLDEN[2]), (2999, GOLDEN[3])];
    let got: Vec<u64> = pinned.iter().map(|&(i, _)| fingerprint(&world.gridded(i))).collect();
    assert_eq!(got, pinned.map(|(_, h)| h), "scene fingerprints changed");
    let test: Vec<_> = world.gridded_split(Split::Test);
    let holding = |name: &str| test.iter().filter(|s| s.target_count(&Category::new(name)) > 0).count();
    assert_eq!(
        (test.len(), holding("ship"), holding("plane"), holding("large-vehicle")),
        (990, 605, 254, 473),
        "the README's per-split counts"
    );
}

const GOLDEN: [u64; 4] = [16430375810485605722, 4072691540370351880, 15183234043807174896, 6542776644192214209];

/// Position gives no target away: the prior (the train split's per-cell target frequencies,
/// queried best-first) finds at B = 5 at most 1.3× what random finds on the test scenes that
/// hold the target. The prior never adapts, so its ANT is the mass of its five cells.
#[test]
fn no_cell_is_where_targets_usually_are() {
    let world = World::new(WorldConfig::default());
    let train: Vec<_> = (0..1500).map(|i| world.gridded_train(i)).collect();
    let test: Vec<_> = world.gridded_split(Split::Test);
    for name in ["ship", "plane", "large-vehicle", "small-vehicle", "storage-tank"] {
        let cat = Category::new(name);
        let mut freq = [0.0f64; 25];
        for s in &train {
            s.targets(&cat).iter().enumerate().filter(|(_, t)| **t).for_each(|(c, _)| freq[c] += 1.0);
        }
        let mut order: Vec<usize> = (0..25).collect();
        order.sort_by(|&a, &b| freq[b].total_cmp(&freq[a]));
        let holding: Vec<_> = test.iter().filter(|s| s.target_count(&cat) > 0).collect();
        let prior: f64 =
            holding.iter().map(|s| order[..5].iter().filter(|&&c| s.targets(&cat)[c]).count() as f64).sum();
        let random: f64 = holding.iter().map(|s| s.target_count(&cat) as f64 * 5.0 / 25.0).sum();
        let ratio = prior / random;
        println!("{name:>14}: in {:3}/{} test scenes, prior / random at B = 5: {ratio:.2}", holding.len(), test.len());
        assert!(ratio <= 1.3, "{name}: the prior finds {ratio:.2}× random");
    }
}

/// The train stream starts with the train split and never reaches val or test.
#[test]
fn the_train_stream_is_disjoint_from_val_and_test() {
    let world = World::new(WorldConfig { scenes: 60, ..WorldConfig::default() });
    assert_eq!(world.train_scene(7).image, world.scene(7).image);
    let eval: Vec<_> = world.split(Split::Val).chain(world.split(Split::Test)).map(|i| world.scene(i).image).collect();
    for i in 0..200 {
        let s = world.train_scene(i).image;
        assert!(eval.iter().all(|e| *e != s), "train-stream scene {i} is a val/test scene");
    }
}
