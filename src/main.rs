//! The `urcan` command line: parses arguments with clap, then calls one library function per
//! subcommand (see `urcan::commands`).

use clap::{Parser, Subcommand};
use std::io::Write;
use std::process::ExitCode;
use urcan::commands::{self, CommandError};
use urcan::config::Config;

#[derive(Parser)]
#[command(
    name = "urcan",
    version,
    about = "CANopen master and drive emulator for a six-joint elastic-joint arm (UR geometry)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Six comma-separated numbers (`--q=-0.1,0.2,...`).
fn six(s: &str) -> Result<[f64; 6], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("'{x}': {e}")))
        .collect::<Result<_, _>>()?;
    v.try_into()
        .map_err(|v: Vec<f64>| format!("expected 6 comma-separated numbers, got {}", v.len()))
}

/// A controller name (`--controller`).
fn controller(s: &str) -> Result<urcan::control::ControllerKind, String> {
    urcan::control::ControllerKind::from_name(s).ok_or_else(|| {
        format!(
            "unknown controller '{s}': expected pd, pd-motor, sp, sp-central, pd-drive or sp-drive"
        )
    })
}

/// A positive, finite number of seconds, at most `max` (`--duration`).
fn seconds_up_to(s: &str, max: f64, what: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(d) if d.is_finite() && d > 0.0 && d <= max => Ok(d),
        Ok(d) if d.is_finite() && d > max => Err(format!(
            "{s}: at most {max} s ({what}); a longer run would not end in any useful time"
        )),
        Ok(_) => Err(format!("{s}: must be a positive, finite number of seconds")),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}

/// Three comma-separated numbers (`--linear=0.05,0,0`).
fn three(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|e| format!("'{x}': {e}")))
        .collect::<Result<_, _>>()?;
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(format!("{x} is not a finite number"));
    }
    v.try_into()
        .map_err(|v: Vec<f64>| format!("expected 3 comma-separated numbers, got {}", v.len()))
}

/// A duration in seconds with an optional `s` or `ms` suffix (`--for 1s`, `--for 500ms`).
fn span(s: &str) -> Result<f64, String> {
    let (num, scale) = if let Some(n) = s.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = s.strip_suffix('s') {
        (n, 1.0)
    } else {
        (s, 1.0)
    };
    match num.trim().parse::<f64>() {
        Ok(d) if d.is_finite() && d > 0.0 && d * scale <= 3600.0 => Ok(d * scale),
        Ok(d) => Err(format!("{d}: must be a duration in (0, 3600] s")),
        Err(e) => Err(format!("'{s}': {e} (e.g. 1s, 500ms, 2.5)")),
    }
}

/// Where the control socket is (`--socket`), shared by the client commands.
#[derive(clap::Args, Clone)]
struct SocketArg {
    /// The bridge's control socket (default: $XDG_RUNTIME_DIR/urcan.sock, else the one
    /// /tmp/urcan-*.sock).
    #[arg(long)]
    socket: Option<std::path::PathBuf>,
}

/// `urcan sim --duration`: simulated seconds, at most an hour.
fn sim_seconds(s: &str) -> Result<f64, String> {
    seconds_up_to(s, 3600.0, "one hour of simulated time")
}

/// `urcan run --duration`: wall-clock seconds, at most 31 days.
fn run_seconds(s: &str) -> Result<f64, String> {
    seconds_up_to(s, 31.0 * 86400.0, "31 days")
}

/// A CANopen node id 1..=127 (`--node`).
fn node_id(s: &str) -> Result<u8, String> {
    match s.trim().parse::<i64>() {
        Ok(n) if (1..=127).contains(&n) => Ok(n as u8),
        Ok(n) => Err(format!("{n}: CANopen node ids are 1..=127")),
        Err(e) => Err(format!("'{s}': {e} (expected a node id 1..=127)")),
    }
}

/// The tuner's evaluation budget (`--budget`): 1..=2000 (each evaluation is a few seconds of
/// simulated arm; 2000 is hours already).
fn budget(s: &str) -> Result<usize, String> {
    match s.trim().parse::<i64>() {
        Ok(n) if (1..=2000).contains(&n) => Ok(n as usize),
        Ok(n) => Err(format!("{n}: the budget is 1..=2000 evaluations")),
        Err(e) => Err(format!(
            "'{s}': {e} (expected a number of evaluations 1..=2000)"
        )),
    }
}

/// A positive, finite number (`move --speed`), checked before anything connects.
fn positive(s: &str) -> Result<f64, String> {
    match finite(s)? {
        v if v > 0.0 => Ok(v),
        v => Err(format!("{v}: must be > 0")),
    }
}

/// A finite number (`jog --speed`), checked before anything connects.
fn finite(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is not a finite number")),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}

/// `urcan scan --nodes`: the parsed node ids.
#[derive(Debug, Clone)]
struct NodeList(Vec<u8>);

fn node_list(s: &str) -> Result<NodeList, String> {
    commands::scan::parse_nodes(s).map(NodeList)
}

/// A positive SDO timeout, at most one minute (`--timeout-ms`).
fn timeout_ms(s: &str) -> Result<u32, String> {
    match s.trim().parse::<i64>() {
        Ok(n) if (1..=60_000).contains(&n) => Ok(n as u32),
        Ok(n) => Err(format!("{n}: the timeout must be 1..=60000 ms")),
        Err(e) => Err(format!("'{s}': {e} (expected milliseconds 1..=60000)")),
    }
}

#[derive(Subcommand)]
enum Command {
    /// The running bridge's state: phase, TCP pose, joints, faults (over the control socket).
    Status {
        #[command(flatten)]
        socket: SocketArg,
        /// Print the whole status as JSON.
        #[arg(long)]
        json: bool,
        /// Read it over Zenoh from the bridge named ARM (its `--arm`), not from a socket.
        #[arg(long, value_name = "ARM")]
        zenoh: Option<String>,
        /// With --zenoh: connect to this endpoint (repeatable), e.g. tcp/127.0.0.1:7447.
        #[arg(long, requires = "zenoh")]
        zenoh_connect: Vec<String>,
        /// With --zenoh: Zenoh's JSON5 configuration file (endpoints, authentication).
        #[arg(long, requires = "zenoh")]
        zenoh_config: Option<std::path::PathBuf>,
        /// With --zenoh: how long to wait for the first status, s.
        #[arg(long, default_value_t = 10.0, requires = "zenoh")]
        timeout: f64,
    },
    /// Enable the drives of a running bridge.
    Enable {
        #[command(flatten)]
        socket: SocketArg,
    },
    /// Disable the drives (brakes on; the bridge keeps running).
    Disable {
        #[command(flatten)]
        socket: SocketArg,
    },
    /// Stop the arm and the bridge (quick stop, disable, pre-operational).
    Stop {
        #[command(flatten)]
        socket: SocketArg,
    },
    /// Clear a latched fault (the bridge boots the drives again).
    Reset {
        #[command(flatten)]
        socket: SocketArg,
    },
    /// A terminal teach pendant and live bus monitor for a running bridge: see the arm, jog it
    /// with held keys (e to enable first), stop it, see the bus (? for every key).
    #[cfg(unix)]
    Pendant {
        #[command(flatten)]
        socket: SocketArg,
        /// Read the bus from this CAN interface (e.g. vcan0) instead of having the bridge
        /// relay its frames.
        #[arg(long)]
        iface: Option<String>,
    },
    /// Jog the tool (Cartesian) or one joint for a while, then stop; prints the travel.
    #[command(group(clap::ArgGroup::new("what").required(true).args(["linear", "angular", "joint"])))]
    Jog {
        #[command(flatten)]
        socket: SocketArg,
        /// Linear velocity vx,vy,vz in m/s.
        #[arg(long, value_parser = three, allow_hyphen_values = true)]
        linear: Option<[f64; 3]>,
        /// Angular velocity wx,wy,wz in rad/s.
        #[arg(long, value_parser = three, allow_hyphen_values = true)]
        angular: Option<[f64; 3]>,
        /// Frame of the twist.
        #[arg(long, default_value = "base", value_parser = ["base", "tool"])]
        frame: String,
        /// Joint number 1..6 (a joint jog; with --speed).
        #[arg(long, conflicts_with_all = ["linear", "angular"], value_parser = clap::value_parser!(u8).range(1..=6))]
        joint: Option<u8>,
        /// Joint speed, rad/s.
        #[arg(long, allow_hyphen_values = true, requires = "joint", value_parser = finite)]
        speed: Option<f64>,
        /// How long to jog (e.g. 1s, 500ms).
        #[arg(long = "for", value_parser = span)]
        for_: f64,
    },
    /// Move to joint angles or a TCP pose (straight line) and wait until there.
    #[command(group(clap::ArgGroup::new("target").required(true).args(["joints", "pose"])))]
    Move {
        #[command(flatten)]
        socket: SocketArg,
        /// Six joint angles, rad, comma-separated.
        #[arg(long, value_parser = six, allow_hyphen_values = true)]
        joints: Option<[f64; 6]>,
        /// x,y,z,rx,ry,rz (m, rotation vector rad).
        #[arg(long, value_parser = six, allow_hyphen_values = true)]
        pose: Option<[f64; 6]>,
        /// Joint move: exactly this long, s.
        #[arg(long, value_parser = sim_seconds, conflicts_with = "pose")]
        duration: Option<f64>,
        /// Joint move: fraction of the joint limits (0, 1]; pose move: TCP speed, m/s.
        #[arg(long, allow_hyphen_values = true, value_parser = positive)]
        speed: Option<f64>,
    },
    /// Forward kinematics: pose of the tool flange for six joint angles (rad).
    Fk {
        /// Preset (ur3, ur5, ur10, ur3e, ur5e, ur10e, ur16e) or path to a config file.
        #[arg(long, visible_alias = "config", default_value = "ur5")]
        model: String,
        /// Joint angles q1..q6 in rad.
        #[arg(
            num_args = 6,
            required = true,
            allow_negative_numbers = true,
            value_name = "Q"
        )]
        q: Vec<f64>,
        /// Print JSON: {"position":[..],"rotvec":[..],"matrix":[[..]]}.
        #[arg(long)]
        json: bool,
    },
    /// Inverse kinematics: every joint solution for a tool pose (m, rotation vector in rad).
    Ik {
        /// Preset or path to a config file.
        #[arg(long, visible_alias = "config", default_value = "ur5")]
        model: String,
        /// X Y Z RX RY RZ (omit with --stdin).
        #[arg(
            num_args = 6,
            allow_negative_numbers = true,
            value_name = "POSE",
            required_unless_present = "stdin",
            conflicts_with = "stdin"
        )]
        pose: Vec<f64>,
        /// Seed configuration, six comma-separated angles in rad; solutions are sorted by
        /// distance to it and each angle is taken nearest it modulo 2π.
        #[arg(long, value_parser = six, allow_hyphen_values = true, default_value = "0,0,0,0,0,0")]
        seed: [f64; 6],
        /// Read one JSON pose per line on stdin (the `fk --json` shape or {"position","rotvec"}),
        /// print one JSON line per input.
        #[arg(long)]
        stdin: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Inverse dynamics τ = M(q)q̈ + C(q,q̇)q̇ + g(q), the gravity vector and the mass matrix.
    Dyn {
        /// Preset or path to a config file.
        #[arg(long, visible_alias = "config", default_value = "ur5")]
        model: String,
        /// Joint angles, six comma-separated values in rad.
        #[arg(long, value_parser = six, allow_hyphen_values = true)]
        q: [f64; 6],
        /// Joint velocities, rad/s.
        #[arg(long, value_parser = six, allow_hyphen_values = true, default_value = "0,0,0,0,0,0")]
        qd: [f64; 6],
        /// Joint accelerations, rad/s².
        #[arg(long, value_parser = six, allow_hyphen_values = true, default_value = "0,0,0,0,0,0")]
        qdd: [f64; 6],
        /// Payload mass at the flange, kg (centre of mass from the config's [payload]).
        #[arg(long, allow_hyphen_values = true)]
        payload: Option<f64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Time the robot math in-process (median ns per call).
    Bench {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Decode candump output (default or -L format) from stdin into CANopen meaning.
    Decode {
        /// Preset or config file whose drives the PDOs are scaled for.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
    },
    /// Each drive's DCF as urcan configures it: its EDS with a ParameterValue for every object
    /// the boot writes, and [DeviceComissioning] NodeID and Baudrate.
    Dcf {
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// Only the joint on this node.
        #[arg(long, value_parser = node_id, allow_hyphen_values = true)]
        node: Option<u8>,
        /// Write one file per drive into this directory (printed otherwise).
        #[arg(long)]
        out: Option<std::path::PathBuf>,
        /// The controller the drives are configured for.
        #[arg(long, default_value = "sp", value_parser = controller)]
        controller: urcan::control::ControllerKind,
    },
    /// Frames and worst-case bits per cycle, and the bus load at the configured bit rate.
    Busload {
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// Include the CSP RPDO2 (controller pd-drive).
        #[arg(long)]
        csp: bool,
        /// The controller whose PDO layout is counted (default pd, or pd-drive with --csp);
        /// a drive whose EDS lacks what it needs is refused.
        #[arg(long, value_parser = controller, conflicts_with = "csp")]
        controller: Option<urcan::control::ControllerKind>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Six emulated CiA 402 drives over one arm model on a CAN interface (Ctrl-C stops).
    Emulate(Box<commands::emulate::EmulateArgs>),
    /// Read or write one object of a node over SDO on a CAN interface.
    Sdo {
        /// CAN interface (e.g. vcan0).
        #[arg(long)]
        iface: String,
        /// Node id of the server, 1..=127.
        #[arg(long, value_parser = node_id, allow_hyphen_values = true)]
        node: u8,
        /// Object as hex INDEX:SUB, e.g. 0x1018:01.
        object: String,
        /// Value to write as TYPE:VALUE (u8 i8 u16 i16 u32 i32 f32 str hex); omit to read.
        #[arg(allow_hyphen_values = true)]
        value: Option<String>,
        /// Use SDO block transfer.
        #[arg(long)]
        block: bool,
        /// Timeout per response, ms.
        #[arg(long, default_value_t = 1000, value_parser = timeout_ms, allow_hyphen_values = true)]
        timeout_ms: u32,
    },
    /// Which nodes answer on a CAN interface: each one's device type and profile (0x1000),
    /// identity (0x1018:01..04) and name (0x1008); objects a node refuses are reported as not
    /// readable. With --config: which joint each node is, which joints are missing, which nodes
    /// are unexpected, and whether each identity is the one the joint expects. Exit status 0
    /// when the scan ran (even if nothing answered); 1 with the reasons when --config finds a
    /// joint missing or a drive with another identity.
    Scan {
        /// CAN interface (e.g. vcan0).
        #[arg(long)]
        iface: String,
        /// Node ids to ask: a list of ids and ranges, e.g. 1-6,10,20-22 (each 1..=127).
        #[arg(long, default_value = "1-127", value_parser = node_list, allow_hyphen_values = true)]
        nodes: NodeList,
        /// Preset or config file to compare the bus with.
        #[arg(long)]
        config: Option<String>,
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Time to wait for each answer, ms (a node not answering 0x1000 in it is absent).
        #[arg(long, default_value_t = 100, value_parser = timeout_ms, allow_hyphen_values = true)]
        timeout_ms: u32,
    },
    /// Give new drives (no node-ID: CiA 305 LSS) the config's node-IDs and bit rate: fastscan,
    /// assign by [[joints]] serial (or --assign-in-order), store, reset, verify as `urcan scan
    /// --config` does. Prints identity -> joint -> node-ID; exit status 1 if anything is left.
    Commission(commands::commission::CommissionArgs),
    /// The closed loop (bridge + emulated drives over the in-process bus) on a virtual clock.
    Sim {
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// pd, pd-motor, sp, sp-central, pd-drive or sp-drive.
        #[arg(long, default_value = "sp", value_parser = controller)]
        controller: urcan::control::ControllerKind,
        /// Path to track.
        #[arg(long, value_enum, default_value = "circle")]
        trajectory: urcan::harness::sim::PathKind,
        /// Total simulated time, s, at most 3600 (default: boot + path + 0.5 s residual window).
        #[arg(long, value_parser = sim_seconds, allow_hyphen_values = true)]
        duration: Option<f64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Write a plot (SVG, or PNG for a .png name): joints and tool path, reference vs actual.
        #[arg(long)]
        plot: Option<std::path::PathBuf>,
        /// Write every frame as a candump -L log.
        #[arg(long)]
        log: Option<std::path::PathBuf>,
        /// The emulator's plant integrator: reference (what every figure is measured with) or
        /// fast (multirate; `urcan emulate --plant fast`).
        #[arg(long, default_value = "reference")]
        plant: urcan::emulator::Solver,
        /// Replay timed control-socket requests (one JSON object per line with "at" in s;
        /// jogs may have "for") against the simulated arm instead of running a path.
        #[arg(long)]
        script: Option<std::path::PathBuf>,
        /// Make a joint-torque sensor lie from a time on (bus time, s), as `urcan emulate
        /// --sensor-fault`: NODE@SECONDS:KIND, KIND `frozen`, `flipped`, `offset=NM`, `noisy=NM`.
        #[arg(long, allow_hyphen_values = true)]
        sensor_fault: Vec<urcan::emulator::fault::SensorFault>,
        /// Push one joint's link with an external torque for a while, as `urcan emulate
        /// --push` (a collision): NODE@SECONDS..SECONDS:NM, bus time. Shows what a wire test's
        /// push does to the arm before it is run on the wire.
        #[arg(long, allow_hyphen_values = true)]
        push: Vec<urcan::emulator::fault::Push>,
        /// Record the run as MCAP (ROS 2 messages, every CAN frame) into this .mcap file.
        #[arg(long)]
        record: Option<std::path::PathBuf>,
        /// The supervisor only observes: its first trip is logged (an event), never acted on,
        /// so the run shows what the arm does unsupervised (whether a fault was a true one).
        #[arg(long)]
        observe_supervision: bool,
        #[command(flatten)]
        plant_args: commands::sim::PlantArgs,
    },
    /// Search a controller's gains on the simulated plant (one procedure for all, 20 % margin).
    Tune {
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// pd, pd-motor, sp, sp-central, pd-drive or sp-drive.
        #[arg(long, value_parser = controller)]
        controller: urcan::control::ControllerKind,
        /// Write the best gains into this config file's [control] table.
        #[arg(long)]
        write: Option<std::path::PathBuf>,
        /// Print JSON (every candidate).
        #[arg(long)]
        json: bool,
        /// Evaluation budget (default 150, the same for every controller; another value is a
        /// quick look and refuses --write), 1..=2000.
        #[arg(long, value_parser = budget, allow_hyphen_values = true)]
        budget: Option<usize>,
        #[command(flatten)]
        plant_args: commands::sim::PlantArgs,
    },
    /// The stable Kτ range of one drive's joint-torque loop on a bench (link held), as the
    /// loop's delay, τ̇ filter, rate and τ̇ source change one at a time (docs/controllers.md).
    TorqueLoop {
        /// Preset or config file (the joint and the shipped `sp-drive` Dτ factor).
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// Joint, 1..=6.
        #[arg(long, default_value_t = 1)]
        joint: usize,
    },
    /// The bridge: boot, configure and drive the arm on a CAN interface until Ctrl-C/SIGTERM.
    Run {
        /// CAN interface (e.g. vcan0).
        #[arg(long)]
        iface: String,
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// pd, pd-motor, sp, sp-central, pd-drive or sp-drive.
        #[arg(long, default_value = "sp", value_parser = controller)]
        controller: urcan::control::ControllerKind,
        /// What to do once enabled: hold the pose, or move to a path's start and run it.
        #[arg(long, value_enum, default_value = "hold")]
        trajectory: urcan::harness::sim::PathKind,
        /// Stop by itself after this many seconds of running (at most 31 days).
        #[arg(long, value_parser = run_seconds, allow_hyphen_values = true)]
        duration: Option<f64>,
        /// Control socket path (default: $XDG_RUNTIME_DIR/urcan.sock, else /tmp/urcan-IFACE.sock).
        #[arg(long)]
        socket: Option<std::path::PathBuf>,
        /// No control socket.
        #[arg(long, conflicts_with = "socket")]
        no_socket: bool,
        /// `wall`: the cycle runs at the SYNC period on the wall clock (an arm). `bus`: each
        /// SYNC waits until the previous cycle's TPDOs are in, so a slow machine delays
        /// cycles instead of losing them (tests between processes; never for a real arm).
        #[arg(long, default_value = "wall")]
        pace: urcan::driver::clock::Pacing,
        /// Print the final report as JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        cycle: commands::run::CycleArgs,
        /// Record the run as MCAP (ROS 2 messages, every CAN frame) into this .mcap file.
        #[arg(long)]
        record: Option<std::path::PathBuf>,
        #[command(flatten)]
        zenoh: commands::run::ZenohArgs,
    },
    /// Emulator and bridge in one process: urcan's circle and sine paths under PD and SP control.
    Demo {
        /// Preset or config file.
        #[arg(long, visible_alias = "model", default_value = "ur5")]
        config: String,
        /// Where to write demo.log (candump -L), the plots demo.svg and demo.png, and the jog
        /// part's demo-jog.svg and demo-jog.png.
        #[arg(long, default_value = "out")]
        out: std::path::PathBuf,
        /// Run on this SocketCAN interface (e.g. vcan0) on the wall clock, the bridge and the
        /// drives each on their own socket (watch it with `candump -L vcan0`); default: the
        /// in-process bus on the virtual clock.
        #[arg(long)]
        iface: Option<String>,
        /// With --iface: `wall` (real time, as an arm runs) or `bus` (each step waits for the
        /// frames on the wire: the frames and the table of the in-process run, at any speed).
        #[arg(long, default_value = "wall", requires = "iface")]
        pace: urcan::driver::clock::Pacing,
        /// The emulator's plant solver: reference or fast (for slow hosts, such as the guest).
        #[arg(long, default_value = "reference")]
        plant: urcan::emulator::Solver,
        /// Instead of the comparison: emulator and bridge on the wall clock with a control
        /// socket, until Ctrl-C or `urcan stop` (for `urcan jog`, `status`, the pendant).
        #[arg(long)]
        serve: bool,
        /// With --serve: the control socket (default: $XDG_RUNTIME_DIR/urcan.sock, else
        /// /tmp/urcan-demo.sock).
        #[arg(long, requires = "serve")]
        socket: Option<std::path::PathBuf>,
        /// With --serve: the controller.
        #[arg(long, default_value = "sp", value_parser = controller, requires = "serve")]
        controller: urcan::control::ControllerKind,
        /// With --serve: raise a drive fault, NODE@SECONDS[:CODE] after the start (default
        /// 0x2310 over-current), as `urcan emulate --drive-fault` (to see a pendant show it).
        #[arg(long, requires = "serve", allow_hyphen_values = true)]
        drive_fault: Vec<urcan::emulator::fault::DriveFault>,
        /// With --serve: stop after this many seconds of running, and print the run's report
        /// (with --json as JSON: scripts/rt-bench.sh reads its SYNC lateness).
        #[arg(long, requires = "serve", value_parser = run_seconds, allow_hyphen_values = true)]
        duration: Option<f64>,
        /// With --serve and --duration: the report as JSON.
        #[arg(long, requires = "duration")]
        json: bool,
        #[command(flatten)]
        cycle: commands::run::CycleArgs,
        /// Record the run as MCAP (ROS 2 messages, every CAN frame) into this .mcap file.
        #[arg(long)]
        record: Option<std::path::PathBuf>,
        /// With --serve: the bridge on Zenoh too (see `urcan run --help`).
        #[command(flatten)]
        zenoh: commands::run::ZenohArgs,
    },
}

fn run(cli: Cli) -> Result<(), CommandError> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match cli.command {
        Command::Fk { model, q, json } => {
            let cfg = Config::from_model_arg(&model)?;
            let q: [f64; 6] = q.try_into().expect("clap enforces six values");
            commands::kinematics::fk(&cfg, &q, json, &mut out)
        }
        Command::Ik {
            model,
            pose,
            seed,
            stdin,
            json,
        } => {
            let cfg = Config::from_model_arg(&model)?;
            if stdin {
                let input = std::io::stdin();
                commands::kinematics::ik_stream(&cfg, &seed, &mut input.lock(), &mut out)
            } else {
                let p: [f64; 6] = pose.try_into().expect("clap enforces six values");
                commands::kinematics::ik_one(&cfg, &p, &seed, json, &mut out)
            }
        }
        Command::Dyn {
            model,
            q,
            qd,
            qdd,
            payload,
            json,
        } => {
            let cfg = Config::from_model_arg(&model)?;
            commands::kinematics::dynamics(&cfg, &q, &qd, &qdd, payload, json, &mut out)
        }
        Command::Bench { json } => {
            let r = urcan::bench::run_model();
            let c = urcan::bench::run_cycle();
            let mut v = serde_json::to_value(&r).expect("serialisable");
            if let (Some(o), serde_json::Value::Object(c)) = (
                v.as_object_mut(),
                serde_json::to_value(&c).expect("serialisable"),
            ) {
                o.extend(c);
            }
            if json {
                writeln!(out, "{v}")?;
            } else {
                writeln!(out, "median ns per call (UR5, random inputs):")?;
                for (k, x) in v.as_object().expect("struct") {
                    writeln!(out, "  {k:<22} {:>10.1}", x.as_f64().unwrap_or(f64::NAN))?;
                }
            }
            Ok(())
        }
        Command::Decode { config } => {
            let cfg = Config::from_model_arg(&config)?;
            let input = std::io::stdin();
            commands::decode::run(&cfg, &mut input.lock(), &mut out)
        }
        Command::Dcf {
            config,
            node,
            out: dir,
            controller,
        } => {
            let cfg = Config::from_model_arg(&config)?;
            commands::dcf::run(&cfg, controller, node, dir.as_deref(), &mut out)?;
            Ok(())
        }
        Command::Busload {
            config,
            csp,
            controller,
            json,
        } => {
            let cfg = Config::from_model_arg(&config)?;
            let kind = controller.unwrap_or(if csp {
                urcan::control::ControllerKind::PdDrive
            } else {
                urcan::control::ControllerKind::Pd
            });
            let b = commands::run::busload(&cfg, kind)?;
            if json {
                writeln!(out, "{}", serde_json::to_string(&b).expect("serialisable"))?;
            } else {
                writeln!(
                    out,
                    "{} at {} bit/s, SYNC every {} us",
                    cfg.name, b.bitrate, b.period_us
                )?;
                writeln!(out, "  frames per cycle:      {}", b.frames_per_cycle)?;
                writeln!(
                    out,
                    "  bits per cycle:        {} (no stuffing) .. {} (worst-case stuffing)",
                    b.bits_min, b.bits_max
                )?;
                writeln!(
                    out,
                    "  heartbeats + TPDO2:    {:.1} bits per cycle (average)",
                    b.heartbeat_bits_per_cycle
                )?;
                writeln!(
                    out,
                    "  load:                  {:.1} % .. {:.1} %",
                    b.load_min * 100.0,
                    b.load_max * 100.0
                )?;
            }
            match b.verdict() {
                urcan::bridge::budget::Verdict::Ok => Ok(()),
                urcan::bridge::budget::Verdict::Warn(m) => {
                    writeln!(std::io::stderr(), "warning: {m}")?;
                    Ok(())
                }
                urcan::bridge::budget::Verdict::Refuse(m) => Err(CommandError(m)),
            }
        }
        Command::Emulate(args) => commands::emulate::main(&args, &mut out),
        Command::Commission(args) => commands::commission::main(&args, &mut out),
        Command::Scan {
            iface,
            nodes,
            config,
            json,
            timeout_ms,
        } => {
            let cfg = config.as_deref().map(Config::from_model_arg).transpose()?;
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()?;
            rt.block_on(async {
                let bus = urcan::bus::Bus::socketcan(&iface).map_err(CommandError::msg)?;
                commands::scan::run(&bus, &nodes.0, timeout_ms, cfg.as_ref(), json, &mut out).await
            })
        }
        Command::Sdo {
            iface,
            node,
            object,
            value,
            block,
            timeout_ms,
        } => {
            let (index, sub) = commands::sdo::parse_mux(&object)?;
            let data = value
                .as_deref()
                .map(commands::sdo::parse_value)
                .transpose()?;
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()?;
            rt.block_on(async {
                let bus = urcan::bus::Bus::socketcan(&iface).map_err(CommandError::msg)?;
                let writing = data.is_some();
                let got = commands::sdo::transfer(&bus, node, index, sub, data, block, timeout_ms)
                    .await?;
                if writing {
                    writeln!(out, "node {node} 0x{index:04X}:{sub:02X} written")?;
                } else {
                    writeln!(
                        out,
                        "node {node} 0x{index:04X}:{sub:02X} = {}",
                        commands::sdo::format_bytes(&got)
                    )?;
                }
                Ok(())
            })
        }
        Command::Sim {
            config,
            controller,
            trajectory,
            duration,
            json,
            plot,
            log,
            plant,
            script: Some(script),
            sensor_fault,
            push,
            record,
            observe_supervision: _,
            plant_args: _,
        } => {
            if !sensor_fault.is_empty() || !push.is_empty() {
                return Err(CommandError(
                    "--sensor-fault and --push are for a path's run, not --script".into(),
                ));
            }
            if record.is_some() {
                return Err(CommandError(
                    "--record records a path's run; --script runs are not recorded".into(),
                ));
            }
            let cfg = Config::from_model_arg(&config)?;
            let _ = (trajectory, duration, plot, log);
            commands::sim::script(&cfg, controller, plant, &script, json, &mut out)
        }
        Command::Sim {
            config,
            controller,
            trajectory,
            duration,
            json,
            plot,
            log,
            plant,
            script: None,
            sensor_fault,
            push,
            record,
            observe_supervision,
            plant_args,
        } => {
            let cfg = Config::from_model_arg(&config)?;
            let kind = controller;
            let mut o = urcan::harness::sim::SimOptions::new(kind, trajectory);
            for f in &sensor_fault {
                if !cfg.joints.iter().any(|j| j.node_id == f.node) {
                    return Err(CommandError(format!(
                        "--sensor-fault: node {} is no joint of the configuration",
                        f.node
                    )));
                }
            }
            for p in &push {
                if !cfg.joints.iter().any(|j| j.node_id == p.node) {
                    return Err(CommandError(format!(
                        "--push: node {} is no joint of the configuration",
                        p.node
                    )));
                }
            }
            o.faults.sensor_fault = sensor_fault;
            o.faults.push = push;
            o.observe_supervision = observe_supervision;
            o.duration_s = duration;
            o.solver = plant;
            o.plant = plant_args.settings()?;
            if let (Some(i), Some(d)) = (&o.plant.impulse, duration) {
                if i.at_s + i.duration_s >= d {
                    return Err(CommandError(format!(
                        "--impulse-at {} s + --impulse-for {} s ends after --duration {d} s \
                         (counted from the start, the pulse from the path's): it would never \
                         be applied",
                        i.at_s, i.duration_s
                    )));
                }
            }
            if let Some(i) = &o.plant.impulse {
                // Record the response for 1.5 s after the pulse.
                o.tail_s = o.tail_s.max(i.at_s + i.duration_s + 1.5);
            }
            let (plot, log, record) = (plot.as_deref(), log.as_deref(), record.as_deref());
            commands::sim::run(&cfg, &o, json, plot, log, record, &mut out).map(|_| ())
        }
        Command::TorqueLoop { config, joint } => {
            let cfg = Config::from_model_arg(&config)?;
            commands::torque_loop::run(&cfg, joint.wrapping_sub(1), &mut out)
        }
        Command::Tune {
            config,
            controller,
            write,
            json,
            budget,
            plant_args,
        } => {
            let cfg = Config::from_model_arg(&config)?;
            let plant = plant_args.settings()?;
            if plant.impulse.is_some() {
                return Err(CommandError(
                    "--impulse is for `urcan sim`: the tuner scores tracking".into(),
                ));
            }
            // A drive that cannot run the controller is refused before the search.
            commands::run::drive_profiles(&cfg, controller)?;
            // The file the gains go into must load before the (long) search, not after it.
            if let Some(p) = write.as_deref() {
                Config::load(p)?;
            }
            let mut sim = urcan::harness::sim::SimOptions::new(
                controller,
                urcan::harness::sim::PathKind::Circle,
            );
            sim.plant = plant;
            let opts = urcan::harness::tune::TuneOptions {
                budget,
                sim: Some(sim),
            };
            commands::tune::run(&cfg, controller, &opts, write.as_deref(), json, &mut out)
                .map(|_| ())
        }
        Command::Run {
            iface,
            config,
            controller,
            trajectory,
            duration,
            socket,
            no_socket,
            pace,
            json,
            cycle,
            record,
            zenoh,
        } => {
            let net = zenoh.options()?;
            let cfg = Config::from_model_arg(&config)?;
            let kind = controller;
            let socket = (!no_socket)
                .then(|| socket.unwrap_or_else(|| urcan::api::default_socket_path(&iface)));
            commands::run::run(
                &cfg,
                &iface,
                kind,
                trajectory,
                duration,
                socket.as_deref(),
                pace,
                &cycle,
                json,
                record.as_deref(),
                net.as_ref(),
                &mut out,
            )
            .map(|_| ())
        }
        Command::Status {
            socket,
            json,
            zenoh: None,
            ..
        } => commands::control::status(socket.socket.as_deref(), json, &mut out),
        Command::Status {
            json,
            zenoh: Some(arm),
            zenoh_connect,
            zenoh_config,
            timeout,
            ..
        } => {
            let args = commands::run::ZenohArgs {
                zenoh: true,
                zenoh_config,
                zenoh_listen: Vec::new(),
                zenoh_connect,
                arm,
                ros_domain: 0,
                joint_states_rate: urcan::net::options::DEFAULT_JOINT_STATES_HZ,
            };
            let opts = args.options()?.expect("--zenoh given");
            if !(timeout > 0.0 && timeout.is_finite()) {
                return Err(CommandError(format!("--timeout {timeout}: seconds > 0")));
            }
            let wait = std::time::Duration::from_secs_f64(timeout);
            commands::control::status_zenoh(&opts, wait, json, &mut out)
        }
        Command::Enable { socket } => {
            commands::control::simple(socket.socket.as_deref(), "enable", &mut out)
        }
        Command::Disable { socket } => {
            commands::control::simple(socket.socket.as_deref(), "disable", &mut out)
        }
        Command::Stop { socket } => {
            commands::control::simple(socket.socket.as_deref(), "stop", &mut out)
        }
        Command::Reset { socket } => {
            commands::control::simple(socket.socket.as_deref(), "reset_fault", &mut out)
        }
        Command::Jog {
            socket,
            linear,
            angular,
            frame,
            joint,
            speed,
            for_,
        } => {
            let spec = match joint {
                Some(j) => commands::control::JogSpec::Joint {
                    joint: j as usize,
                    speed: speed
                        .ok_or_else(|| CommandError("--joint needs --speed (rad/s)".into()))?,
                },
                None => commands::control::JogSpec::Twist {
                    linear: linear.unwrap_or([0.0; 3]),
                    angular: angular.unwrap_or([0.0; 3]),
                    frame,
                },
            };
            commands::control::jog(socket.socket.as_deref(), &spec, for_, &mut out)
        }
        Command::Move {
            socket,
            joints,
            pose,
            duration,
            speed,
        } => {
            let spec = match (joints, pose) {
                (Some(target), _) => commands::control::MoveSpec::Joints {
                    target,
                    duration,
                    speed,
                },
                (None, Some(pose)) => commands::control::MoveSpec::Pose { pose, speed },
                (None, None) => unreachable!("clap requires one"),
            };
            commands::control::move_to(socket.socket.as_deref(), &spec, &mut out)
        }
        Command::Demo {
            config,
            out: dir,
            iface: _,
            plant: _,
            pace: _,
            serve: true,
            socket,
            controller,
            drive_fault,
            duration,
            json,
            cycle,
            record,
            zenoh,
        } => {
            let net = zenoh.options()?;
            let cfg = Config::from_model_arg(&config)?;
            let socket = socket.unwrap_or_else(|| urcan::api::default_socket_path("demo"));
            let nodes: Vec<u8> = cfg.joints.iter().map(|j| j.node_id).collect();
            if let Some(f) = drive_fault.iter().find(|f| !nodes.contains(&f.node)) {
                return Err(CommandError(format!(
                    "--drive-fault: node {} is not a drive of {} (node ids {nodes:?})",
                    f.node, cfg.name
                )));
            }
            let faults = urcan::emulator::FaultPlan {
                drive_fault: drive_fault.clone(),
                ..urcan::emulator::FaultPlan::default()
            };
            commands::run::demo_serve(
                &cfg,
                controller,
                &socket,
                duration,
                faults,
                &cycle,
                json,
                record.as_deref(),
                net.as_ref(),
                &mut out,
            )
            .map(|_| {
                let _ = dir;
            })
        }
        #[cfg(unix)]
        Command::Pendant { socket, iface } => urcan::pendant::run(&urcan::pendant::Options {
            socket: socket.socket,
            iface,
        })
        .map_err(CommandError),
        Command::Demo {
            config,
            out: dir,
            iface,
            plant,
            pace,
            cycle,
            record,
            zenoh,
            ..
        } => {
            if zenoh.zenoh {
                return Err(CommandError(
                    "--zenoh puts `urcan demo --serve`'s bridge on the network: add --serve".into(),
                ));
            }
            if cycle.rt || cycle.timer.is_some() {
                return Err(CommandError(
                    "--rt and --timer time the bridge's cycle of `urcan demo --serve`: add --serve"
                        .into(),
                ));
            }
            let cfg = Config::from_model_arg(&config)?;
            let opts = commands::run::DemoOptions {
                iface,
                solver: plant,
                pacing: pace,
                record,
            };
            commands::run::demo(&cfg, &dir, &opts, &mut out).map(|_| ())
        }
    }
}

/// Rewrites negative numbers that clap would take for flags (`-inf`, `-.5`, `-5.`, `-1E3`) into
/// the plain digit form it recognises as a value (`-1e999` for an infinity, which parses back to
/// one): `urcan fk 0 -inf 0 0 0 0` is then refused as a non-finite angle, not as an unknown
/// flag `-i`. Flags never parse as numbers, so none is touched.
fn plain_negative_numbers(
    args: impl Iterator<Item = std::ffi::OsString>,
) -> Vec<std::ffi::OsString> {
    args.map(|a| {
        let Some(s) = a.to_str() else { return a };
        if !s.starts_with('-') || s.starts_with("--") {
            return a;
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_infinite() => "-1e999".into(),
            Ok(v) if v.is_finite() => format!("{v}").into(),
            _ => a,
        }
    })
    .collect()
}

fn main() -> ExitCode {
    let cli = Cli::parse_from(plain_negative_numbers(std::env::args_os()));
    urcan::logging::init();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "urcan: {e}");
            ExitCode::FAILURE
        }
    }
}
