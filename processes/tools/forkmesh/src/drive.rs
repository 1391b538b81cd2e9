//! Manual jog: publish constant motor commands at the control rate for a given
//! time (a forklift's manual mode), showing a live line with the pose and speed
//! the mesh reports. The first cycles ask the bridge for a fault reset, like an
//! operator pressing the reset button before driving. The fork moves only
//! when `--fork` says so: without it the jog holds the fork at the height the
//! PLC measured before the first command (a default of 0 would lower a
//! carried load), and with no measurement it does not drive at all.

use anyhow::{Result, bail};
use shared::clock::now_ns;
use shared::ipc::{Mesh, Sub};
use shared::msg::{CommandMode, MotorCommand, VehicleState};
use shared::topics;
use std::io::Write;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct DriveArgs {
    /// Rear wheel speed, m/s (negative: backwards).
    #[arg(long, allow_hyphen_values = true)]
    pub v: f64,
    /// Steering angle of the rear wheel, rad (positive turns clockwise).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub steer: f64,
    /// Fork height, m (default: held where it is, as resource/vehicle measures it).
    #[arg(long)]
    pub fork: Option<f64>,
    /// How long to drive, s.
    #[arg(long = "for")]
    pub duration_s: f64,
    /// Do not pulse the PLC's fault reset before driving.
    #[arg(long)]
    pub no_reset: bool,
}

pub fn drive(args: DriveArgs) -> Result<()> {
    shared::logging::init("drive");
    let (cfg, domain) = crate::load()?;
    anyhow::ensure!(
        args.duration_s.is_finite() && args.duration_s >= 0.0,
        "--for must be a duration in seconds"
    );
    anyhow::ensure!(
        args.v.is_finite() && args.steer.is_finite() && args.fork.is_none_or(f64::is_finite),
        "--v, --steer and --fork must be numbers"
    );
    let mesh = Mesh::open("drive", &domain)?;
    let vehicle = mesh.subscriber(topics::VEHICLE)?;
    let (fork, mut state) = match args.fork {
        Some(f) => (f, None),
        None => {
            let s = measured(&mesh, &vehicle)?;
            tracing::info!("the fork is held at {:.3} m (measured)", s.fork_m);
            (s.fork_m, Some(s))
        }
    };
    let commands = mesh.publisher(topics::MOTOR_COMMAND)?;
    let poses = mesh.subscriber(topics::POSE)?;
    let period = Duration::from_secs_f64(1.0 / cfg.control.rate_hz);
    let start = Instant::now();
    let mut pose = None;
    let mut seq = 0;
    let mut next = start;
    let mut stdout = std::io::stdout();
    let tty = unsafe { libc::isatty(1) } == 1;
    let mut last_line = Instant::now() - Duration::from_secs(1);
    loop {
        let elapsed = start.elapsed().as_secs_f64();
        let driving = elapsed < args.duration_s;
        seq += 1;
        let (v, steer) = if driving {
            (args.v, args.steer)
        } else {
            (0.0, 0.0)
        };
        commands.publish(MotorCommand {
            stamp_ns: now_ns(),
            source_stamp_ns: now_ns(),
            seq,
            v_mps: v,
            steer_rad: steer,
            fork_m: fork,
            mode: CommandMode::Manual as u8,
            fault_reset: !args.no_reset && seq <= 3,
            ..Default::default()
        })?;
        pose = poses.latest()?.or(pose);
        state = vehicle.latest()?.or(state);
        let line_due = last_line.elapsed() >= Duration::from_millis(if tty { 100 } else { 1000 });
        if line_due || !driving {
            last_line = Instant::now();
            let p = pose.map_or("pose -".to_string(), |p: shared::msg::Pose| {
                format!(
                    "x {:7.3} m  y {:7.3} m  theta {:+6.3} rad  q {:3}",
                    p.x_m, p.y_m, p.theta_rad, p.quality
                )
            });
            let s = state.map_or("vehicle -".to_string(), |s: shared::msg::VehicleState| {
                format!(
                    "v {:+5.2} m/s  steer {:+5.2} rad  {}",
                    s.speed_mps,
                    s.steer_rad,
                    if s.ready {
                        "ready"
                    } else if s.watchdog_tripped {
                        "tripped"
                    } else {
                        "not ready"
                    }
                )
            });
            let text = format!("t {elapsed:5.1} s  {p}  {s}");
            if tty {
                let _ = write!(stdout, "\r{text}\x1b[K");
            } else {
                let _ = writeln!(stdout, "{text}");
            }
            let _ = stdout.flush();
        }
        // Keep commanding zero for a short while after the jog, then stop.
        if elapsed > args.duration_s + 0.5 || !mesh.running() {
            break;
        }
        next += period;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            mesh.sleep(d);
        }
    }
    if tty {
        println!();
    }
    Ok(())
}

/// How long to wait for the PLC bridge's state (it publishes every 20 ms).
const MEASURE_WAIT: Duration = Duration::from_secs(1);

/// The vehicle's state with a measured fork height, before any command.
fn measured(mesh: &Mesh, vehicle: &Sub<VehicleState>) -> Result<VehicleState> {
    let start = Instant::now();
    while start.elapsed() < MEASURE_WAIT && mesh.running() {
        if let Some(s) = vehicle.wait(Duration::from_millis(50))?
            && s.fork_m.is_finite()
        {
            return Ok(s);
        }
    }
    bail!(
        "no resource/vehicle within {} s (is the PLC bridge up?): without --fork \
         the fork is held at its measured height, and none was measured; not driving",
        MEASURE_WAIT.as_secs_f64()
    )
}
