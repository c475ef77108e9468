//! Motion on the real backend is sent in bounded segments, against the simulated devices over
//! TCP: a move whose segments are no longer refreshed (a dead daemon) stops within the segment
//! bound; a refreshed one reaches its target; a zero-speed request is a stop, never a setpoint
//! the drive refuses.

mod modbus_common;

use std::time::{Duration, Instant};

use biax_modbus::real::{RealBuses, RealRig, real_rig};
use biax_modbus::sim_device::SimDevices;
use biax_rig::limits::Limits;
use biax_rig::segments;
use biax_rig::{AxisCommand, AxisState, Clock, PlateCommand, PlateId, Rig};
use modbus_common::*;

async fn rig_on_sim_devices() -> (RealRig, SimDevices, RealBuses) {
    let devices = devices("generic_positioning.toml");
    let (addr, _) = serve(&devices).await;
    let rig = valid_rig(&real_rig_toml(
        &tcp_link("sim", addr),
        ["sim"; 4],
        "sim",
        "generic_positioning",
        2000,
    ));
    let (rig, buses) = real_rig(rig, Clock::real()).await.unwrap();
    (rig, devices, buses)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_move_that_is_no_longer_refreshed_stops_within_the_segment_bound() {
    let (mut rig, devices, _buses) = rig_on_sim_devices().await;
    let home = rig.description().home_positions_m();
    let plate = PlateId::XMinus;
    let i = plate.index();
    let target_m = home[i] + 4e-3;
    rig.sample().await.unwrap();
    rig.apply(&[PlateCommand {
        plate,
        command: AxisCommand::MoveTo {
            position_m: target_m,
            velocity_m_per_s: 0.002,
            acceleration_m_per_s2: 0.01,
        },
    }])
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    // The control loop: sample (which refreshes the segments) until 1.5 mm in, at cruise.
    let t0 = Instant::now();
    loop {
        let s = rig.sample().await.unwrap_or_else(|e| panic!("{e}"));
        if s.axis(plate).position_m >= home[i] + 1.5e-3 {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "{:?}",
            s.axis(plate)
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // The loop dies here: nothing refreshes the drive's target any more.
    let before = devices.positions_m()[i];
    let mut last = before;
    let after = loop {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let p = devices.positions_m()[i];
        if p == last {
            break p;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "still moving at {p}"
        );
        last = p;
    };
    let lim = Limits::from_rig(rig.description());
    let bound_m = segments::run_on_bound_m(lim.plate(plate));
    // The plate moves on between the position read here and the last segment sent.
    let tolerance_m = 50e-6;
    assert!(
        after - before <= bound_m + tolerance_m,
        "ran on {:.4} mm after the last refresh (bound {:.4} mm): {before} → {after}",
        (after - before) * 1e3,
        bound_m * 1e3
    );
    assert!(after < target_m - 1e-3, "reached the target: {after}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refreshed_move_reaches_its_target_exactly() {
    let (mut rig, _devices, _buses) = rig_on_sim_devices().await;
    let home = rig.description().home_positions_m();
    let target_m = home[1] - 2e-3;
    rig.sample().await.unwrap();
    rig.apply(&[PlateCommand {
        plate: PlateId::XPlus,
        command: AxisCommand::MoveTo {
            position_m: target_m,
            velocity_m_per_s: 0.002,
            acceleration_m_per_s2: 0.01,
        },
    }])
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let t0 = Instant::now();
    // The slowest readback speed in the middle of the move, where the plate cruises: a figure
    // of smoothness for people (a late refresh on a loaded machine would show as a dip), not
    // asserted, as it depends on the machine's timing.
    let mut slowest_cruise_m_per_s = f64::INFINITY;
    loop {
        let s = rig.sample().await.unwrap_or_else(|e| panic!("{e}"));
        let a = s.axis(PlateId::XPlus);
        if a.state == AxisState::Idle && (a.position_m - target_m).abs() < 1e-6 {
            break;
        }
        let gone_m = home[1] - a.position_m;
        if (0.5e-3..1.5e-3).contains(&gone_m) {
            slowest_cruise_m_per_s = slowest_cruise_m_per_s.min(a.velocity_m_per_s.abs());
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "{a:?}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    eprintln!(
        "slowest readback speed while cruising: {:.4} mm/s (commanded 2 mm/s)",
        slowest_cruise_m_per_s * 1e3
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_zero_speed_velocity_command_is_a_stop_not_a_refused_setpoint() {
    let (mut rig, _devices, _buses) = rig_on_sim_devices().await;
    rig.sample().await.unwrap();
    for velocity_m_per_s in [0.0, 1e-9] {
        let commands: Vec<PlateCommand> = PlateId::ALL
            .map(|plate| PlateCommand {
                plate,
                command: AxisCommand::Velocity {
                    velocity_m_per_s,
                    duration_s: 0.05,
                    acceleration_m_per_s2: 0.01,
                },
            })
            .to_vec();
        rig.apply(&commands).await.unwrap_or_else(|e| {
            panic!("a velocity command of {velocity_m_per_s} m/s was refused: {e}")
        });
        let s = rig.sample().await.unwrap_or_else(|e| panic!("{e}"));
        for a in s.axes {
            assert!(
                !matches!(a.state, AxisState::Fault { .. }),
                "{velocity_m_per_s} m/s: {a:?}"
            );
        }
    }
}
