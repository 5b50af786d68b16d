//! Dataset readers on DOTA-format and xView fixtures written here, and on real DOTA images
//! (`DIFFVAS_DOTA_SAMPLE` or `../shared/data/dota-sample`; those tests are `#[ignore]`d, since
//! the images may not be redistributed, and `.ci/run` runs them); bad input must come back as
//! errors naming the file and line.

use std::path::PathBuf;

use diffvas_common::{
    Category, GridSpec,
    data::{
        DataError, DecodedData, DecodedImage, Gridding, RealData, decode, load_dota_dir, parse_dota_labels,
        source_image, tile,
    },
    scene::{GriddedScene, Scene},
    world::Split,
};

/// The six-image DOTA sample: `DIFFVAS_DOTA_SAMPLE`, or `shared/data/dota-sample` beside the repository.
fn dota_sample() -> PathBuf {
    let dir = std::env::var_os("DIFFVAS_DOTA_SAMPLE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dota-sample"));
    assert!(dir.is_dir(), "the DOTA sample is not at {} (set DIFFVAS_DOTA_SAMPLE)", dir.display());
    dir
}

/// A DOTA-format folder as the devkit lays it out, with two generated images.
#[test]
fn a_dota_format_folder_loads_with_its_labels() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("labelTxt")).unwrap();
    std::fs::create_dir_all(dir.path().join("images")).unwrap();
    for (name, w, h) in [("P0001", 320u32, 240u32), ("P0002", 200, 200)] {
        let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x % 256) as u8, (y % 256) as u8, 90]));
        img.save(dir.path().join(format!("images/{name}.png"))).unwrap();
    }
    let labels_1 = "imagesource:GoogleEarth\ngsd:0.5\n10 10 60 10 60 40 10 40 ship 0\n\
                    200 100 260 100 260 150 200 150 harbor 1\n100 100 120 100 120 120 100 120 small vehicle 0\n";
    std::fs::write(dir.path().join("labelTxt/P0001.txt"), labels_1).unwrap();
    std::fs::write(dir.path().join("labelTxt/P0002.txt"), "5 5 40 5 40 40 5 40 plane 0\n").unwrap();
    let scenes = load_dota_dir(dir.path()).unwrap().scenes;
    let names: Vec<&str> = scenes.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["P0001", "P0002"]);
    assert_eq!(scenes[0].objects.len(), 3);
    assert_eq!(scenes[0].objects.iter().filter(|o| o.difficult).count(), 1);
    assert_eq!(scenes[0].image.dimensions(), (320, 240));
    let cats: Vec<String> = scenes[0].objects.iter().map(|o| o.category.to_string()).collect();
    assert_eq!(cats, ["ship", "harbor", "small-vehicle"]);
    let g = GriddedScene::new(&scenes[1], GridSpec::new(4, 4), 8);
    assert_eq!(g.target_count(&Category::new("plane")), 1, "a 35-px plane in a 200-px image marks its corner cell");
}

#[test]
#[ignore = "needs the DOTA sample (DIFFVAS_DOTA_SAMPLE or ../shared/data/dota-sample); .ci/run runs it"]
fn dota_sample_loads_with_its_documented_counts() {
    let loaded = load_dota_dir(&dota_sample()).expect("the DOTA sample loads");
    assert!(loaded.skipped.is_empty(), "{:?}", loaded.skipped);
    let scenes = loaded.scenes;
    let names: Vec<&str> = scenes.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["P0075", "P0168", "P0706", "P0770", "P1088", "P1888"]);
    let count = |i: usize, cat: &str| scenes[i].objects.iter().filter(|o| o.category == Category::new(cat)).count();
    assert_eq!((count(0, "swimming-pool"), count(0, "roundabout")), (1, 1));
    assert_eq!((count(1, "plane"), count(1, "helicopter")), (27, 9));
    assert_eq!((count(2, "ship"), count(2, "harbor")), (531, 5));
    assert_eq!(
        (
            count(3, "tennis-court"),
            count(3, "swimming-pool"),
            count(3, "baseball-diamond"),
            count(3, "ground-track-field")
        ),
        (10, 9, 2, 1)
    );
    assert_eq!((count(4, "plane"), count(4, "small-vehicle"), count(4, "large-vehicle")), (22, 9, 3));
    assert_eq!((count(5, "large-vehicle"), count(5, "small-vehicle")), (50, 14));
    let total: usize = scenes.iter().map(|s| s.objects.len()).sum();
    let difficult: usize = scenes.iter().flat_map(|s| &s.objects).filter(|o| o.difficult).count();
    assert_eq!((total, difficult), (694, 6));
    assert_eq!(scenes[1].image.dimensions(), (2304, 1792));

    // Resized to the model resolution, boxes become cell labels.
    let grid = GridSpec::new(5, 5);
    let ships = GriddedScene::new(&scenes[2], grid, 16);
    assert_eq!(ships.image.dimensions(), (80, 80));
    let n_ship = ships.target_count(&Category::new("ship"));
    println!("P0706: {n_ship} of 25 cells hold a ship");
    assert!((5..=25).contains(&n_ship));
    let pool = GriddedScene::new(&scenes[0], grid, 16);
    assert_eq!(pool.target_count(&Category::new("swimming-pool")), 1, "one small pool marks one cell");
}

#[test]
#[ignore = "needs the DOTA sample (DIFFVAS_DOTA_SAMPLE or ../shared/data/dota-sample); .ci/run runs it"]
fn dota_sample_tiles_keep_every_object_somewhere() {
    let scenes = load_dota_dir(&dota_sample()).unwrap().scenes;
    let planes = &scenes[1]; // 2304 × 1792
    let tiles = tile(planes, 512);
    // 4.5 × 3.5 windows: the last column and row are flush with the far edges, nothing dropped.
    assert_eq!(tiles.len(), 5 * 4);
    assert!(tiles.iter().all(|t| t.image.dimensions() == (512, 512)));
    assert!(tiles.iter().any(|t| t.name.ends_with("@1792,1280")), "the bottom-right window");
    // Objects cut by a tile edge appear in both tiles, so the tiles hold at least as many.
    let kept: usize = tiles.iter().map(|t| t.objects.len()).sum();
    assert!(kept >= 30, "{kept}");
    let tiny = tile(&scenes[0], 4096);
    assert_eq!(tiny.len(), 1);
}

#[test]
fn malformed_dota_lines_are_errors_naming_file_and_line() {
    let path = PathBuf::from("P9999.txt");
    let ok = "imagesource:GoogleEarth\ngsd:0.1\n1 1 5 1 5 3 1 3 small vehicle 0\n2 2 6 2 6 4 2 4 Large-Vehicle\n";
    let objs = parse_dota_labels(ok, &path).unwrap();
    assert_eq!(objs.len(), 2);
    assert_eq!(objs[0].category, Category::new("small-vehicle"));

    let short = "1 1 5 1 5 3 ship 0\n";
    let e = parse_dota_labels(short, &path).unwrap_err();
    assert!(matches!(e, DataError::Parse { line: 1, .. }), "{e}");
    let nan = "gsd:1\n1 1 5 x 5 3 1 3 ship 0\n";
    let e = parse_dota_labels(nan, &path).unwrap_err();
    assert!(e.to_string().starts_with("P9999.txt:2: coordinate 4"), "{e}");
    let unknown = "1 1 5 1 5 3 1 3 spaceship 0\n";
    let e = parse_dota_labels(unknown, &path).unwrap_err();
    assert!(matches!(&e, DataError::UnknownCategory { line: 1, name, .. } if name == "spaceship"), "{e}");
    // The devkit's ImgSplit marks objects it cut with flag 2: they load, as truncated.
    let split = "1 1 5 1 5 3 1 3 ship 2\n1 1 5 1 5 3 1 3 ship 1\n";
    let objs = parse_dota_labels(split, &path).unwrap();
    assert!(objs[0].truncated && !objs[0].difficult && objs[1].difficult && !objs[1].truncated);
    let flag = "1 1 5 1 5 3 1 3 ship 3\n";
    assert!(parse_dota_labels(flag, &path).unwrap_err().to_string().contains("difficult flag is \"3\""));
    // A file saved with a UTF-8 byte-order mark reads as without one.
    let bom = "\u{feff}798.0 1 805 1 805 9 798 9 ship 0\n";
    assert_eq!(parse_dota_labels(bom, &path).unwrap().len(), 1);
}

/// The devkit's `ImgSplit` names its pieces `NAME__RATE__LEFT___UP`: every piece of one source
/// image lands in the same split, whatever the pieces' count.
#[test]
fn the_pieces_of_one_image_never_straddle_splits() {
    assert_eq!(source_image("P0004__1__0___824"), "P0004");
    assert_eq!(source_image("P0004__0.5__1648___0"), "P0004");
    for plain in ["P0004", "my__image", "a__b__c___d", "__1__0___0"] {
        assert_eq!(source_image(plain), plain);
    }
    // Six source images, the first cut into five pieces, the others into one or two.
    let grid = GridSpec::new(2, 2);
    let piece = |name: String| {
        let scene =
            Scene { name: name.clone(), image: image::RgbImage::new(16, 16), objects: Vec::new(), terrain: None };
        DecodedImage { name, scenes: vec![GriddedScene::new(&scene, grid, 8)] }
    };
    let mut images = Vec::new();
    for (k, pieces) in [5, 1, 2, 1, 2, 1].into_iter().enumerate() {
        images.extend((0..pieces).map(|p| piece(format!("P{k:04}__1__{}___0", p * 824))));
    }
    let data = DecodedData { dir: "pieces".into(), images, skipped: Vec::new(), from_cache: false };
    let sources = |split| {
        let mut s: Vec<String> = data.split(split).unwrap().iter().map(|g| source_image(&g.name).to_string()).collect();
        s.dedup();
        s
    };
    // By source image, 50/17/33 of six: three, one, two; by piece it would have cut P0000's
    // five pieces from the rest of its image's.
    assert_eq!(sources(Split::Train), ["P0000", "P0001", "P0002"]);
    assert_eq!(sources(Split::Val), ["P0003"]);
    assert_eq!(sources(Split::Test), ["P0004", "P0005"]);
    assert_eq!(data.split(Split::Train).unwrap().len(), 8, "every piece of the train images");
}

#[test]
fn a_truncated_jpeg_is_skipped_and_named() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("labelTxt")).unwrap();
    std::fs::create_dir_all(dir.path().join("images")).unwrap();
    let img = image::RgbImage::from_fn(128, 128, |x, y| image::Rgb([(x * 2) as u8, (y * 2) as u8, 40]));
    for name in ["full", "half"] {
        img.save(dir.path().join(format!("images/{name}.jpg"))).unwrap();
        std::fs::write(dir.path().join(format!("labelTxt/{name}.txt")), "1 1 5 1 5 3 1 3 ship 0\n").unwrap();
    }
    let half = dir.path().join("images/half.jpg");
    let bytes = std::fs::read(&half).unwrap();
    std::fs::write(&half, &bytes[..bytes.len() / 2]).unwrap();
    let loaded = load_dota_dir(dir.path()).unwrap();
    assert_eq!(loaded.scenes.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), ["full"]);
    let why = loaded.skipped[0].to_string();
    assert!(why.contains("half.jpg") && why.contains("truncated JPEG"), "{why}");
}

#[test]
fn missing_and_corrupt_files_are_skipped_and_reported_by_name() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("labelTxt")).unwrap();
    std::fs::create_dir_all(dir.path().join("images")).unwrap();
    std::fs::write(dir.path().join("labelTxt/A.txt"), "1 1 5 1 5 3 1 3 ship 0\n").unwrap();
    // Only unreadable images: an error naming the first problem.
    let e = load_dota_dir(dir.path()).unwrap_err();
    assert!(
        matches!(e, DataError::Empty { .. })
            && e.to_string().contains("no image for")
            && e.to_string().contains("A.txt"),
        "{e}"
    );
    std::fs::write(dir.path().join("images/A.png"), b"\x89PNG\r\n\x1a\nnot really a png").unwrap();
    let e = load_dota_dir(dir.path()).unwrap_err();
    assert!(e.to_string().contains("A.png"), "{e}");
    // Beside readable ones, a corrupt image and a malformed label file are skipped, each named.
    image::RgbImage::new(64, 64).save(dir.path().join("images/B.png")).unwrap();
    std::fs::write(dir.path().join("labelTxt/B.txt"), "1 1 5 1 5 3 1 3 plane 0\n").unwrap();
    image::RgbImage::new(64, 64).save(dir.path().join("images/C.png")).unwrap();
    std::fs::write(dir.path().join("labelTxt/C.txt"), "1 1 5 1 plane\n").unwrap();
    let loaded = load_dota_dir(dir.path()).unwrap();
    assert_eq!(loaded.scenes.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), ["B"]);
    let why: Vec<String> = loaded.skipped.iter().map(ToString::to_string).collect();
    assert!(why.len() == 2 && why[0].contains("A.png") && why[1].contains("C.txt:1"), "{why:?}");
    let e = load_dota_dir(&dir.path().join("nowhere")).unwrap_err();
    assert!(matches!(e, DataError::Empty { .. }), "{e}");
}

fn xview_fixture(features: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let img = image::RgbImage::from_pixel(200, 100, image::Rgb([10, 20, 30]));
    img.save(dir.path().join("100.png")).unwrap();
    let geo = dir.path().join("labels.geojson");
    std::fs::write(&geo, format!(r#"{{"type":"FeatureCollection","features":[{features}]}}"#)).unwrap();
    (dir, geo)
}

fn feature(image: &str, type_id: u32, bounds: &str) -> String {
    format!(
        r#"{{"type":"Feature","properties":{{"image_id":"{image}","type_id":{type_id},"bounds_imcoords":"{bounds}"}},"geometry":null}}"#
    )
}

/// The fixture decoded on a 2 × 4 grid of 16-px cells, no cache.
fn xview(dir: &tempfile::TempDir) -> Result<DecodedData, DataError> {
    let gridding = Gridding { tile: 0, grid: GridSpec::new(2, 4), cell_px: 16 };
    let cache = dir.path().join("cache");
    decode(&RealData::Xview(dir.path().to_path_buf()), gridding, Some(&cache), &|_, _| {})
}

#[test]
fn xview_geojson_becomes_scenes_with_class_names() {
    let fs = [
        feature("100.png", 18, "10,10,20,16"),
        feature("100.png", 86, "150,60,170,80"),
        feature("100.png", 75, "1,1,2,2"),
        feature("200.png", 18, "1,1,5,5"),
    ];
    let (dir, _geo) = xview_fixture(&fs.join(","));
    let decoded = xview(&dir).unwrap();
    assert_eq!(decoded.images.len(), 1, "200.png is not in the directory");
    let g = &decoded.images[0].scenes[0];
    let cats: Vec<&str> = g.categories().map(Category::as_str).collect();
    assert_eq!(cats, ["small-car", "storage-tank"], "ids 75 and 86: one undocumented, dropped");
    assert_eq!(g.targets(&Category::new("small car")), vec![true, false, false, false, false, false, false, false]);
    assert!(g.targets(&Category::new("storage tank"))[7]);
}

#[test]
fn bad_xview_features_are_errors_naming_the_feature() {
    let (dir, _) = xview_fixture(&[feature("100.png", 18, "1,1,5,5"), feature("100.png", 14, "1,1,5,5")].join(","));
    let e = xview(&dir).unwrap_err();
    assert!(matches!(&e, DataError::UnknownCategory { line: 2, name, .. } if name == "14"), "{e}");
    let (dir, geo) = xview_fixture(&feature("100.png", 18, "1,1,five,5"));
    let e = xview(&dir).unwrap_err();
    assert!(e.to_string().contains("labels.geojson:1: feature 1: bounds_imcoords"), "{e}");
    std::fs::write(&geo, "{\"features\": [").unwrap();
    assert!(matches!(xview(&dir).unwrap_err(), DataError::Parse { .. }));
}

/// A DOTA folder of `n` generated 240-px images with a ship each, plus one corrupt image.
fn folder_with_a_corrupt_image(n: usize) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("labelTxt")).unwrap();
    std::fs::create_dir_all(dir.path().join("images")).unwrap();
    for k in 0..n {
        let img = image::RgbImage::from_fn(240, 240, |x, y| image::Rgb([(x + k as u32) as u8, y as u8, 90]));
        img.save(dir.path().join(format!("images/P{k:04}.png"))).unwrap();
        std::fs::write(dir.path().join(format!("labelTxt/P{k:04}.txt")), "10 10 60 10 60 40 10 40 ship 0\n").unwrap();
    }
    std::fs::write(dir.path().join("images/P9999.png"), b"not a png").unwrap();
    std::fs::write(dir.path().join("labelTxt/P9999.txt"), "10 10 60 10 60 40 10 40 ship 0\n").unwrap();
    dir
}

#[test]
fn a_directory_is_decoded_once_and_read_back_from_the_cache() {
    let dir = folder_with_a_corrupt_image(7);
    let cache = tempfile::tempdir().unwrap();
    let gridding = Gridding { tile: 120, grid: GridSpec::new(5, 5), cell_px: 16 };
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let count = |_: usize, total: usize| {
        assert_eq!(total, 8);
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    };
    let first = decode(&RealData::Dota(dir.path().to_path_buf()), gridding, Some(cache.path()), &count).unwrap();
    assert!(!first.from_cache);
    assert_eq!(calls.into_inner(), 8, "progress once per image");
    assert_eq!(first.images.len(), 7);
    assert!(first.images.iter().all(|i| i.scenes.len() == 4), "240 px in 120-px tiles: 4 each");
    assert_eq!(first.skipped.len(), 1);
    assert!(first.skipped[0].contains("P9999.png"), "{:?}", first.skipped);
    let again = decode(&RealData::Dota(dir.path().to_path_buf()), gridding, Some(cache.path()), &|_, _| {
        panic!("nothing decoded")
    })
    .unwrap();
    assert!(again.from_cache);
    assert_eq!(again.skipped, first.skipped, "the skipped images are still named");
    let pixels = |d: &DecodedData| -> Vec<(String, Vec<u8>, usize)> {
        d.split(Split::Train)
            .unwrap()
            .iter()
            .map(|s| (s.name.clone(), s.image.as_raw().clone(), s.target_count(&Category::new("ship"))))
            .collect()
    };
    assert_eq!(pixels(&again), pixels(&first));
    // 7 images: train is the first 3 (50%), every tile of each.
    assert_eq!(first.split(Split::Train).unwrap().len(), 12);
    // Another gridding is another entry.
    let other = Gridding { tile: 0, ..gridding };
    assert!(
        !decode(&RealData::Dota(dir.path().to_path_buf()), other, Some(cache.path()), &|_, _| {}).unwrap().from_cache
    );
}

#[test]
fn a_changed_file_or_a_damaged_cache_decodes_again() {
    let dir = folder_with_a_corrupt_image(3);
    let cache = tempfile::tempdir().unwrap();
    let gridding = Gridding { tile: 0, grid: GridSpec::new(5, 5), cell_px: 16 };
    let decode =
        || decode(&RealData::Dota(dir.path().to_path_buf()), gridding, Some(cache.path()), &|_, _| {}).unwrap();
    assert!(!decode().from_cache);
    assert!(decode().from_cache);
    // A label file gains an object: stale.
    std::fs::write(dir.path().join("labelTxt/P0001.txt"), "10 10 60 10 60 40 10 40 ship 0\n0 0 9 0 9 9 0 9 plane 0\n")
        .unwrap();
    let changed = decode();
    assert!(!changed.from_cache);
    assert_eq!(changed.images[1].scenes[0].target_count(&Category::new("plane")), 1);
    // The stale entry was replaced, not kept beside the new one.
    let files: Vec<_> = std::fs::read_dir(cache.path()).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    // The cache file cut short: decoded again, not an error.
    let file = &files[0];
    let bytes = std::fs::read(file).unwrap();
    std::fs::write(file, &bytes[..bytes.len() / 2]).unwrap();
    let rebuilt = decode();
    assert!(!rebuilt.from_cache);
    assert_eq!(rebuilt.images.len(), 3);
    assert!(decode().from_cache, "and cached again");
}
