//! `forkmesh`: one executable, many processes. `forkmesh run <process>` runs one
//! process of the mesh in the foreground; `forkmesh up` launches the mesh;
//! `forkmesh drive` jogs the vehicle by hand. One binary guarantees that every
//! process was built from the same message layouts.

mod args;
mod drive;
mod mission;
mod operator;
mod status;
mod up;
mod watch;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use shared::config::VehicleConfig;
use shared::ipc::Domain;

#[derive(Parser)]
#[command(
    name = "forkmesh",
    version,
    about = "Control stack of an autonomous forklift, as a zero-copy process mesh"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Run one process of the mesh in the foreground.
    Run { process: Process },
    /// Supervise the mesh (config/mesh.toml): with --sim, the simulated vehicle too.
    Up(up::UpArgs),
    /// Give the deliberative layer a task (move a pallet), or cancel the running one.
    Task(operator::TaskArgs),
    /// The operator's reset button: the PLC's fault reset, and the sequencer
    /// leaves Fault (after an e-stop or a bumper).
    Reset,
    /// Hold the mission where it is (the vehicle stops).
    Pause,
    /// Go on after a pause.
    Resume,
    /// Jog the vehicle by hand (manual mode): publish motor commands for a while.
    Drive(drive::DriveArgs),
    /// Watch the resource topics arrive in shared memory: rates, ages, values.
    Watch(watch::WatchArgs),
    /// Try an action module against the vehicle model, faster than real time,
    /// with no processes: a JSON summary and an SVG picture of the run.
    Simulate(action::offline::SimulateArgs),
    /// The supervisor's table of a running mesh, and the topic rates.
    Status(status::StatusArgs),
    /// Transport latency: iceoryx2 against Unix and TCP sockets, with and without load.
    Latency(latency::LatencyArgs),
    #[command(name = "latency-peer", hide = true)]
    LatencyPeer {
        role: String,
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// Remove what a killed mesh left behind: dead nodes' resources, stale files.
    Clean,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum Process {
    Sim,
    Nav200,
    Lrf,
    PlcBridge,
    Action,
    Camera,
    Sequencer,
    Deliberative,
}

impl Process {
    pub fn name(self) -> &'static str {
        match self {
            Process::Sim => "sim",
            Process::Nav200 => "nav200",
            Process::Lrf => "lrf",
            Process::PlcBridge => "plc-bridge",
            Process::Action => "action",
            Process::Camera => "camera",
            Process::Sequencer => "sequencer",
            Process::Deliberative => "deliberative",
        }
    }
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Some(Command::Run { process }) => run_process(process),
        Some(Command::Up(args)) => up::up(args),
        Some(Command::Status(args)) => status::status(args),
        Some(Command::Drive(args)) => drive::drive(args),
        Some(Command::Task(args)) => operator::task(args),
        Some(Command::Reset) => operator::press(operator::Button::Reset),
        Some(Command::Pause) => operator::press(operator::Button::Pause),
        Some(Command::Resume) => operator::press(operator::Button::Resume),
        Some(Command::Watch(args)) => watch::watch(args),
        Some(Command::Clean) => clean(),
        Some(Command::Simulate(args)) => {
            action::offline::simulate(&args).map(|summary| println!("{summary}"))
        }
        Some(Command::Latency(args)) => latency::run(&args).map(|_| ()),
        Some(Command::LatencyPeer { role, args }) => latency::peer_main(&role, &args),
        None => up::up(up::UpArgs::simulated()),
    };
    if let Err(e) = result {
        eprintln!("forkmesh: {e:#}");
        std::process::exit(1);
    }
}

pub fn load() -> Result<(VehicleConfig, Domain)> {
    let cfg = VehicleConfig::load_default().context("load the vehicle configuration")?;
    let domain = Domain::resolve(&cfg.id)?;
    Ok((cfg, domain))
}

fn clean() -> Result<()> {
    let (_, domain) = load()?;
    let n = shared::ipc::clean_domain(&domain);
    println!("domain {}: removed {n} stale files", domain.prefix);
    Ok(())
}

fn run_process(process: Process) -> Result<()> {
    shared::logging::init(process.name());
    supervisor::die_with_parent();
    let (cfg, domain) = load()?;
    tracing::info!("{} starting in domain {}", process.name(), domain.prefix);
    match process {
        Process::Sim => sim::run(&cfg, &domain),
        Process::Nav200 => nav200::run(&cfg, &domain),
        Process::Lrf => lrf::run(&cfg, &domain),
        Process::PlcBridge => plc_bridge::run(&cfg, &domain),
        Process::Action => action::process::run(&cfg, &domain),
        Process::Camera => camera::run(&cfg, &domain),
        Process::Sequencer => sequencer::run(&cfg, &domain),
        Process::Deliberative => deliberative::run(&cfg, &domain),
    }
}
