//! Properties of the deliberative layer on arbitrary input, for `cargo
//! test` (arbtest) and the cargo-fuzz targets in `fuzz/`: any sequence of
//! valid task requests (known and unknown names, cancels), sequencer states
//! (replans, completions, failures, a restarted sequencer's counts) and poses
//! never panics it, every plan it publishes passes the sequencer's checks,
//! and its own checkpoint is consistent; any checkpoint bytes are refused or
//! resume a layer that behaves so too.

use crate::core::{Deliberative, State};
use crate::tasks::TaskPlanner;
use arbitrary::{Result, Unstructured};
use shared::fuzz as any;
use shared::msg::{NOT_A_NODE, SeqState, SequencerState, TaskRequest, name};
use shared::validate::Validate;

fn layer() -> Deliberative {
    let planner = TaskPlanner::new(any::map(), &any::vehicle_config()).expect("the map plans");
    Deliberative::new(planner)
}

const NAMES: [&str; 7] = ["P1", "P2", "pickup", "drop", "home", "", "v3"];

fn drive(u: &mut Unstructured, d: &mut Deliberative) -> Result<State> {
    let mut seq = 0u64;
    let mut state = SequencerState::default();
    for step in 0..u.int_in_range(1..=40u64)? {
        if u.ratio(1, 3)? {
            d.on_pose(&shared::msg::Pose {
                x_m: any::num(u, -5.0, 35.0)?,
                y_m: any::num(u, -5.0, 25.0)?,
                theta_rad: any::num(u, -4.0, 4.0)?,
                valid: true,
                ..Default::default()
            });
        }
        if u.ratio(1, 4)? {
            seq += 1;
            // The map's one task either way half of the time, else any names.
            let (pallet, from, to) = match u.int_in_range(0..=3)? {
                0 => ("P1", "pickup", "drop"),
                1 => ("P1", "drop", "pickup"),
                _ => (*u.choose(&NAMES)?, *u.choose(&NAMES)?, *u.choose(&NAMES)?),
            };
            d.on_request(&TaskRequest {
                stamp_ns: step,
                seq,
                cancel: u.ratio(1, 6)?,
                pallet: name(pallet),
                from: name(from),
                to: name(to),
                ..Default::default()
            });
        }
        if u.ratio(1, 3)? {
            // Counts mostly go up; a restarted sequencer starts from 0.
            let bump = |u: &mut Unstructured, v: u32| -> Result<u32> {
                Ok(match u.int_in_range(0..=5)? {
                    0 => 0,
                    1 | 2 => v + 1,
                    _ => v,
                })
            };
            state.replan_requests = bump(u, state.replan_requests)?;
            state.tasks_completed = bump(u, state.tasks_completed)?;
            state.task_id = u.int_in_range(0..=4)?;
            state.state = *u.choose(&SeqState::ALL)? as u8;
            state.step_index = u.int_in_range(0..=12)?;
            state.failed_from = *u.choose(&[NOT_A_NODE, 0, 1, 2, 7, 9, 40])?;
            state.failed_to = *u.choose(&[NOT_A_NODE, 0, 1, 2, 3, 8, 500])?;
            d.on_sequencer(&state);
        }
        if let Some(p) = d.poll(step)
            && let Err(e) = p.check()
        {
            panic!("the deliberative layer published a plan readers refuse ({e}): {p:?}");
        }
    }
    let r = d.state().clone();
    if let Err(e) = shared::checkpoint::Consistent::check(&r) {
        panic!("the deliberative layer's own checkpoint is refused on restart ({e}): {r:?}");
    }
    Ok(r)
}

/// Arbitrary valid inputs: no panic, valid plans, a consistent checkpoint.
pub fn inputs(u: &mut Unstructured) -> Result<()> {
    drive(u, &mut layer()).map(|_| ())
}

/// Arbitrary checkpoint bytes (often a real one with bytes changed): refused,
/// or a layer resumed from them behaves as above.
pub fn checkpoint(u: &mut Unstructured) -> Result<()> {
    let bytes = shared::fuzz::checkpoint_bytes(u, 600, |u| drive(u, &mut layer()))?;
    if let Ok(r) = shared::checkpoint::decode::<State>(&bytes) {
        let mut d = Deliberative::resume(layer().planner, r);
        drive(u, &mut d)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every input a fuzzer found a failure with, kept in
    /// fuzz/crashes/deliberative/ (the first bit of a file picks the
    /// property, as the cargo-fuzz target does).
    #[test]
    fn saved_crash_inputs_pass() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../fuzz/crashes/deliberative");
        let mut n = 0;
        for f in std::fs::read_dir(&dir).unwrap() {
            let data = std::fs::read(f.unwrap().path()).unwrap();
            let mut u = Unstructured::new(&data);
            let _ = match u.arbitrary::<bool>() {
                Ok(true) => inputs(&mut u),
                _ => checkpoint(&mut u),
            };
            n += 1;
        }
        assert!(n > 0, "no saved inputs in {}", dir.display());
    }

    #[test]
    fn the_layer_takes_any_valid_input() {
        shared::fuzz::run_for("deliberative inputs", 2000, inputs);
    }

    #[test]
    fn any_checkpoint_is_refused_or_resumes() {
        shared::fuzz::run_for("deliberative checkpoint", 2000, checkpoint);
    }
}
