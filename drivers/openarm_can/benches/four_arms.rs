//! Four arms in one process at 1 kHz, as the robot node will run them: one
//! driver thread per bus, each paced by an absolute-time ticker, each arm
//! simulated by its own thread on its own virtual bus.
//!
//! Prints the CPU time per 1 kHz cycle of the driver threads (what the
//! robot node pays) and of the whole process (drivers + four simulated
//! arms), and the cycle latency distribution.
//!
//! `cargo bench -p openarm_can --bench four_arms [-- SECONDS]`

use std::sync::Arc;
use std::time::{Duration, Instant};

use openarm_can::sim::{SimArm, SimArmConfig, SimNode};
use openarm_can::{Arm, ArmConfig, MitCommand, MonotonicClock, SharedClock, VirtualBus};
use openarm_kinematics::{RobotModel, Side};

/// utime + stime of a /proc stat file, seconds (clock ticks of 10 ms).
fn cpu_secs(path: &str) -> f64 {
    let stat = std::fs::read_to_string(path).unwrap_or_default();
    let after_comm = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
    let fields: Vec<&str> = after_comm.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // Fields after the command name: state is index 0, utime 11, stime 12.
    (ticks(11) + ticks(12)) / 100.0
}

fn main() {
    let secs: f64 = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(5.0);
    let cycles = (secs * 1000.0) as usize;
    let robot = RobotModel::v10();
    let clock: SharedClock = Arc::new(MonotonicClock::new());
    let proc_start = cpu_secs("/proc/self/stat");
    let wall_start = Instant::now();
    let mut workers = Vec::new();
    for (name, side) in [
        ("left_leader", Side::Left),
        ("right_leader", Side::Right),
        ("left_follower", Side::Left),
        ("right_follower", Side::Right),
    ] {
        let clock = clock.clone();
        let model = robot.arm(side).clone();
        workers.push(std::thread::spawn(move || {
            let bus = VirtualBus::new(name, true, clock.clone());
            let _sim = SimNode::spawn(
                SimArm::new(SimArmConfig::openarm(model, true)),
                bus.endpoint(),
                clock.clone(),
            );
            let mut arm = Arm::new(bus.endpoint(), ArmConfig::openarm(true), clock).expect("arm");
            arm.enable_all().expect("enable");
            let cmds = [MitCommand {
                kd: 1.0,
                ..MitCommand::zero_torque()
            }; 8];
            let cpu0 = cpu_secs("/proc/thread-self/stat");
            let mut latencies = Vec::with_capacity(cycles);
            let mut missed = 0;
            let mut overruns = 0;
            let period = Duration::from_millis(1);
            let mut next = Instant::now();
            for _ in 0..cycles {
                let t = Instant::now();
                let report = arm.mit_all(&cmds).expect("cycle");
                latencies.push(t.elapsed());
                missed += report.missing.len();
                next += period;
                let now = Instant::now();
                if next > now {
                    std::thread::sleep(next - now);
                } else {
                    overruns += 1;
                    next = now;
                }
            }
            (cpu_secs("/proc/thread-self/stat") - cpu0, latencies, missed, overruns)
        }));
    }
    let mut driver_cpu = 0.0;
    let mut all = Vec::new();
    let mut missed = 0;
    let mut overruns = 0;
    for w in workers {
        let (cpu, lat, m, o) = w.join().expect("worker");
        driver_cpu += cpu;
        all.extend(lat);
        missed += m;
        overruns += o;
    }
    let wall = wall_start.elapsed().as_secs_f64();
    let proc_cpu = cpu_secs("/proc/self/stat") - proc_start;
    all.sort();
    let pct = |p: f64| all[((all.len() - 1) as f64 * p) as usize].as_secs_f64() * 1e6;
    println!("four arms at 1 kHz for {secs} s ({cycles} cycles per arm, wall {wall:.2} s)");
    println!(
        "  driver threads: {:.1} us CPU per 1 kHz cycle (all four arms), {:.1} % of one core",
        driver_cpu / cycles as f64 * 1e6,
        driver_cpu / wall * 100.0
    );
    println!(
        "  whole process (drivers + 4 simulated arms): {:.1} us CPU per cycle, {:.1} % of one core",
        proc_cpu / cycles as f64 * 1e6,
        proc_cpu / wall * 100.0
    );
    println!(
        "  cycle latency (8 commands + 8 replies): p50 {:.0} us, p99 {:.0} us, max {:.0} us",
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
    println!("  missed replies {missed}, loop overruns {overruns}");
}
