//! Properties of the action process's core on arbitrary input, for `cargo
//! test` (arbtest) and the cargo-fuzz targets in `fuzz/`: any sequence of
//! valid action commands (every mode, speed limits down to below v_min, any
//! via points), poses, PLC states and scans never panics it; a command the
//! laws cannot run is refused, never a crash; every motor command it
//! publishes passes the bridge's check and stays within the vehicle's
//! limits.

use crate::core::{ActionCore, ActionGoal, goal_of, limits_of};
use arbitrary::{Result, Unstructured};
use shared::fuzz as any;
use shared::validate::Validate;

pub fn commands(u: &mut Unstructured) -> Result<()> {
    let cfg = any::vehicle_config();
    let mut core = ActionCore::new(&cfg).expect("the shipped config");
    let mut now = 1_000_000_000u64;
    for step in 0..u.int_in_range(1..=80u64)? {
        now += u64::from(u.int_in_range(1..=400u32)?) * 1_000_000;
        if u.ratio(1, 8)? {
            let c = any::action_command(u, step + 1)?;
            // As the process does: refused (it stands) or taken.
            if goal_of(&c)
                .and_then(|g| core.command_with(&g, limits_of(&c)))
                .is_err()
            {
                core.command(&ActionGoal::Idle)
                    .expect("idle is always taken");
            }
        }
        if u.ratio(1, 3)? {
            core.on_vehicle(any::vehicle_state(u, now)?);
        }
        if u.ratio(1, 2)? {
            core.on_pose(any::pose(u, now)?);
        }
        if u.ratio(1, 6)? {
            core.on_scan(&any::scan(u, now)?);
        }
        let (m, st) = core.tick(now);
        if let Err(e) = m.check() {
            panic!("the action process published a command the bridge refuses ({e}): {m:?}");
        }
        let l = &cfg.limits;
        assert!(m.v_mps.abs() <= l.v_max_mps + 1e-9, "{m:?}");
        assert!(m.steer_rad.abs() <= l.steer_max_rad + 1e-9, "{m:?}");
        assert!(
            (st.distance_m >= 0.0 || st.distance_m.is_nan()) && !st.v_value.is_infinite(),
            "{st:?}"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_core_takes_any_valid_input() {
        shared::fuzz::run_for("action commands", 3000, commands);
    }

    /// Found by the property in CI: a first step that went on from a PLC
    /// state reporting -1.97 m/s and -1.6 rad (beyond the limits) published
    /// them as a command. The measured motion is clamped to the limits now.
    #[test]
    fn a_measured_motion_beyond_the_limits_is_not_commanded() {
        arbtest::arbtest(commands).seed(0xe132_ba24_0000_0028).run();
    }
}
