//! `forkmesh`: one executable, many processes. `forkmesh run <process>` runs one
//! process of the mesh in the foreground; `forkmesh up` launches the mesh;
//! `forkmesh drive` jogs the vehicle by hand. One binary guarantees that every
//! process was built from the same message layouts.

mod args;
mod chaos;
mod drive;
mod fleet;
mod fleet_sim;
mod iox2;
mod mission;
mod operator;
mod status;
mod up;
mod watch;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use shared::config::VehicleConfig;
use shared::ipc::Domain;
use shared::lock::{self, LockError};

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
    /// Write an iceoryx2 config with this vehicle's domain for the upstream
    /// `iox2` tool, and print the commands that use it.
    #[command(name = "iox2-config")]
    Iox2Config(iox2::Iox2Args),
    /// The fleet (VDA 5050): `fleet messages --out DIR` writes the messages
    /// of a scripted run of the manager and vehicle cores.
    Fleet {
        #[command(subcommand)]
        what: fleet::FleetCommand,
    },
    /// Benchmarks of the whole mesh.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// Record every topic of the domain into an MCAP file (raw payloads and
    /// Foxglove channels) until Ctrl-C.
    Record(recorder::record::RecordArgs),
    /// Publish a recording's raw topics into the domain with their recorded
    /// timing (stamps moved to now).
    Replay(recorder::replay::ReplayArgs),
    /// Run missions on the simulated vehicle while seeded random faults hit
    /// it (SIGKILL, SIGSTOP, a frozen supervisor, a silent or garbled line):
    /// per fault the recovery, per run the mission and the metres driven on
    /// a stale command.
    Chaos(chaos::ChaosArgs),
    /// Serve the recorder's Foxglove channels live: a Foxglove WebSocket
    /// server (default ws://127.0.0.1:8765) until Ctrl-C.
    View(recorder::view::ViewArgs),
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Run a mission N times (`up --sim --mission`, each in its own domain)
    /// and report min / median / max of its figures: a table and JSON.
    Mission(mission::bench::BenchArgs),
    /// The fleet manager's planning time per order with 3, 20 and 100
    /// simulated vehicles on a grid warehouse (pure logic, no processes).
    Fleet(fleet::BenchArgs),
    /// Order sent -> accepted and state published -> seen over Zenoh on
    /// loopback (two sessions, the manager's and a vehicle's link core).
    FleetLink(fleet_link::bench::BenchArgs),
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
    FleetLink,
}

impl Process {
    pub fn name(self) -> &'static str {
        match self {
            Process::Sim => lock::SIM,
            Process::Nav200 => "nav200",
            Process::Lrf => "lrf",
            Process::PlcBridge => "plc-bridge",
            Process::Action => "action",
            Process::Camera => "camera",
            Process::Sequencer => "sequencer",
            Process::Deliberative => "deliberative",
            Process::FleetLink => "fleet-link",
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
        Some(Command::Iox2Config(args)) => iox2::run(&args),
        Some(Command::Bench {
            what: BenchWhat::Mission(args),
        }) => mission::bench::run(args),
        Some(Command::Bench {
            what: BenchWhat::Fleet(args),
        }) => fleet::bench(args),
        Some(Command::Bench {
            what: BenchWhat::FleetLink(args),
        }) => fleet_link::bench::bench(&args),
        Some(Command::Fleet { what }) => fleet::run(what),
        Some(Command::Record(args)) => record(&args),
        Some(Command::Replay(args)) => replay(&args),
        Some(Command::Chaos(args)) => chaos::run(args),
        Some(Command::View(args)) => view(&args),
        Some(Command::Simulate(args)) => {
            action::offline::simulate(&args).map(|summary| println!("{summary}"))
        }
        Some(Command::Latency(args)) => latency::run(&args).map(|_| ()),
        Some(Command::LatencyPeer { role, args }) => latency::peer_main(&role, &args),
        None => up::up(up::UpArgs::simulated()),
    };
    if let Err(e) = result {
        shared::logging::fatal(&format!("{e:#}"));
        std::process::exit(1);
    }
}

pub fn load() -> Result<(VehicleConfig, Domain)> {
    let cfg = VehicleConfig::load_default().context("load the vehicle configuration")?;
    let domain = Domain::resolve(&cfg.id)?;
    Ok((cfg, domain))
}

/// What a killed mesh left is stale only when nothing of the domain runs:
/// refused while a supervisor, a process of the mesh or any other node
/// (watch, drive, a test's observer) is alive. The locks taken meanwhile
/// keep a mesh or a process from starting during the clean.
fn clean() -> Result<()> {
    shared::logging::init("clean");
    let (_, domain) = load()?;
    let _up = lock::acquire(&domain, lock::UP).map_err(|e| match e {
        LockError::Held { pid, .. } => anyhow::anyhow!(
            "a mesh runs in domain {}: its supervisor is pid {pid}; not cleaning \
             under it (clean is for what a killed mesh left; stop it: kill -INT {pid})",
            domain.prefix
        ),
        e => e.into(),
    })?;
    let mut _held = Vec::new();
    for p in Process::value_variants() {
        match lock::acquire(&domain, p.name()) {
            Ok(h) => _held.push(h),
            Err(LockError::Held { pid, .. }) => bail!(
                "{} runs in domain {} as pid {pid}: not cleaning under it",
                p.name(),
                domain.prefix
            ),
            Err(e) => return Err(e.into()),
        }
    }
    let alive = shared::ipc::alive_nodes(&domain)?;
    if !alive.is_empty() {
        let list: Vec<String> = alive
            .iter()
            .map(|(name, pid)| format!("{name} (pid {pid})"))
            .collect();
        bail!(
            "nodes alive in domain {}: {}; not cleaning under them",
            domain.prefix,
            list.join(", ")
        );
    }
    let n = shared::ipc::clean_domain(&domain);
    println!("domain {}: removed {n} stale files", domain.prefix);
    Ok(())
}

fn record(args: &recorder::record::RecordArgs) -> Result<()> {
    shared::logging::init_process("recorder");
    supervisor::die_with_parent();
    let (_, domain) = load()?;
    recorder::record::record(&domain, args).map(|_| ())
}

fn view(args: &recorder::view::ViewArgs) -> Result<()> {
    shared::logging::init("view");
    supervisor::die_with_parent();
    let (_, domain) = load()?;
    recorder::view::view(&domain, args).map(|_| ())
}

fn replay(args: &recorder::replay::ReplayArgs) -> Result<()> {
    shared::logging::init("replay");
    let (_, domain) = load()?;
    recorder::replay::replay(&domain, args).map(|_| ())
}

fn run_process(process: Process) -> Result<()> {
    shared::logging::init_process(process.name());
    supervisor::die_with_parent();
    shared::rt::apply_from_env(process.name());
    let (cfg, domain) = load()?;
    // One of a kind per domain: a second simulator would replace the
    // first's device links, a second bridge would share the PLC's line, a
    // second action process would command the same motors.
    let _one = lock::acquire(&domain, process.name()).map_err(|e| match e {
        LockError::Held { pid, .. } => anyhow::anyhow!(
            "{} already runs in domain {} as pid {pid}; not starting a second one",
            process.name(),
            domain.prefix
        ),
        e => e.into(),
    })?;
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
        Process::FleetLink => fleet_link::run(&cfg, &domain),
    }
}
