//! `diffvas-diffusion-worker`: the diffusion-worker process.

fn main() -> std::process::ExitCode {
    eprintln!("diffvas-diffusion-worker: {}", diffvas_diffusion_worker::NOT_YET);
    std::process::ExitCode::from(2)
}
