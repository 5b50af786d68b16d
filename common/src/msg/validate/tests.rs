use super::*;
use crate::msg::{ObservedPatch, RoutedDraw, TrajectoryStep};

const SHAPE: TrajectoryShape = TrajectoryShape { cells: 4, features: 2, text_dim: 3 };

fn step(action: u16, done: bool) -> TrajectoryStep {
    TrajectoryStep {
        inputs: vec![0.5; 8],
        legal: vec![true; 4],
        action,
        log_prob: -1.2,
        value: 0.1,
        reward: 1.0,
        done,
        routed: None,
    }
}

fn sample() -> Trajectory {
    Trajectory {
        actor: "actor-0".into(),
        policy_version: 3,
        targets: vec!["ship".into()],
        target_embedding: vec![0.1, 0.2, 0.3],
        budget: 3,
        found: 2,
        target_cells: vec![true, false, true, false],
        steps: vec![step(0, false), step(2, true)],
    }
}

fn refused(t: &Trajectory) -> String {
    trajectory_check(t).expect_err("must be refused").why
}

fn trajectory_check(t: &Trajectory) -> Result<(), Refusal> {
    check_trajectory(t, &TrajectoryExpected { shape: SHAPE, published: 0..=5, sender: "actor-0" })
}

#[test]
fn a_fitting_trajectory_passes_and_each_misfit_is_named() {
    assert_eq!(trajectory_check(&sample()), Ok(()));
    let mut t = sample();
    t.steps.clear();
    assert_eq!(refused(&t), "no steps");
    let mut t = sample();
    t.policy_version = 6;
    assert!(refused(&t).contains("never published"));
    let mut t = sample();
    t.actor = "actor-9".into();
    assert_eq!(refused(&t), "claims to be from actor-9 on actor-0's key");
    let mut t = sample();
    t.budget = 1;
    assert!(refused(&t).contains("budget 1"));
    let mut t = sample();
    t.target_cells.pop();
    assert!(refused(&t).contains("3 target-cell flags for 4 cells"));
    let mut t = sample();
    t.steps[0].reward = f32::NAN;
    assert!(refused(&t).contains("step 0: non-finite"));
    let mut t = sample();
    t.steps[1].inputs[3] = f32::INFINITY;
    assert!(refused(&t).contains("step 1: non-finite"));
    // Finite but huge inputs or values would still turn a PPO update into NaN.
    let mut t = sample();
    t.steps[1].inputs[3] = 1e30;
    assert!(refused(&t).contains("step 1: non-finite or absurd"));
    let mut t = sample();
    t.steps[0].value = -1e9;
    assert!(refused(&t).contains("step 0: non-finite or absurd"));
    let mut t = sample();
    t.target_embedding[0] = 1e6;
    assert!(refused(&t).contains("finite and small"));
    let mut t = sample();
    t.steps[1].action = 0;
    assert!(refused(&t).contains("step 1: action 0"), "a cell queried twice");
    let mut t = sample();
    t.steps[0].legal[0] = false;
    assert!(refused(&t).contains("step 0: action 0"), "an illegal cell");
    let mut t = sample();
    t.steps[0].action = 9;
    assert!(refused(&t).contains("action 9"));
    let mut t = sample();
    t.steps[0].log_prob = 0.7;
    assert!(refused(&t).contains("log-probability"));
    let mut t = sample();
    t.steps[0].done = true;
    assert!(refused(&t).contains("last step"));
    let mut t = sample();
    t.steps[1].done = false;
    assert!(refused(&t).contains("last step"));
    let mut t = sample();
    t.target_embedding.push(0.0);
    assert!(refused(&t).contains("4-wide"));
    let mut t = sample();
    t.steps[0].inputs.pop();
    assert!(refused(&t).contains("7 inputs"));
    let mut t = sample();
    t.found = 3;
    assert!(refused(&t).contains("3 hits in 2 steps"));
}

#[test]
fn a_routed_draw_passes_only_with_one_route_per_legal_start_within_the_budget() {
    let routes = vec![vec![0, 1, 2], vec![1], vec![2, 3], vec![3, 0]];
    let routed = |sharpness: f32, routes: Vec<Vec<u16>>| {
        let mut t = sample();
        t.steps[0].routed = Some(RoutedDraw { sharpness, routes });
        t
    };
    assert_eq!(trajectory_check(&routed(4.0, routes.clone())), Ok(()));
    for sharpness in [0.0, -1.0, f32::NAN, 65.0] {
        assert!(refused(&routed(sharpness, routes.clone())).contains("sharpness"), "{sharpness}");
    }
    assert!(refused(&routed(4.0, routes[..3].to_vec())).contains("step 0: 3 routes for 4 cells"));
    let misfits = [
        (1, vec![2]),          // begins elsewhere
        (1, vec![1, 1]),       // a cell twice
        (1, vec![1, 9]),       // no such cell
        (1, vec![]),           // a legal start without a route
        (0, vec![0, 1, 2, 3]), // longer than the budget of 3
    ];
    for (c, route) in misfits {
        let mut r = routes.clone();
        r[c] = route.clone();
        assert!(refused(&routed(4.0, r)).contains(&format!("route from cell {c}")), "{route:?}");
    }
    let mut t = routed(4.0, routes);
    t.steps[0].legal[3] = false;
    assert!(refused(&t).contains("route from cell 3"), "an illegal start with a route");
}

fn request() -> ReconRequest {
    ReconRequest {
        request_id: 1,
        grid: GridSpec::new(2, 2),
        cell_px: 2,
        observed: vec![ObservedPatch { cell: 1, rgb: vec![0; 12] }],
        samples: 2,
        decode: false,
        return_samples: false,
        latent_dim: 3,
        seed: 0,
    }
}

#[test]
fn requests_are_checked_against_the_workers_model() {
    let shape = ReconShape { grid: GridSpec::new(2, 2), cell_px: 2, latent_dim: 3, every_cell: false };
    assert_eq!(check_recon_request(&request(), &shape), Ok(()));
    let other = ReconShape { latent_dim: 8, ..shape };
    assert!(check_recon_request(&request(), &other).unwrap_err().why.contains("latent width 3 asked for"));
    let other = ReconShape { grid: GridSpec::new(3, 3), ..shape };
    assert!(check_recon_request(&request(), &other).unwrap_err().why.contains("grid 2x2"));
    let mut r = request();
    r.observed.push(ObservedPatch { cell: 1, rgb: vec![0; 12] });
    assert!(check_recon_request(&r, &shape).unwrap_err().why.contains("twice"));
    let mut r = request();
    r.observed[0].cell = 4;
    assert!(check_recon_request(&r, &shape).unwrap_err().why.contains("outside"));
    let mut r = request();
    r.samples = 0;
    assert!(check_recon_request(&r, &shape).is_err());
    // An autoencoder-only worker answers a request that observes every cell, and no other.
    let encoder = ReconShape { every_cell: true, ..shape };
    let e = check_recon_request(&request(), &encoder).unwrap_err().why;
    assert!(e.contains("1 of 4 cells observed") && e.contains("autoencoder only"), "{e}");
    let mut r = request();
    r.observed = (0..4).map(|cell| ObservedPatch { cell, rgb: vec![0; 12] }).collect();
    assert_eq!(check_recon_request(&r, &encoder), Ok(()));
}

#[test]
fn replies_must_fit_their_request() {
    let req = request();
    let good = Reconstruction {
        latent_dim: 3,
        latents: vec![0.25; 12],
        uncertainty: vec![0.1; 4],
        rgb: None,
        samples: Vec::new(),
    };
    assert_eq!(check_reconstruction(&req, &good), Ok(()));
    let wider = Reconstruction { latent_dim: 8, latents: vec![0.0; 32], ..good.clone() };
    assert!(check_reconstruction(&req, &wider).unwrap_err().why.contains("latent width 8"));
    let short = Reconstruction { latents: vec![0.0; 11], ..good.clone() };
    assert!(check_reconstruction(&req, &short).unwrap_err().why.contains("11 latents"));
    let zeros = Reconstruction { latents: vec![0.0; 12], ..good.clone() };
    assert!(check_reconstruction(&req, &zeros).unwrap_err().why.contains("every latent 0"));
    let nan = Reconstruction { uncertainty: vec![0.1, f32::NAN, 0.1, 0.1], ..good.clone() };
    assert!(check_reconstruction(&req, &nan).unwrap_err().why.contains("non-finite"));
    let decode = ReconRequest { decode: true, ..req.clone() };
    assert!(check_reconstruction(&decode, &good).unwrap_err().why.contains("no image"));
    let with_image = Reconstruction { rgb: Some(vec![0; 48]), ..good.clone() };
    assert_eq!(check_reconstruction(&decode, &with_image), Ok(()));
    assert!(check_reconstruction(&req, &with_image).is_err());
    // Samples come back only when asked for, all of them, and finite.
    let wants_samples = ReconRequest { return_samples: true, ..req.clone() };
    let per_sample = 12;
    let with_samples = Reconstruction { samples: vec![0.5; req.samples as usize * per_sample], ..good.clone() };
    assert_eq!(check_reconstruction(&wants_samples, &with_samples), Ok(()));
    assert!(check_reconstruction(&wants_samples, &good).unwrap_err().why.contains("0 sample latents"));
    assert!(check_reconstruction(&req, &with_samples).unwrap_err().why.contains("sample latents, expected 0"));
    let mut bad = with_samples.samples.clone();
    bad[3] = f32::INFINITY;
    let infinite = Reconstruction { samples: bad, ..good };
    assert!(check_reconstruction(&wants_samples, &infinite).unwrap_err().why.contains("non-finite"));
}

#[test]
fn versions_far_beyond_the_known_are_refused() {
    assert_eq!(check_weights_version(7, None), Ok(()));
    assert_eq!(check_weights_version(12 + MAX_VERSION_JUMP, Some(12)), Ok(()));
    assert!(check_weights_version(13 + MAX_VERSION_JUMP, Some(12)).is_err());
    assert!(check_weights_version(u64::MAX, None).is_err());
    let e = Evaluation {
        evaluator: "evaluator-0".into(),
        version: 2,
        episodes: 40,
        budget: 5,
        episodes_per_category: 10,
        categories: vec!["ship".into()],
        ant: vec![1.5],
        ant_ci95: vec![0.2],
    };
    assert_eq!(check_evaluation(&e, &(0..=2)), Ok(()));
    assert!(check_evaluation(&e, &(0..=1)).is_err());
    assert!(check_evaluation(&Evaluation { ant: vec![f64::NAN], ..e.clone() }, &(0..=2)).is_err());
    assert!(check_evaluation(&Evaluation { ant: vec![6.0], ..e.clone() }, &(0..=2)).is_err());
    assert!(
        check_evaluation(&Evaluation { categories: vec![], ant: vec![], ant_ci95: vec![], ..e }, &(0..=2)).is_err()
    );
}
