//! What a sequencer takes from its predecessor's checkpoint (the core's
//! own [`Progress`]): a state that names one (a byte that names none is
//! refused by the decoding), recovery steps that are valid plan steps with
//! places for goals, a last command that is a valid one, indices within a
//! plan's arrays, and counters with room to count on (a restarted
//! sequencer's first command seq is the saved one plus a gap, and every
//! transition, replan and completed task adds one). A checkpoint that
//! breaks a rule is refused with a log line and the process starts fresh.

use crate::core::Progress;
use shared::checkpoint::{Consistent, room_to_count};
use shared::geometry::Pose2;
use shared::map::MAX_COORD_M;
use shared::msg::{MAX_STEPS, MAX_VIA_POINTS};
use shared::validate::Validate;

/// More recovery steps than a missed engagement ever queues.
const MAX_EXTRA: usize = 16;

/// A pose within a map's bounds, and a fork height within the PLC's.
fn place(p: Pose2) -> bool {
    let c = |v: f64| v.is_finite() && v.abs() <= MAX_COORD_M;
    c(p.x) && c(p.y) && c(p.theta)
}

fn height(h: f64) -> bool {
    (0.0..=65.0).contains(&h)
}

impl Consistent for Progress {
    fn check(&self) -> Result<(), String> {
        // One past the last is where a finished task stands.
        if self.step_index > MAX_STEPS {
            return Err(format!(
                "step {} of a plan of at most {MAX_STEPS}",
                self.step_index
            ));
        }
        if self.via_index > MAX_VIA_POINTS {
            return Err(format!(
                "via point {} of at most {MAX_VIA_POINTS}",
                self.via_index
            ));
        }
        if self.extra.len() > MAX_EXTRA {
            return Err(format!("{} recovery steps", self.extra.len()));
        }
        for (i, step) in self.extra.iter().enumerate() {
            step.check()
                .map_err(|e| format!("recovery step {i}: {e}"))?;
            let goal = Pose2::new(step.goal_x_m, step.goal_y_m, step.goal_theta_rad);
            if !(place(goal) && (step.fork_m.is_nan() || height(step.fork_m))) {
                return Err(format!("recovery step {i}: a goal that is not a place"));
            }
        }
        self.command
            .check()
            .map_err(|e| format!("the last command: {e}"))?;
        if let Some((goal, fork)) = self.engage_goal
            && !(place(goal) && height(fork))
        {
            return Err("an engage goal that is not a place".into());
        }
        room_to_count(
            &[
                ("command_seq", self.command.seq),
                ("transitions", self.transitions),
            ],
            u64::MAX / 2,
        )?;
        room_to_count(
            &[
                ("replan_requests", self.replan_requests),
                ("tasks_completed", self.tasks_completed),
                ("engage_attempts", self.engage_attempts),
                ("missed_engagements", self.missed_engagements),
                ("task_id", self.task_id),
                ("revision", self.revision),
            ],
            u32::MAX / 2,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::{Geometry, Sequencer};
    use shared::config::MissionParams;
    use shared::msg::{ActionCommand, PlanStep, SeqState};

    fn saved() -> Progress {
        Sequencer::new(MissionParams::default(), Geometry { front_m: 0.35 })
            .progress()
            .clone()
    }

    /// Hole 9 (issue 11), a checkpoint with the command seq near u64::MAX.
    /// Before: `resume_from` added the restart gap (1000) to it and
    /// overflowed (a panic in debug builds; in release a wrapped seq that
    /// the action process took for an old command). After: the checkpoint is
    /// refused (the sequencer starts fresh), and `resume_from` saturates.
    #[test]
    fn a_command_seq_near_the_end_of_u64_is_refused() {
        saved().check().unwrap();
        let r = Progress {
            command: ActionCommand {
                seq: u64::MAX - 10,
                ..Default::default()
            },
            ..saved()
        };
        assert!(r.check().unwrap_err().contains("command_seq"));
        let mut s = Sequencer::new(MissionParams::default(), Geometry { front_m: 0.35 });
        s.resume_from(&r); // no overflow, even when called without the check
    }

    #[test]
    fn unknown_bytes_indices_and_non_finite_goals_are_refused() {
        let step = |kind: u8, x: f64| PlanStep {
            kind,
            goal_x_m: x,
            ..Default::default()
        };
        let bad = [
            Progress {
                step_index: MAX_STEPS + 1,
                ..saved()
            },
            Progress {
                via_index: usize::MAX,
                ..saved()
            },
            Progress {
                extra: [step(42, 0.0)].into(),
                ..saved()
            },
            Progress {
                extra: [step(4, f64::INFINITY)].into(),
                ..saved()
            },
            Progress {
                extra: [PlanStep {
                    via_count: 200,
                    ..step(1, 0.0)
                }]
                .into(),
                ..saved()
            },
            Progress {
                command: ActionCommand {
                    mode: 77,
                    ..Default::default()
                },
                ..saved()
            },
            Progress {
                engage_goal: Some((Pose2::new(1.0, 2.0, 0.0), f64::NAN)),
                ..saved()
            },
            Progress {
                tasks_completed: u32::MAX,
                ..saved()
            },
        ];
        for r in bad {
            assert!(r.check().is_err(), "{r:?}");
        }
    }

    /// The state travels as its byte: a checkpoint whose state byte names no
    /// state is refused when it is decoded, as a payload's would be.
    #[test]
    fn a_state_byte_that_names_no_state_is_refused() {
        let mut bytes = shared::checkpoint::encode(&saved()).unwrap();
        let decoded = shared::checkpoint::decode::<Progress>(&bytes).unwrap();
        assert_eq!(decoded.state, SeqState::Idle);
        // The state is the first field, and postcard writes a u8 as itself.
        assert_eq!(bytes[0], SeqState::Idle as u8);
        bytes[0] = 99;
        let e = shared::checkpoint::decode::<Progress>(&bytes).unwrap_err();
        assert!(e.starts_with("not readable"), "{e}");
    }
}
