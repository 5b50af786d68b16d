pub fn run(_a: TextArgs) -> anyhow::Result<()> { Ok(()) }
#[derive(clap::Args, Debug)]
pub struct TextArgs {}
