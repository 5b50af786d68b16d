use super::*;

fn request() -> ReconRequest {
    ReconRequest {
        request_id: 42,
        grid: GridSpec::new(5, 5),
        cell_px: 16,
        observed: vec![ObservedPatch { cell: 3, rgb: vec![7; 768] }, ObservedPatch { cell: 24, rgb: vec![9; 768] }],
        samples: 4,
        decode: false,
        latent_dim: 8,
    }
}

#[test]
fn every_message_round_trips() {
    let req = request();
    assert_eq!(decode::<ReconRequest>(&encode(&req)).unwrap(), req);
    let reply = ReconReply {
        request_id: 42,
        result: Ok(Reconstruction { latent_dim: 8, latents: vec![0.5; 200], uncertainty: vec![0.1; 25], rgb: None }),
        checkpoint: "cgm-000100".into(),
    };
    assert_eq!(decode::<ReconReply>(&encode(&reply)).unwrap(), reply);
    let failed = ReconReply { request_id: 1, result: Err("grid 9x9 unsupported".into()), checkpoint: String::new() };
    assert_eq!(decode::<ReconReply>(&encode(&failed)).unwrap(), failed);
    let traj = Trajectory {
        actor: "actor-0".into(),
        policy_version: 9,
        targets: vec!["ship".into()],
        target_embedding: vec![0.25; 384],
        budget: 5,
        found: 1,
        target_cells: vec![true; 25],
        steps: vec![TrajectoryStep {
            inputs: vec![1.0; 10],
            legal: vec![true; 25],
            action: 3,
            log_prob: -2.5,
            value: 0.3,
            reward: 1.0,
            done: true,
        }],
    };
    assert_eq!(decode::<Trajectory>(&encode(&traj)).unwrap(), traj);
    let w = PolicyWeights { version: 3, episodes: 40, last: true, model: "{}".into(), record: vec![1, 2, 3] };
    assert_eq!(decode::<PolicyWeights>(&encode(&w)).unwrap(), w);
    let e = Evaluation {
        evaluator: "evaluator-0".into(),
        version: 3,
        episodes: 40,
        budget: 5,
        episodes_per_category: 200,
        categories: vec!["ship".into(), "plane".into()],
        ant: vec![1.25, 2.0],
        ant_ci95: vec![0.1, 0.12],
    };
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
    assert_eq!(decode::<ReconRequest>(&stale), Err(MsgError::Version { name: "ReconRequest", found: 0, expected: 2 }));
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
