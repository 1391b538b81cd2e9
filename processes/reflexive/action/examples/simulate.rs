//! `cargo run --example sim -- <simulate args>`: the offline simulator until
//! the lead wires it into `forkmesh simulate`.
use clap::Parser;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: action::offline::SimulateArgs,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let summary = action::offline::simulate(&cli.args)?;
    println!("{summary}");
    Ok(())
}
