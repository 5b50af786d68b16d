use super::*;

fn request() -> ReconRequest {
    ReconRequest {
        request_id: 42,
        grid: GridSpec::new(5, 5),
        cell_px: 16,
        observed: vec![ObservedPatch { cell: 3, rgb: vec![7; 768] }, ObservedPatch { cell: 24, rgb: vec![9; 768] }],
        samples: 4,
        decode: false,
        return_samples: false,
        latent_dim: 8,
        seed: 7,
    }
}

fn reply() -> ReconReply {
    ReconReply {
        request_id: 42,
        result: Ok(Reconstruction {
            latent_dim: 8,
            latents: vec![0.5; 200],
            uncertainty: vec![0.1; 25],
            rgb: None,
            samples: Vec::new(),
        }),
        checkpoint: "cgm-000100".into(),
    }
}

/// A trajectory that fits a 4-cell grid with 2 features per cell and 3-wide text.
fn trajectory() -> Trajectory {
    Trajectory {
        actor: "actor-0".into(),
        policy_version: 1,
        targets: vec!["ship".into()],
        target_embedding: vec![0.25; 3],
        budget: 2,
        found: 1,
        target_cells: vec![false, true, false, false],
        steps: vec![TrajectoryStep {
            inputs: vec![0.5; 8],
            legal: vec![true; 4],
            action: 1,
            log_prob: -1.0,
            value: 0.3,
            reward: 1.0,
            done: true,
            routed: None,
        }],
    }
}

fn evaluation() -> Evaluation {
    Evaluation {
        evaluator: "evaluator-0".into(),
        version: 3,
        episodes: 40,
        budget: 5,
        episodes_per_category: 200,
        categories: vec!["ship".into(), "plane".into()],
        ant: vec![1.25, 2.0],
        ant_ci95: vec![0.1, 0.12],
    }
}

#[test]
fn every_message_round_trips() {
    let req = request();
    assert_eq!(decode::<ReconRequest>(&encode(&req)).unwrap(), req);
    let reply = reply();
    assert_eq!(decode::<ReconReply>(&encode(&reply)).unwrap(), reply);
    let failed = ReconReply { request_id: 1, result: Err("grid 9x9 unsupported".into()), checkpoint: String::new() };
    assert_eq!(decode::<ReconReply>(&encode(&failed)).unwrap(), failed);
    let traj = trajectory();
    assert_eq!(decode::<Trajectory>(&encode(&traj)).unwrap(), traj);
    let w = PolicyWeights { version: 3, episodes: 40, last: true, model: "{}".into(), record: vec![1, 2, 3] };
    assert_eq!(decode::<PolicyWeights>(&encode(&w)).unwrap(), w);
    let e = evaluation();
    assert_eq!(decode::<Evaluation>(&encode(&e)).unwrap(), e);
}

#[test]
fn malformed_frames_are_errors_not_panics() {
    let bytes = encode(&request());
    assert!(matches!(decode::<ReconRequest>(&[]), Err(MsgError::Frame { .. })));
    assert!(matches!(decode::<ReconRequest>(b"XX\x01\x01\x00"), Err(MsgError::Frame { .. })));
    assert!(matches!(decode::<ReconReply>(&bytes), Err(MsgError::Frame { .. })), "wrong kind");
    let mut stale = bytes.clone();
    stale[3] = 0;
    assert_eq!(
        decode::<ReconRequest>(&stale),
        Err(MsgError::Version { name: "ReconRequest", found: 0, expected: ReconRequest::VERSION })
    );
    // Every truncation fails cleanly.
    for cut in 0..bytes.len() {
        assert!(decode::<ReconRequest>(&bytes[..cut]).is_err(), "truncated at {cut}");
    }
    let mut trailing = bytes.clone();
    trailing.push(0);
    assert!(matches!(decode::<ReconRequest>(&trailing), Err(MsgError::Decode { .. })));
}

#[test]
fn oversized_and_hostile_lengths_are_refused() {
    let big = vec![0u8; ReconRequest::MAX_BYTES + 1];
    assert!(matches!(decode::<ReconRequest>(&big), Err(MsgError::TooLarge { .. })));
    // A frame whose vector claims 2^62 elements must fail without trying to allocate them.
    let mut hostile =
        encode(&PolicyWeights { version: 1, episodes: 0, last: false, model: String::new(), record: vec![] });
    hostile.truncate(8); // header, then version, episodes and last (one byte each)
    hostile.push(253); // bincode varint marker: a u64 length (of the model string) follows
    hostile.extend_from_slice(&(1u64 << 62).to_le_bytes());
    assert!(matches!(decode::<PolicyWeights>(&hostile), Err(MsgError::Decode { .. })));
    // Random garbage after a valid header never panics.
    let mut x = 0x1234_5678_9abc_def0u64;
    for _ in 0..2000 {
        let mut junk = encode(&request())[..5].to_vec();
        for _ in 0..(x % 64) {
            x = crate::world::noise::mix64(x);
            junk.push(x as u8);
        }
        let _ = decode::<ReconRequest>(&junk);
    }
}

/// A seeded malformed variant of `valid`: random bytes, a truncation, one to three flipped
/// bytes, a foreign version, or extra bytes.
fn mangled(valid: &[u8], rng: &mut rand_chacha::ChaCha8Rng) -> Vec<u8> {
    use rand::Rng;
    let mut v = valid.to_vec();
    match rng.random_range(0..5) {
        0 => return (0..rng.random_range(0..512)).map(|_| rng.random()).collect(),
        1 => v.truncate(rng.random_range(0..valid.len())),
        2 => {
            for _ in 0..rng.random_range(1..=3) {
                let i = rng.random_range(0..v.len());
                v[i] ^= rng.random_range(1..=255u8);
            }
        }
        3 => v[3] = v[3].wrapping_add(rng.random_range(1..=255u8)),
        _ => v.extend((0..rng.random_range(1..16)).map(|_| rng.random::<u8>())),
    }
    v
}

/// Property: whatever bytes arrive, every decoder and then every validator (and the weights'
/// network loader) returns a verdict; none panics. 3,000 seeded manglings per message type.
#[test]
fn every_decoder_and_validator_survives_mangled_input() {
    use rand::SeedableRng;

    use crate::{
        msg::{validate, weights::PolicyShape},
        nn::{device, tcpm::TcpmConfig},
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0xdec0de);
    const N: usize = 3000;
    let recon_shape = validate::ReconShape { grid: GridSpec::new(5, 5), cell_px: 16, latent_dim: 8, every_cell: false };
    let req = request();
    for _ in 0..N {
        if let Ok(r) = decode::<ReconRequest>(&mangled(&encode(&req), &mut rng)) {
            let _ = validate::recon_request(r, &recon_shape);
        }
    }
    let reply = reply();
    for _ in 0..N {
        if let Ok(ReconReply { result: Ok(r), .. }) = decode::<ReconReply>(&mangled(&encode(&reply), &mut rng)) {
            let _ = validate::reconstruction(&req, r);
        }
    }
    let traj = trajectory();
    let traj_shape = validate::TrajectoryShape { cells: 4, features: 2, text_dim: 3 };
    // Valid bases, so that manglings reach the validators' deeper checks.
    let expected = validate::TrajectoryExpected { shape: traj_shape, published: 0..=3, sender: &traj.actor };
    assert!(validate::trajectory(traj.clone(), &expected).is_ok());
    for _ in 0..N {
        if let Ok(t) = decode::<Trajectory>(&mangled(&encode(&traj), &mut rng)) {
            let _ = validate::trajectory(t, &expected);
        }
    }
    let dev = device::cpu();
    let net = TcpmConfig::new(4, 2).with_text_dim(3).with_d_model(8).with_heads(2).with_layers(1);
    let weights = encode(&PolicyWeights::from_model(2, 10, false, &net, &net.init(&dev)));
    let weights_shape = PolicyShape { cells: 4, text_dim: 3, adopted: None };
    for _ in 0..N / 10 {
        // Loading a network is the slow part: a tenth as many.
        if let Ok(w) = decode::<PolicyWeights>(&mangled(&weights, &mut rng))
            && let Ok(w) = validate::weights(w, Some(2))
        {
            let _ = w.to_model(&weights_shape, &dev);
        }
    }
    let eval = evaluation();
    assert!(validate::evaluation(eval.clone(), 0..=3).is_ok());
    for _ in 0..N {
        if let Ok(e) = decode::<Evaluation>(&mangled(&encode(&eval), &mut rng)) {
            let _ = validate::evaluation(e, 0..=3);
        }
    }
    for _ in 0..N {
        let _ = decode::<Stamp>(&mangled(&encode(&Stamp { incarnation: 7, seq: 9, tag: None }), &mut rng));
    }
    let stats = serde_json::to_vec(&RoleStats::default().metric("losses/entropy", 1.5)).unwrap();
    for _ in 0..N {
        let _ = serde_json::from_slice::<RoleStats>(&mangled(&stats, &mut rng));
    }
}

#[test]
fn non_finite_stats_travel_as_null_and_read_back_as_nan() {
    let s = RoleStats::default().metric("losses/entropy", f64::NAN).metric("charts/episodes", 3.0);
    let json = serde_json::to_string(&s).unwrap();
    assert!(json.contains("\"losses/entropy\":null"), "{json}");
    let back: RoleStats = serde_json::from_str(&json).unwrap();
    assert!(back.get("losses/entropy").is_nan());
    assert_eq!(back.get("charts/episodes"), 3.0);
}
