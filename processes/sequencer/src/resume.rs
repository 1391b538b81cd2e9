//! What a sequencer takes from its predecessor's checkpoint ([`Resume`]):
//! a state that names one, recovery steps of known kinds with finite goals,
//! indices within a plan's arrays, and counters with room to count on (a
//! restarted sequencer's first command seq is the saved one plus a gap, and
//! every transition, replan and completed task adds one). A checkpoint that
//! breaks a rule is refused with a log line and the process starts fresh.

use crate::core::Resume;
use shared::checkpoint::{Consistent, room_to_count};
use shared::geometry::Pose2;
use shared::map::MAX_COORD_M;
use shared::msg::{MAX_STEPS, MAX_VIA_POINTS, SeqState, StepKind, direction};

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

impl Consistent for Resume {
    fn check(&self) -> Result<(), String> {
        SeqState::try_from(self.state)
            .map_err(|u| format!("state byte {} names no state", u.byte))?;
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
        for (i, &(kind, dir, goal, fork, _)) in self.extra.iter().enumerate() {
            StepKind::try_from(kind)
                .map_err(|u| format!("recovery step {i}: kind byte {} names no kind", u.byte))?;
            if ![direction::AUTO, direction::FORWARD, direction::BACKWARD].contains(&dir) {
                return Err(format!("recovery step {i}: direction byte {dir}"));
            }
            if !(place(goal) && (fork.is_nan() || height(fork))) {
                return Err(format!("recovery step {i}: a goal that is not a place"));
            }
        }
        if let Some((goal, fork)) = self.engage_goal
            && !(place(goal) && height(fork))
        {
            return Err("an engage goal that is not a place".into());
        }
        room_to_count(
            &[
                ("command_seq", self.command_seq),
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

    fn saved() -> Resume {
        Sequencer::new(MissionParams::default(), Geometry { front_m: 0.35 }).resume_point()
    }

    /// Hole 9 (issue 11), a checkpoint with `command_seq` near u64::MAX.
    /// Before: `resume_from` added the restart gap (1000) to it and
    /// overflowed (a panic in debug builds; in release a wrapped seq that
    /// the action process took for an old command). After: the checkpoint is
    /// refused (the sequencer starts fresh), and `resume_from` saturates.
    #[test]
    fn a_command_seq_near_the_end_of_u64_is_refused() {
        saved().check().unwrap();
        let r = Resume {
            command_seq: u64::MAX - 10,
            ..saved()
        };
        assert!(r.check().unwrap_err().contains("command_seq"));
        let mut s = Sequencer::new(MissionParams::default(), Geometry { front_m: 0.35 });
        s.resume_from(&r); // no overflow, even when called without the check
    }

    #[test]
    fn unknown_bytes_indices_and_non_finite_goals_are_refused() {
        let bad = [
            Resume {
                state: 99,
                ..saved()
            },
            Resume {
                step_index: MAX_STEPS + 1,
                ..saved()
            },
            Resume {
                via_index: usize::MAX,
                ..saved()
            },
            Resume {
                extra: vec![(42, 0, Pose2::new(0.0, 0.0, 0.0), f64::NAN, false)],
                ..saved()
            },
            Resume {
                extra: vec![(4, 0, Pose2::new(f64::INFINITY, 0.0, 0.0), f64::NAN, false)],
                ..saved()
            },
            Resume {
                engage_goal: Some((Pose2::new(1.0, 2.0, 0.0), f64::NAN)),
                ..saved()
            },
            Resume {
                tasks_completed: u32::MAX,
                ..saved()
            },
        ];
        for r in bad {
            assert!(r.check().is_err(), "{r:?}");
        }
    }
}
