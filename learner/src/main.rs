//! `diffvas-learner`: the learner process.

fn main() -> std::process::ExitCode {
    eprintln!("diffvas-learner: {}", diffvas_learner::NOT_YET);
    std::process::ExitCode::from(2)
}
