//! What the console costs per frame, and how fast it takes in messages.
//!
//! `cargo bench -p operator_ui` prints:
//! * `apply`: arm states applied per second by `Console::apply` (the UI
//!   thread's share of the 1 kHz streams, after the link's decimation);
//! * `frame <tab>`: the time of one full egui pass of the console at
//!   1280×800 (layout, widgets, plots, 3D view; no GPU), p50/p99 over 300
//!   frames, with 30 s of plot history on every arm, health, 11 recorded
//!   streams and live telemetry.
#![allow(clippy::unwrap_used, reason = "bench")]

use std::time::{Duration, Instant};

use egui_kittest::Harness;
use openarm_msgs::{
    ArmState, BusHealth, CollectorState, Header, Health, ModeState, MotorLink, StreamStats, keys::ARMS,
};
use operator_ui::model::{Console, Incoming};
use operator_ui::{ConsoleUi, Keymap, Settings, Tab};

fn arm_state(arm: &str, seq: u64, t: f64) -> ArmState {
    ArmState {
        header: Header {
            frame_id: arm.into(),
            ..Header::default()
        },
        seq,
        name: ["j1", "j2", "j3", "j4", "j5", "j6", "j7", "gripper"]
            .map(String::from)
            .to_vec(),
        position: (0..8).map(|j| 0.3 * (t + j as f64).sin()).collect(),
        velocity: (0..8).map(|j| 0.3 * (t + j as f64).cos()).collect(),
        effort: vec![0.5; 8],
        temperature_mos_c: vec![30; 8],
        temperature_rotor_c: vec![31; 8],
        status: vec![1; 8],
        received_at: vec![Default::default(); 8],
    }
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let t0 = Instant::now();
    let mut console = Console::new("bench", "tcp/127.0.0.1:7447", t0);
    console.apply(Incoming::Connected, t0);

    // Apply: 100 Hz per arm is what the link hands over; measure the ceiling.
    let n = 200_000u64;
    let states: Vec<ArmState> = (0..n)
        .map(|i| arm_state(ARMS[(i % 4) as usize], i / 4, i as f64 * 1e-3))
        .collect();
    let start = Instant::now();
    for (i, s) in states.into_iter().enumerate() {
        console.apply(
            Incoming::ArmState(Box::new(s)),
            t0 + Duration::from_micros(i as u64 * 250),
        );
    }
    let rate = n as f64 / start.elapsed().as_secs_f64();
    println!("apply: {rate:.0} arm states/s (the link forwards 400/s)");

    // A full console: history on every arm, health, collector, telemetry.
    let now = t0 + Duration::from_secs(50);
    console.apply(
        Incoming::ModeState(Box::new(ModeState {
            mode: ModeState::TELEOP,
            target_mode: ModeState::TELEOP,
            ..ModeState::default()
        })),
        now,
    );
    let bus = |arm: &str| BusHealth {
        arm: arm.into(),
        interface: "can0".into(),
        period_p50_us: 1000.0,
        period_p99_us: 1040.0,
        motors: (1..=8)
            .map(|j| MotorLink {
                name: format!("j{j}"),
                ..MotorLink::default()
            })
            .collect(),
        ..BusHealth::default()
    };
    console.apply(
        Incoming::Health(Box::new(Health {
            buses: ARMS.iter().map(|a| bus(a)).collect(),
            ..Health::default()
        })),
        now,
    );
    console.apply(
        Incoming::Collector(Box::new(CollectorState {
            phase: CollectorState::RECORDING,
            streams: (0..11)
                .map(|i| StreamStats {
                    topic: format!("openarm/bench/topic{i}"),
                    messages: 1000,
                    rate_hz: 1000.0,
                    ..StreamStats::default()
                })
                .collect(),
            ..CollectorState::default()
        })),
        now,
    );
    console.apply(
        Incoming::Telemetry(Box::new(operator_ui::synthetic::telemetry(1.0, 1))),
        now,
    );

    for tab in [Tab::Arms, Tab::Policy, Tab::Health] {
        let ui = ConsoleUi::new(
            Console::new("bench", "-", t0),
            None,
            Settings {
                tab,
                ..Settings::default()
            },
            Keymap::default(),
        );
        let mut ui = ui;
        // The full console state, moved in (Console is not Clone).
        std::mem::swap(&mut ui.console, &mut console);
        let mut h = Harness::builder()
            .with_size(egui::vec2(1280.0, 800.0))
            .build_ui_state(|ui, state: &mut ConsoleUi| state.frame(ui), ui);
        for _ in 0..20 {
            h.step();
        }
        let mut times: Vec<Duration> = (0..300)
            .map(|_| {
                let s = Instant::now();
                h.step();
                s.elapsed()
            })
            .collect();
        times.sort();
        println!(
            "frame {tab:?}: p50 {:.2} ms, p99 {:.2} ms",
            percentile(&times, 0.5).as_secs_f64() * 1e3,
            percentile(&times, 0.99).as_secs_f64() * 1e3
        );
        std::mem::swap(&mut h.state_mut().console, &mut console);
    }
}
