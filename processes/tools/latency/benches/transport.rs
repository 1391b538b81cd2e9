//! `cargo bench -p forkmesh-latency`: the quick transport cases (quiet
//! machine, no load), printed as the tool's table.

fn main() -> anyhow::Result<()> {
    let args = latency::LatencyArgs {
        cases: vec![latency::Group::Transport],
        ..latency::LatencyArgs::quick()
    };
    let peer = latency::Peer::standalone(env!("CARGO_BIN_EXE_forkmesh-latency-peer"));
    let report = latency::run_with_peer(&args, &peer)?;
    let missing = report.missing();
    anyhow::ensure!(missing.is_empty(), "incomplete report: {missing:?}");
    Ok(())
}
