//! The HAL's control period with the simulated crane allocates nothing: a counting global
//! allocator around what `hal::process` runs every period (the controller's cycle, the plant's
//! step, its load-cell samples and the messages made of them), over a planned move and a
//! catch-up step after a stall.

use cbrc_hal::control::Controller;
use cbrc_hal::lifecycle::Event;
use cbrc_hal::process::control_params;
use cbrc_hal::sim_backend::SimBackend;
use cbrc_model::config::CraneConfig;
use cbrc_shm_schema::{HalState, Knot, Trajectory};
use cbrc_tests::{allocations, assert_counting, ThreadCounting};

#[global_allocator]
static GLOBAL: ThreadCounting = ThreadCounting;

#[test]
fn sim_control_period_does_not_allocate() {
    let cfg = CraneConfig::prototype();
    let period_s = 1e-3;
    let period_ns = 1_000_000u64;
    let params = control_params(&cfg, period_s).unwrap();
    let mut sim = SimBackend::new(&cfg, [0.0, 0.0], period_s, 1).unwrap();
    let mut ctl = Controller::new(params, sim.steps());
    ctl.command(Event::Reset).unwrap();
    let a0 = ctl.commanded();
    let (x0, y0) = (a0[0].alpha_rad, a0[1].alpha_rad);
    // A move of 1 rad on each drum in 2 s (set up before the loop, as the process does).
    let mut t = Box::new(Trajectory { plan_id: 1, n_knots: 3, ..Default::default() });
    t.knots[0] = Knot { t_s: 0.0, alpha_rad: [x0, y0], ..Default::default() };
    t.knots[1] = Knot { t_s: 1.0, alpha_rad: [x0 + 0.5, y0 + 0.5], dalpha_rad_s: [1.0, 1.0], ..Default::default() };
    t.knots[2] = Knot { t_s: 2.0, alpha_rad: [x0 + 1.0, y0 + 1.0], ..Default::default() };
    ctl.load_trajectory(&t, 0).unwrap();

    assert_counting();
    let before = allocations();
    let (mut samples, mut moving, mut checksum) = (0u64, 0u64, 0.0f64);
    for k in 1..=4000u64 {
        let now = k * period_ns;
        let targets = ctl.cycle(now);
        sim.step(period_s, targets).unwrap();
        for s in sim.samples() {
            samples += 1;
            checksum += SimBackend::tension_msg(s, now, samples, now).tension_n;
        }
        checksum += sim.truth_msg(now, k).t_ns as f64 * 0.0;
        moving += u64::from(ctl.state() == HalState::Moving);
    }
    // After a stall of more than a second the process catches up in one 50 ms step.
    sim.step(0.05, sim.steps()).unwrap();
    samples += sim.samples().len() as u64;
    let allocations = allocations() - before;
    eprintln!("4000 periods ({moving} moving), {samples} load-cell samples, {allocations} allocations");
    assert!(checksum.is_finite());
    // The loop did what the HAL does: moved, and produced samples, including the catch-up's.
    assert!(moving >= 1900, "the controller moved for {moving} periods");
    assert!(samples >= 2 * 320, "{samples} samples");
    assert_eq!(allocations, 0, "the control period allocated");
}
