//! A stand-alone `forkmesh latency`, wired the way the forkmesh executable
//! wires it: `latency [--quick] [--json FILE] ...` measures, and the peers it
//! starts are this executable again as `latency latency-peer <role> <args...>`.
//!
//! cargo run --release -p forkmesh-latency --example latency -- --quick

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "latency",
    about = "forkmesh transport latency: iceoryx2 against Unix and TCP sockets"
)]
struct Cli {
    #[command(flatten)]
    args: latency::LatencyArgs,
}

fn main() {
    let argv: Vec<String> = std::env::args().collect();
    let result = if argv.get(1).map(String::as_str) == Some(latency::PEER_SUBCOMMAND) {
        match argv.get(2) {
            Some(role) => latency::peer_main(role, &argv[3..]),
            None => Err(anyhow::anyhow!(
                "usage: latency latency-peer <role> [args...]"
            )),
        }
    } else {
        latency::run(&Cli::parse().args).map(|_| ())
    };
    if let Err(e) = result {
        eprintln!("latency: {e:#}");
        std::process::exit(1);
    }
}
