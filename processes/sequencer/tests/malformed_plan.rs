//! Hole 9 (issue 11): `PlanStep.via_count` above its array's length, read
//! from shared memory.
//!
//! Before: a travel step with via_count 40 (the arrays hold 32) was taken;
//! once path tracking reported via points reached, the sequencer read
//! `via_x_m[32]` and panicked ("index out of bounds: the len is 32 but the
//! index is 32"), at every restart again while the plan was republished.
//! After: the port refuses such a plan (`Validate`, tested in shared), and
//! the core, fed it directly, never reads past the array.

use sequencer::core::{Geometry, Inputs, Sequencer};
use shared::config::MissionParams;
use shared::geometry::Pose2;
use shared::msg::{
    ActionCommand, ActionStatus, NOT_A_NODE, Plan, PlanStatus, PlanStep, StepKind, VehicleState,
    direction,
};
use shared::validate::Validate;

const S: u64 = 1_000_000_000;

fn plan_with_40_via_points() -> Plan {
    let mut step = PlanStep {
        kind: StepKind::Travel as u8,
        direction: direction::FORWARD,
        via_count: 40,
        goal_x_m: 12.0,
        fork_m: 0.05,
        ..Default::default()
    };
    for (i, x) in [0.0, 5.0, 10.0, 12.0].into_iter().enumerate() {
        step.via_node[i] = if i == 0 { NOT_A_NODE } else { i as u16 };
        step.via_x_m[i] = x;
    }
    let mut p = Plan {
        revision: 1,
        task_id: 1,
        status: PlanStatus::Active as u8,
        step_count: 1,
        ..Default::default()
    };
    p.steps[0] = step;
    p
}

#[test]
fn a_via_count_over_capacity_is_refused_and_never_read_past_the_array() {
    let p = plan_with_40_via_points();
    let e = p.check().unwrap_err();
    assert_eq!(
        e.to_string(),
        "steps[0].via_count: 40 is over the capacity 32"
    );

    let mut s = Sequencer::new(MissionParams::default(), Geometry { front_m: 0.35 });
    let vehicle = VehicleState {
        ready: true,
        ..Default::default()
    };
    let mut cmd = ActionCommand::default();
    for k in 0..200u64 {
        // Every via point reached at once, now and then the final one.
        let status = ActionStatus {
            command_seq: cmd.seq,
            mode: cmd.mode,
            reached: true,
            vp: true,
            fvp: k % 7 == 0,
            ..Default::default()
        };
        let out = s.tick(&Inputs {
            now_ns: S + k * S / 10,
            plan: Some(&p),
            action: Some(&status),
            vehicle: Some(&vehicle),
            pose: Some(Pose2::new(0.0, 0.0, 0.0)),
            ..Default::default()
        });
        if let Some(c) = out.command {
            c.check().unwrap();
            cmd = c;
        }
    }
}
