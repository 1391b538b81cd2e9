//! Properties of the sequencer on arbitrary input, for `cargo test`
//! (arbtest) and the cargo-fuzz targets in `fuzz/`: any sequence of valid
//! samples (plans, action status, vehicle state, poses, pallet estimates,
//! operator presses, a safe stop) never panics the core, and everything it
//! publishes passes the checks its readers apply; any checkpoint bytes
//! either are refused or resume a sequencer that behaves so too.

use crate::core::{Geometry, Inputs, Progress, Sequencer};
use arbitrary::{Result, Unstructured};
use shared::config::MissionParams;
use shared::fuzz as any;
use shared::geometry::Pose2;
use shared::msg::ActionCommand;
use shared::validate::Validate;

fn sequencer() -> Sequencer {
    Sequencer::new(
        MissionParams {
            avoid_timeout_s: 5.0,
            camera_timeout_s: 2.0,
            step_timeout_s: 30.0,
            backout_m: 1.0,
            ..Default::default()
        },
        Geometry { front_m: 0.35 },
    )
}

/// Run `s` through up to 60 ticks of arbitrary valid inputs; every output
/// is checked. Returns its last checkpoint.
fn drive(u: &mut Unstructured, s: &mut Sequencer, revision: u32) -> Result<Progress> {
    let mut now = 1_000_000_000u64;
    let mut revision = revision;
    let (mut plan, mut action, mut vehicle, mut pallet, mut op) = (None, None, None, None, None);
    let mut last = ActionCommand::default();
    let mut pose = None;
    for _ in 0..u.int_in_range(1..=60)? {
        now += u64::from(u.int_in_range(1..=3000u32)?) * 1_000_000;
        if u.ratio(1, 5)? {
            revision += u32::from(u.ratio(3, 4)?);
            plan = Some(any::plan(u, revision)?);
        }
        if u.arbitrary()? {
            action = Some(any::action_status(u, &last, now)?);
        }
        if u.ratio(1, 3)? {
            vehicle = Some(any::vehicle_state(u, now)?);
        }
        if u.ratio(1, 3)? {
            let p = any::pose(u, now)?;
            pose = p.valid.then_some(Pose2::new(p.x_m, p.y_m, p.theta_rad));
        }
        if u.ratio(1, 4)? {
            pallet = Some(any::pallet(u, now)?);
        }
        if u.ratio(1, 6)? {
            op = Some(any::operator(u)?);
        }
        let safe_stop = u.ratio(1, 20)?.then_some("restart intensity exceeded");
        let stale = if u.ratio(1, 10)? {
            u.int_in_range(1..=0x1f)?
        } else {
            0
        };
        let out = s.tick(&Inputs {
            now_ns: now,
            plan: plan.as_ref(),
            action: action.as_ref(),
            vehicle: vehicle.as_ref(),
            pose,
            pallet: pallet.as_ref(),
            operator: op.as_ref(),
            safe_stop,
            stale,
        });
        if let Some(c) = out.command {
            if let Err(e) = c.check() {
                panic!("the sequencer published an action command readers refuse ({e}): {c:?}");
            }
            last = c;
        }
        for t in &out.transitions {
            if let Err(e) = t.check() {
                panic!("the sequencer published a state readers refuse ({e}): {t:?}");
            }
        }
        let m = s.message(now, 1);
        m.check()
            .unwrap_or_else(|e| panic!("sequencer/state refused ({e}): {m:?}"));
    }
    let r = s.progress().clone();
    if let Err(e) = shared::checkpoint::Consistent::check(&r) {
        panic!("the sequencer's own checkpoint is refused on restart ({e}): {r:?}");
    }
    Ok(r)
}

/// Arbitrary valid inputs: no panic, valid outputs, a consistent checkpoint.
pub fn inputs(u: &mut Unstructured) -> Result<()> {
    drive(u, &mut sequencer(), 0).map(|_| ())
}

/// Arbitrary checkpoint bytes (often a real checkpoint with bytes changed):
/// refused, or a sequencer resumed from them behaves as above.
pub fn checkpoint(u: &mut Unstructured) -> Result<()> {
    let bytes = shared::fuzz::checkpoint_bytes(u, 300, |u| drive(u, &mut sequencer(), 0))?;
    if let Ok(r) = shared::checkpoint::decode::<Progress>(&bytes) {
        let mut s = sequencer();
        s.resume_from(&r);
        drive(u, &mut s, r.revision)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_core_takes_any_valid_input() {
        shared::fuzz::run_for("sequencer inputs", 2000, inputs);
    }

    #[test]
    fn any_checkpoint_is_refused_or_resumes() {
        shared::fuzz::run_for("sequencer checkpoint", 2000, checkpoint);
    }
}
