use super::*;

/// Offsets at which a byte 2 in an all-zero payload is refused as a bool.
fn bool_offsets<T: Validate>() -> Vec<usize> {
    (0..size_of::<T>())
        .filter(|&i| {
            let mut b = vec![0u8; size_of::<T>()];
            b[i] = 2;
            matches!(
                from_bytes::<T>(&b),
                Err(Invalid {
                    problem: Problem::NotABool(2),
                    ..
                })
            )
        })
        .collect()
}

/// `pub x: bool,` fields of `pub struct name` in the contracts' msg.rs.
fn bools_in_source(name: &str) -> usize {
    let src = include_str!("../../contracts/src/msg.rs");
    let start = src
        .find(&format!("pub struct {name} {{"))
        .unwrap_or_else(|| panic!("struct {name} not in msg.rs"));
    let body = &src[start..start + src[start..].find("\n}").unwrap()];
    body.lines()
        .filter(|l| {
            let l = l.trim();
            l.starts_with("pub ") && l.ends_with(": bool,")
        })
        .count()
}

/// Every bool of every payload is checked raw, nested arrays included: a
/// bool field added to msg.rs and not to `check_bytes` fails here.
#[test]
fn every_bool_byte_of_every_payload_is_checked() {
    fn case<T: Validate>(name: &str, nested: usize) {
        let found = bool_offsets::<T>().len();
        assert_eq!(
            found,
            bools_in_source(name) + nested,
            "{name}: bool bytes checked vs bool fields declared"
        );
    }
    case::<Pose>("Pose", 0);
    case::<Scan>("Scan", 0);
    case::<VehicleState>("VehicleState", 0);
    case::<MotorCommand>("MotorCommand", 0);
    case::<PalletTruth>("PalletTruth", 0);
    case::<SimTruth>("SimTruth", MAX_PALLETS * bools_in_source("PalletTruth"));
    // A frame (300 KB, no bools) is not scanned byte by byte.
    assert_eq!(bools_in_source("Frame"), 0);
    case::<Pallet>("Pallet", 0);
    case::<ProcessStatus>("ProcessStatus", 0);
    case::<SupervisorStatus>(
        "SupervisorStatus",
        MAX_PROCESSES * bools_in_source("ProcessStatus"),
    );
    case::<ActionCommand>("ActionCommand", 0);
    case::<ActionStatus>("ActionStatus", 0);
    case::<TaskRequest>("TaskRequest", 0);
    case::<PlanStep>("PlanStep", 0);
    case::<Plan>("Plan", MAX_STEPS * bools_in_source("PlanStep"));
    case::<SequencerState>("SequencerState", 0);
    case::<OperatorCommand>("OperatorCommand", 0);
}

#[test]
fn a_bool_byte_other_than_0_or_1_is_refused_with_its_field() {
    let mut b = vec![0u8; size_of::<Pose>()];
    b[offset_of!(Pose, valid)] = 0xff;
    let e = from_bytes::<Pose>(&b).unwrap_err();
    assert_eq!(e.to_string(), "valid: byte 255 is not a bool (0 or 1)");
    let mut b = vec![0u8; size_of::<Plan>()];
    b[offset_of!(Plan, steps) + 3 * size_of::<PlanStep>() + offset_of!(PlanStep, loaded_after)] = 7;
    let e = from_bytes::<Plan>(&b).unwrap_err();
    assert_eq!(
        e.to_string(),
        "steps[3].loaded_after: byte 7 is not a bool (0 or 1)"
    );
    // A row past `count` is still read by the copy: it is checked too.
    let mut b = vec![0u8; size_of::<SupervisorStatus>()];
    b[offset_of!(SupervisorStatus, processes)
        + 15 * size_of::<ProcessStatus>()
        + offset_of!(ProcessStatus, ready)] = 2;
    assert_eq!(
        from_bytes::<SupervisorStatus>(&b).unwrap_err().within,
        Some(("processes", 15))
    );
}

#[test]
fn every_enum_byte_round_trips_and_unknown_bytes_are_errors() {
    fn case<E: TryFrom<u8> + Copy + Into<u8>>(n: usize) {
        let known: Vec<u8> = (0..=255u8).filter(|&v| E::try_from(v).is_ok()).collect();
        assert_eq!(known.len(), n);
        for v in known {
            assert_eq!(E::try_from(v).ok().map(Into::into), Some(v));
        }
    }
    case::<CommandMode>(3);
    case::<ProcState>(6);
    case::<ActionMode>(6);
    case::<StepKind>(7);
    case::<PlanStatus>(5);
    case::<SeqState>(16);
}

/// What the processes publish by default is valid.
#[test]
fn defaults_pass() {
    Pose::default().check().unwrap();
    Scan::zeroed().check().unwrap();
    VehicleState::default().check().unwrap();
    MotorCommand::default().check().unwrap();
    SimTruth::default().check().unwrap();
    Pallet::default().check().unwrap();
    SupervisorStatus::default().check().unwrap();
    ActionCommand::default().check().unwrap();
    ActionStatus::default().check().unwrap();
    TaskRequest::default().check().unwrap();
    PlanStep::default().check().unwrap();
    Plan::default().check().unwrap();
    SequencerState::default().check().unwrap();
    OperatorCommand::default().check().unwrap();
}

/// Hole 9 (issue 11), `PlanStep.via_count` above its array's length read
/// from shared memory. Before: a plan with via_count 40 reached the
/// sequencer, which indexed `via_x_m[39]` of a 32-element array and
/// panicked. After: the plan is refused where it is read, naming the step
/// and the field.
#[test]
fn a_via_count_over_capacity_is_refused() {
    let mut p = Plan {
        step_count: 1,
        ..Default::default()
    };
    p.steps[0].kind = StepKind::Travel as u8;
    p.steps[0].via_count = 40;
    assert_eq!(
        p.check().unwrap_err().to_string(),
        "steps[0].via_count: 40 is over the capacity 32"
    );
    p.steps[0].via_count = 32;
    p.check().unwrap();
    p.step_count = 13;
    assert!(matches!(
        p.check().unwrap_err().problem,
        Problem::OverCapacity { count: 13, max: 12 }
    ));
    let mut c = ActionCommand {
        via_count: 33,
        ..Default::default()
    };
    assert_eq!(c.check().unwrap_err().field, "via_count");
    c.via_count = 2;
    c.via_x_m[1] = f64::INFINITY;
    assert_eq!(
        c.check().unwrap_err().to_string(),
        "via_x_m[1]: inf is not finite"
    );
    let s = Scan {
        count: 683,
        ..Scan::zeroed()
    };
    assert_eq!(s.check().unwrap_err().field, "count");
    let s = SupervisorStatus {
        count: 17,
        ..Default::default()
    };
    assert_eq!(s.check().unwrap_err().field, "count");
}

#[test]
fn unknown_enum_bytes_and_flags_are_refused() {
    let c = MotorCommand {
        mode: 3,
        ..Default::default()
    };
    assert_eq!(
        c.check().unwrap_err().to_string(),
        "mode: byte 3 names no value"
    );
    let c = MotorCommand {
        source_kind: 9,
        ..Default::default()
    };
    assert_eq!(c.check().unwrap_err().field, "source_kind");
    let a = ActionCommand {
        mode: 6,
        ..Default::default()
    };
    assert_eq!(a.check().unwrap_err().field, "mode");
    let a = ActionCommand {
        direction: 3,
        ..Default::default()
    };
    assert_eq!(a.check().unwrap_err().field, "direction");
    let s = SequencerState {
        state: 16,
        ..Default::default()
    };
    assert_eq!(s.check().unwrap_err().field, "state");
    let p = Plan {
        status: 5,
        ..Default::default()
    };
    assert_eq!(p.check().unwrap_err().field, "status");
    let s = Scan {
        flags: 1 << 5,
        ..Scan::zeroed()
    };
    assert_eq!(
        s.check().unwrap_err().to_string(),
        "flags: unknown bits 0x20"
    );
    let v = VehicleState {
        bumpers: 4,
        ..Default::default()
    };
    assert_eq!(v.check().unwrap_err().field, "bumpers");
    let mut r = SupervisorStatus {
        count: 1,
        ..Default::default()
    };
    r.processes[0].state = 6;
    assert_eq!(
        r.check().unwrap_err().to_string(),
        "processes[0].state: byte 6 names no value"
    );
}

#[test]
fn non_finite_values_are_refused_where_they_would_be_acted_on() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let m = MotorCommand {
            v_mps: bad,
            ..Default::default()
        };
        assert_eq!(m.check().unwrap_err().field, "v_mps");
        let p = Pose {
            x_m: bad,
            ..Default::default()
        };
        assert_eq!(p.check().unwrap_err().field, "x_m");
        let a = ActionCommand {
            goal_theta_rad: bad,
            ..Default::default()
        };
        assert_eq!(a.check().unwrap_err().field, "goal_theta_rad");
        let v = VehicleState {
            fork_m: bad,
            ..Default::default()
        };
        assert_eq!(v.check().unwrap_err().field, "fork_m");
    }
    // NaN is the fork's "hold" in an action command; an infinity is not.
    ActionCommand::default().check().unwrap();
    let a = ActionCommand {
        fork_m: f64::INFINITY,
        ..Default::default()
    };
    assert_eq!(a.check().unwrap_err().field, "fork_m");
    let a = ActionCommand {
        v_max_mps: -0.5,
        ..Default::default()
    };
    assert_eq!(a.check().unwrap_err().field, "v_max_mps");
    // An invalid pallet estimate's pose is not looked at; a valid one's is.
    let mut p = Pallet {
        x_m: f64::NAN,
        ..Default::default()
    };
    p.check().unwrap();
    p.valid = true;
    assert_eq!(p.check().unwrap_err().field, "x_m");
    // Distances: NaN (none) and +inf (unknown) are values, negative is not.
    let mut s = ActionStatus {
        distance_m: f64::INFINITY,
        ..Default::default()
    };
    s.check().unwrap();
    s.distance_m = -1.0;
    assert_eq!(s.check().unwrap_err().field, "distance_m");
}

#[test]
fn names_must_be_text_and_plans_consistent() {
    let mut t = TaskRequest::default();
    t.pallet[0] = 0xff;
    assert_eq!(t.check().unwrap_err().to_string(), "pallet: not UTF-8 text");
    let p = Plan {
        step_count: 2,
        resume_step: 2,
        ..Default::default()
    };
    assert_eq!(p.check().unwrap_err().field, "resume_step");
    let mut f = vec![0u8; size_of::<Frame>()];
    let w = offset_of!(Frame, width);
    f[w..w + 4].copy_from_slice(&(FRAME_WIDTH as u32).to_ne_bytes());
    let h = offset_of!(Frame, height);
    f[h..h + 4].copy_from_slice(&(FRAME_HEIGHT as u32).to_ne_bytes());
    // A frame is 300 KB: look at it on a thread with room for a few copies.
    std::thread::Builder::new()
        .stack_size(8 << 20)
        .spawn(move || from_bytes::<Frame>(&f).map(|_| ()))
        .unwrap()
        .join()
        .unwrap()
        .unwrap();
    let f = vec![0u8; size_of::<Frame>()];
    assert_eq!(
        from_bytes::<Frame>(&f[1..]).unwrap_err().problem,
        Problem::Size {
            got: size_of::<Frame>() - 1,
            want: size_of::<Frame>()
        }
    );
}
