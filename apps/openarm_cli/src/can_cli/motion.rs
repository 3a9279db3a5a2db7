//! `monitor` (live states at a fixed rate) and `demo` (hold, track, fall on a simulated arm).

// The command line's types and imports, shared by its parts.
use super::*;

/// Pace a loop at a fixed rate against the monotonic clock.
pub(super) struct Ticker {
    next: Instant,
    period: Duration,
}

impl Ticker {
    fn new(rate_hz: f64) -> Self {
        Self {
            next: Instant::now(),
            period: Duration::from_secs_f64(1.0 / rate_hz),
        }
    }
    fn wait(&mut self) {
        self.next += self.period;
        let now = Instant::now();
        if self.next > now {
            std::thread::sleep(self.next - now);
        } else {
            self.next = now;
        }
    }
}

pub(super) fn monitor(session: &mut Session, rate_hz: f64, duration_secs: Option<f64>, json: bool) -> Result<String> {
    if !(rate_hz > 0.0 && rate_hz <= 1000.0) {
        bail!("--rate-hz must be in (0, 1000], got {rate_hz}");
    }
    let start = Instant::now();
    let mut ticker = Ticker::new(rate_hz);
    loop {
        let report = session.arm.refresh_all()?;
        let t = start.elapsed().as_secs_f64();
        let states = session.arm.states();
        if json {
            let line: Vec<_> = states
                .iter()
                .map(|s| s.map(|s| serde_json::json!({"q": s.position_rad, "dq": s.velocity_rad_s, "tau": s.torque_nm, "status": s.status.code()})))
                .collect();
            println!(
                "{}",
                serde_json::json!({"t_secs": t, "motors": line, "missing": report.missing})
            );
        } else {
            let q: Vec<String> = states
                .iter()
                .enumerate()
                .map(|(i, s)| match s {
                    Some(s) if !report.missing.contains(&i) => format!("{:+.3}", s.position_rad),
                    _ => "  --  ".to_owned(),
                })
                .collect();
            println!("{t:8.3}s  q [rad] {}", q.join(" "));
        }
        if duration_secs.is_some_and(|d| t >= d) {
            return Ok(String::new());
        }
        ticker.wait();
    }
}

#[derive(Serialize)]
pub(super) struct DemoOut {
    hold_max_error_rad: f64,
    track_max_error_rad: f64,
    fall_j2_rad: f64,
    fall_j4_rad: f64,
    cycles: u64,
    missed_replies: u64,
    cycle_p50_us: f64,
    cycle_p99_us: f64,
}

pub(super) fn demo(session: &mut Session, phase_secs: f64, json: bool) -> Result<String> {
    let Some(sim) = session.sim.as_ref() else {
        bail!("demo drives a simulated arm: add --sim");
    };
    use openarm_can::{TELEOP_KD as KD, TELEOP_KP as KP};
    let model = sim.arm().model().clone();
    let hold = JointVector::from_row_slice(&[0.2, 0.6, 0.1, 1.2, 0.2, 0.1, 0.3]);
    sim.arm().set_joint_positions(&hold, -0.3);
    sim.arm().set_operator(None::<ScriptedOperator>);
    session.arm.enable_all()?;
    session.arm.refresh_all()?;
    let cycles = (phase_secs * 1000.0) as u64;
    let mut ticker = Ticker::new(1000.0);
    let mut durations = Vec::new();
    let mut missed = 0u64;
    let measured =
        |arm: &Arm<Box<dyn CanBus>>| JointVector::from_fn(|i, _| arm.state(i).map_or(0.0, |s| s.position_rad));
    let mut run = |arm: &mut Arm<Box<dyn CanBus>>, target: &dyn Fn(f64) -> (JointVector, JointVector)| -> Result<f64> {
        let mut worst = 0.0f64;
        for k in 0..cycles {
            let t = k as f64 * 1e-3;
            let (q_ref, qd_ref) = target(t);
            let g = model.gravity_torques(&measured(arm));
            let cmds: Vec<MitCommand> = (0..8)
                .map(|i| MitCommand {
                    position_rad: if i < JOINT_COUNT { q_ref[i] } else { -0.3 },
                    velocity_rad_s: if i < JOINT_COUNT { qd_ref[i] } else { 0.0 },
                    kp: KP[i],
                    kd: KD[i],
                    torque_ff_nm: if i < JOINT_COUNT { g[i] } else { 0.0 },
                })
                .collect();
            let start = Instant::now();
            let report = arm.mit_all(&cmds)?;
            durations.push(start.elapsed());
            missed += report.missing.len() as u64;
            if let Some(&(i, status)) = report.faults.first() {
                bail!("motor {} reports {status}", i + 1);
            }
            if k > cycles / 4 {
                worst = worst.max((measured(arm) - q_ref).abs().max());
            }
            ticker.wait();
        }
        Ok(worst)
    };
    let hold_err = run(&mut session.arm, &|_| (hold, JointVector::zeros()))?;
    let w = 2.0 * std::f64::consts::PI * 0.5;
    let track_err = run(&mut session.arm, &|t| {
        (
            hold + JointVector::repeat(0.2 * (w * t).sin()),
            JointVector::repeat(0.2 * w * (w * t).cos()),
        )
    })?;
    session.arm.disable_all()?;
    let before = measured(&session.arm);
    for _ in 0..cycles {
        session.arm.refresh_all()?;
        ticker.wait();
    }
    let after = measured(&session.arm);
    durations.sort();
    let pct = |p: f64| {
        durations
            .get(((durations.len() as f64 - 1.0) * p) as usize)
            .map_or(0.0, |d| d.as_secs_f64() * 1e6)
    };
    let out = DemoOut {
        hold_max_error_rad: hold_err,
        track_max_error_rad: track_err,
        fall_j2_rad: after[1] - before[1],
        fall_j4_rad: after[3] - before[3],
        cycles: durations.len() as u64,
        missed_replies: missed,
        cycle_p50_us: pct(0.5),
        cycle_p99_us: pct(0.99),
    };
    if json {
        return Ok(serde_json::to_string_pretty(&out)?);
    }
    Ok(format!(
        "simulated {} {} arm at 1 kHz, teleop gains + gravity feed-forward\n  hold:  max error {:.4} rad\n  track: max error {:.4} rad (0.2 rad, 0.5 Hz on every joint)\n  disabled: J2 moved {:+.3} rad, J4 {:+.3} rad under gravity\n  {} cycles, {} missed replies, cycle (8 commands + 8 replies) p50 {:.0} us, p99 {:.0} us",
        model.version,
        model.side,
        out.hold_max_error_rad,
        out.track_max_error_rad,
        out.fall_j2_rad,
        out.fall_j4_rad,
        out.cycles,
        out.missed_replies,
        out.cycle_p50_us,
        out.cycle_p99_us
    ))
}
