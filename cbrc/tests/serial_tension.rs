//! The serial path's step timing against the sim backend's, on the plant, for the demo's moves
//! (no processes: the HAL's window scheduling, the MCU's step queues and the emulator's plant
//! loop in lockstep).

use cbrc_hal::serial_backend::{timed_segments, window_segments, LEAD_NS, WINDOW_NS};
use cbrc_mcu_proto::msg::Command;
use cbrc_mcu_proto::stepper::Steppers;
use cbrc_model::config::CraneConfig;
use cbrc_model::plant::{self, Plant, Start};
use cbrc_planner::plant_eval::{plant_params, snap_to_steps};
use cbrc_planner::{CraneState, PlanMode, PlanRequest, Planner, PlannerParams};

/// The demo's sequence (as `cbrc demo` makes it).
fn sequence(cfg: &CraneConfig) -> Vec<[f64; 2]> {
    let planner = Planner::new(cfg, PlannerParams { step_ripple_factor: 1.0, ..PlannerParams::default() }).unwrap();
    let [bx, by] = planner.taut_box_for_m(PlanMode::SwingFree).unwrap().unwrap();
    let inset = |[lo, hi]: [f64; 2]| {
        let h = 0.1 * 0.5 * (hi - lo);
        [((lo + h) * 100.0).ceil() / 100.0, ((hi - h) * 100.0).floor() / 100.0]
    };
    let ([x0, x1], [y0, y1]) = (inset(bx), inset(by));
    vec![[x1, y1], [x0, y1], [x0, y0], [x1, y0], [0.0, 0.0]]
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Path {
    /// The sim backend: the plant stepped every 1 ms towards the rounded target.
    Sim,
    /// The serial backend's windows and the MCU's queues, the emulator's 1 ms plant loop.
    Serial { plant_dt_s: f64, sched: Sched },
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Sched {
    /// `window_segments`: evenly spaced steps per window.
    Windows,
    /// One segment per step at the sim backend's step times.
    Ideal,
    /// `timed_segments`.
    Timed,
}

/// One move on the plant: (min, max) tension over the move and 1 s after it.
fn run(pp: &plant::PlantParams, plan: &cbrc_planner::Plan, path: Path, seed: u64) -> (f64, f64, Vec<u64>, String) {
    let alpha = |t: f64| {
        let s = plan.trajectory.sample(t);
        [s.x.alpha_rad, s.y.alpha_rad]
    };
    run_alpha(pp, alpha, plan.duration_s, path, seed)
}

/// As [`run`] for any drum-angle trajectory `alpha(t)` of `duration_s`.
fn run_alpha(
    pp: &plant::PlantParams,
    alpha: impl Fn(f64) -> [f64; 2],
    duration_s: f64,
    path: Path,
    seed: u64,
) -> (f64, f64, Vec<u64>, String) {
    let spr = [pp.steps_per_rad(plant::Axis::X), pp.steps_per_rad(plant::Axis::Y)];
    let steps_at = |t: f64| {
        let a = alpha(t);
        [(a[0] * spr[0]).round() as i64, (a[1] * spr[1]).round() as i64]
    };
    let s0 = steps_at(0.0);
    let mut p = Plant::new(pp, seed, Start::at_rest(s0)).unwrap();
    let end_s = duration_s + 1.0;
    let mut lo = f64::INFINITY;
    let mut hi = 0.0f64;
    let mut track = |p: &Plant| {
        for &t in &p.truth().tensions_n {
            lo = lo.min(t);
            hi = hi.max(t);
        }
    };
    let mut step_ticks = Vec::new();
    let mut stats = String::new();
    match path {
        Path::Sim => {
            let dt = 1e-3;
            let n = (end_s / dt).ceil() as usize;
            for k in 1..=n {
                p.step(dt, steps_at(k as f64 * dt)).unwrap();
                track(&p);
            }
        }
        Path::Serial { plant_dt_s, sched } => {
            // Host: windows of WINDOW_NS made of 1 ms cycles, ticks = ns / 500 (an exact clock).
            let mut planned = s0;
            let mut last: [Option<u64>; 2] = [None, None];
            let tick = |ns: u64| ns / 500;
            let mut w0 = 0u64;
            let win_end = ((end_s * 1e9) as u64 / WINDOW_NS + 1) * WINDOW_NS;
            let mut segs: [Vec<(u64, cbrc_mcu_proto::msg::Segment)>; 2] = [Vec::new(), Vec::new()];
            let mut ends: [Vec<u64>; 2] = [Vec::new(), Vec::new()];
            let (mut twos, mut evens) = (0, 0);
            let mut clocks: [Option<u64>; 2] = [None, None];
            while w0 < win_end {
                let w1 = w0 + WINDOW_NS;
                let cycles: Vec<(u64, [i64; 2])> = (1..=WINDOW_NS / 1_000_000)
                    .map(|j| {
                        let ns = w0 + j * 1_000_000;
                        (tick(ns), steps_at(ns as f64 * 1e-9))
                    })
                    .collect();
                let target = steps_at(w1 as f64 * 1e-9);
                for a in 0..2 {
                    let want = target[a] - planned[a];
                    if want == 0 {
                        continue;
                    }
                    let cmds: Vec<Command> = match sched {
                        Sched::Windows => {
                            let w = window_segments(a as u8, last[a], tick(w0), tick(w1), want);
                            w.commands.into_iter().flatten().collect()
                        }
                        Sched::Timed => {
                            let cyc: Vec<(u64, i64)> = cycles.iter().map(|&(t, p)| (t, p[a])).collect();
                            let held_from = tick(w1.saturating_sub(LEAD_NS + WINDOW_NS));
                            let held = ends[a].iter().rev().take_while(|&&e| e >= held_from).count();
                            let w = timed_segments(a as u8, last[a], tick(w0), planned[a], &cyc, held + 2 < 16);
                            if w.segments == 2 {
                                twos += 1;
                            }
                            if w.even {
                                evens += 1;
                            }
                            w.commands.into_iter().flatten().collect()
                        }
                        Sched::Ideal => {
                            // Every step alone, at the time the sim backend gives it.
                            let mut v = Vec::new();
                            let mut prev = (tick(w0), planned[a]);
                            let mut l = last[a];
                            for &(tk, tg) in &cycles {
                                let d = tg[a] - prev.1;
                                for i in 0..d.abs() {
                                    let t = prev.0 + (2 * i as u64 + 1) * (tk - prev.0) / (2 * d.unsigned_abs());
                                    let base = match l {
                                        Some(x) => x,
                                        None => {
                                            v.push(Command::SetStepClock {
                                                axis: a as u8,
                                                clock_ticks: (t - 1000) as u32,
                                            });
                                            t - 1000
                                        }
                                    };
                                    v.push(Command::QueueStep(cbrc_mcu_proto::msg::Segment {
                                        axis: a as u8,
                                        dir_positive: d > 0,
                                        interval_ticks: (t - base).max(200) as u32,
                                        count: 1,
                                        add_ticks: 0,
                                    }));
                                    l = Some(base + (t - base).max(200));
                                }
                                prev = (tk, tg[a]);
                            }
                            v
                        }
                    };
                    let mut t = last[a].unwrap_or(0);
                    for c in cmds {
                        match c {
                            Command::SetStepClock { clock_ticks, .. } => {
                                t = clock_ticks as u64;
                                if clocks[a].is_none() {
                                    clocks[a] = Some(clock_ticks as u64);
                                } else {
                                    // A new step clock on an idle axis: a fresh segment chain.
                                    segs[a].push((
                                        tick(w1.saturating_sub(LEAD_NS)),
                                        cbrc_mcu_proto::msg::Segment {
                                            axis: 99,
                                            dir_positive: true,
                                            interval_ticks: clock_ticks,
                                            count: 0,
                                            add_ticks: 0,
                                        },
                                    ));
                                }
                            }
                            Command::QueueStep(s) => {
                                t += cbrc_mcu_proto::stepper::step_offsets(&s).last().unwrap();
                                ends[a].push(t);
                                planned[a] += if s.dir_positive { s.count as i64 } else { -(s.count as i64) };
                                segs[a].push((tick(w1.saturating_sub(LEAD_NS)), s));
                            }
                            _ => {}
                        }
                    }
                    last[a] = Some(t);
                }
                w0 = w1;
            }
            let mut st = Steppers::default();
            let mut pos0 = [0i64; 2];
            let mut max_queued = 0;
            let mut full = 0u64;
            // Feed the MCU each segment when the host sends it (a lead before its window).
            let mut next = [0usize; 2];
            for (a, c) in clocks.iter().enumerate() {
                if let Some(c) = c {
                    st.set_step_clock(a as u8, *c).unwrap();
                }
            }
            let n = (end_s / plant_dt_s).ceil() as usize;
            for k in 0..n {
                let now = ((k as f64 * plant_dt_s) * 2e6) as u64;
                for a in 0..2 {
                    while next[a] < segs[a].len() && segs[a][next[a]].0 <= now {
                        if st.axes[a].free() == 0 {
                            full += 1;
                            break;
                        }
                        let s = segs[a][next[a]].1;
                        if s.axis == 99 {
                            assert!(!st.axes[a].moving() && st.axes[a].queued() == 0);
                            st.set_step_clock(a as u8, s.interval_ticks as u64).unwrap();
                        } else {
                            st.advance_to(now, |a, t, _| {
                                if a == 0 {
                                    step_ticks.push(t)
                                }
                            });
                            let r = st.push(s, now).unwrap();
                            assert_eq!(r.start_delay_ticks, 0);
                        }
                        next[a] += 1;
                    }
                }
                st.advance_to(now, |a, t, _| {
                    if a == 0 {
                        step_ticks.push(t)
                    }
                });
                max_queued = max_queued.max(st.axes[0].queued()).max(st.axes[1].queued());
                let pos = [st.axes[0].position() as i64, st.axes[1].position() as i64];
                if k == 0 {
                    pos0 = pos;
                }
                p.step(plant_dt_s, [s0[0] + pos[0] - pos0[0], s0[1] + pos[1] - pos0[1]]).unwrap();
                track(&p);
            }
            stats =
                format!("two-segment windows {twos}, even {evens}, max queued {max_queued}, queue-full waits {full}");
        }
    }
    (lo, hi, step_ticks, stats)
}

fn plans() -> (plant::PlantParams, Vec<cbrc_planner::Plan>) {
    let cfg = CraneConfig::prototype();
    let planner = Planner::new(&cfg, PlannerParams::from_config(&cfg).unwrap()).unwrap();
    let pp = plant_params(&cfg).unwrap();
    let mut from = [0.0, 0.0];
    let mut out = Vec::new();
    for goal in sequence(&cfg) {
        let start = snap_to_steps(&pp, &CraneState::at_rest(planner.model(), from[0], from[1]).unwrap());
        out.push(planner.plan(&PlanRequest { start, goal_m: goal, mode: PlanMode::SwingFree }).unwrap());
        from = goal;
    }
    (pp, out)
}

/// The serial backend's steps, through the MCU's queues and the emulator's plant loop, ring the
/// cables as the sim backend's do on the demo's moves. Evenly spaced steps per 10 ms window
/// (before the fix) rang them to 0.19–1.08 N where the sim backend keeps 1.25–1.57 N.
#[test]
fn serial_steps_ring_the_cables_as_the_sim_backend() {
    let (pp, plans) = plans();
    for (i, plan) in plans.iter().enumerate() {
        let (sim_lo, sim_hi, _, _) = run(&pp, plan, Path::Sim, 1);
        let (lo, hi, _, stats) = run(&pp, plan, Path::Serial { plant_dt_s: 1e-3, sched: Sched::Timed }, 1);
        println!("move {}: sim {sim_lo:.3}..{sim_hi:.3} N, serial {lo:.3}..{hi:.3} N; {stats}", i + 1);
        assert!(
            lo >= sim_lo - 0.15 && hi <= sim_hi + 0.3,
            "move {}: serial {lo}..{hi} N, sim {sim_lo}..{sim_hi} N",
            i + 1
        );
        assert!(stats.contains("queue-full waits 0") && !stats.contains("max queued 16"), "{stats}");
    }
}

#[test]
#[ignore = "diagnostic: prints the tensions of each path"]
fn serial_tension_report() {
    let (pp, plans) = plans();
    for (i, plan) in plans.iter().enumerate() {
        let (_, _, ideal, _) = run(&pp, plan, Path::Serial { plant_dt_s: 1e-3, sched: Sched::Ideal }, 1);
        for path in [
            Path::Sim,
            Path::Serial { plant_dt_s: 1e-3, sched: Sched::Windows },
            Path::Serial { plant_dt_s: 1e-3, sched: Sched::Ideal },
            Path::Serial { plant_dt_s: 1e-3, sched: Sched::Timed },
        ] {
            let (lo, hi, ticks, stats) = run(&pp, plan, path, 1);
            let timing = if ticks.len() == ideal.len() && !ticks.is_empty() {
                let d: Vec<f64> = ticks.iter().zip(&ideal).map(|(&a, &b)| (a as f64 - b as f64) * 0.5).collect();
                let max = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
                format!("x steps {}: off the sim's times max {max:.0} us rms {rms:.0} us", d.len())
            } else {
                format!("x steps {} (sim {})", ticks.len(), ideal.len())
            };
            println!("move {} {path:?}: min {lo:.3} N max {hi:.3} N; {timing}; {stats}", i + 1);
        }
    }
}

/// The plans of a recorded log (`cbrc log export LOG --topic planner/trajectory`, the CSV in
/// `CBRC_TRAJ_CSV`) on each path.
#[test]
#[ignore = "diagnostic: needs CBRC_TRAJ_CSV"]
fn serial_tension_recorded() {
    let Some(path) = std::env::var_os("CBRC_TRAJ_CSV") else { return };
    let text = std::fs::read_to_string(path).unwrap();
    let mut plans: Vec<(u64, Vec<cbrc_shm_schema::Knot>)> = Vec::new();
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let id = v[2] as u64;
        if plans.last().is_none_or(|p| p.0 != id) {
            plans.push((id, Vec::new()));
        }
        plans.last_mut().unwrap().1.push(cbrc_shm_schema::Knot {
            t_s: v[5],
            alpha_rad: [v[6], v[7]],
            dalpha_rad_s: [v[8], v[9]],
            ddalpha_rad_s2: [v[10], v[11]],
        });
    }
    let pp = plant_params(&CraneConfig::prototype()).unwrap();
    for (id, knots) in plans {
        let mut traj = cbrc_shm_schema::Trajectory { n_knots: knots.len() as u64, ..Default::default() };
        traj.knots[..knots.len()].copy_from_slice(&knots);
        let duration = knots.last().unwrap().t_s;
        let alpha = |t: f64| {
            let (s, _) = cbrc_hal::interp::Interpolator::default().sample(&traj, t);
            [s[0].alpha_rad, s[1].alpha_rad]
        };
        for path in [
            Path::Sim,
            Path::Serial { plant_dt_s: 1e-3, sched: Sched::Windows },
            Path::Serial { plant_dt_s: 1e-3, sched: Sched::Timed },
        ] {
            for seed in [1, 2] {
                let (lo, hi, _, stats) = run_alpha(&pp, alpha, duration, path, seed);
                println!("plan {id} seed {seed} {path:?}: min {lo:.3} N max {hi:.3} N; {stats}");
            }
        }
    }
}
