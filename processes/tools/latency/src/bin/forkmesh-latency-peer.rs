//! The far end of a latency measurement, for tests and benches:
//! `forkmesh-latency-peer <role> <args...>`, the same entry point as the
//! hidden `forkmesh latency-peer` subcommand.

fn main() {
    let mut args = std::env::args().skip(1);
    let Some(role) = args.next() else {
        eprintln!("usage: forkmesh-latency-peer <echo|burn|stamp> [args...]");
        std::process::exit(2);
    };
    let rest: Vec<String> = args.collect();
    if let Err(e) = latency::peer_main(&role, &rest) {
        eprintln!("forkmesh-latency-peer: {e:#}");
        std::process::exit(1);
    }
}
