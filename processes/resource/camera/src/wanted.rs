//! Which tag the camera measures: the tag of the pallet the running task
//! names, as the plan's engage step carries it (deliberative/plan). A map may
//! hold pallets with different tags side by side; measuring vehicle.toml's
//! one id would engage the wrong pallet or none. Pure: the process feeds it
//! the newest plan.

use shared::map::TAG36H11_IDS;
use shared::msg::{Plan, PlanStatus, StepKind};

/// The tag of the engage step of an active plan; `None` for a plan that is
/// not running (idle, done, cancelled, failed) or has no engage step, so that
/// the camera keeps the id it has.
pub fn engage_tag(plan: &Plan) -> Option<u32> {
    if PlanStatus::try_from(plan.status) != Ok(PlanStatus::Active) {
        return None;
    }
    plan.steps()
        .iter()
        .find(|s| StepKind::try_from(s.kind) == Ok(StepKind::Engage))
        .map(|s| s.tag_id)
        .filter(|&id| id < TAG36H11_IDS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::msg::PlanStep;

    fn plan(status: PlanStatus, tag: u32) -> Plan {
        let mut p = Plan {
            status: status as u8,
            step_count: 3,
            ..Default::default()
        };
        p.steps[0].kind = StepKind::Travel as u8;
        p.steps[1] = PlanStep {
            kind: StepKind::Engage as u8,
            tag_id: tag,
            ..Default::default()
        };
        p.steps[2].kind = StepKind::Lift as u8;
        p
    }

    #[test]
    fn the_active_plan_names_the_tag_of_its_engage_step() {
        assert_eq!(engage_tag(&plan(PlanStatus::Active, 7)), Some(7));
        assert_eq!(engage_tag(&plan(PlanStatus::Active, 0)), Some(0));
        for s in [
            PlanStatus::Idle,
            PlanStatus::Done,
            PlanStatus::Cancelled,
            PlanStatus::Failed,
        ] {
            assert_eq!(engage_tag(&plan(s, 7)), None, "{s:?}");
        }
        // No engage step among the counted ones, or an id outside tag36h11.
        let mut p = plan(PlanStatus::Active, 7);
        p.step_count = 1;
        assert_eq!(engage_tag(&p), None);
        assert_eq!(engage_tag(&plan(PlanStatus::Active, TAG36H11_IDS)), None);
    }
}
