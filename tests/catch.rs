//! The whole chain as five processes: simulated throws are tracked, predicted, planned and
//! caught by the simulated Panda, and the referee publishes one outcome per throw.

use crate::harness::Sandbox;
use ipc_schema::channels::{Commands, Outcomes, RobotStates};
use ipc_schema::{CommandKind, Outcome, RobotCommand};
use std::time::{Duration, Instant};

#[test]
fn two_simulated_throws_are_planned_moved_for_and_judged() {
    let mut sb = Sandbox::new(
        "[camera.sim]\nthrows = 2\nfirst_throw_s = 0.3\nseed = 11\n[planner]\nstrategy = \"closed-loop\"\n[franka]\nstate_every_ticks = 10\n",
    );
    let ipc = sb.ipc("test-catch");
    let outcomes = ipc.inbox::<Outcomes>().expect("outcomes inbox");
    let commands = ipc.inbox::<Commands>().expect("commands inbox");
    let states = ipc.inbox::<RobotStates>().expect("states inbox");
    for service in ["franka", "planner", "predictor", "tracker", "camera"] {
        let mut cmd = sb.evcatch();
        cmd.args(["service", service, "--config"]).arg(&sb.config);
        sb.spawn(cmd);
    }
    let (mut judged, mut sent, mut heights): (Vec<Outcome>, Vec<RobotCommand>, Vec<f64>) =
        (vec![], vec![], vec![]);
    let start = Instant::now();
    while judged.len() < 2 && start.elapsed() < Duration::from_secs(40) {
        outcomes.drain(|o| judged.push(o)).expect("outcomes");
        commands.drain(|c| sent.push(c)).expect("commands");
        states
            .drain(|s| heights.push(s.gripper_z_m))
            .expect("states");
        std::thread::sleep(Duration::from_millis(5));
    }
    drop((outcomes, commands, states));
    drop(ipc);
    assert_eq!(judged.len(), 2, "one outcome per throw: {judged:?}");
    assert_eq!(
        judged.iter().map(|o| o.throw_id).collect::<Vec<_>>(),
        vec![0, 1]
    );
    for o in &judged {
        assert!(
            o.error_z_m.is_finite() && (o.gripper_z_m - o.ball_z_m - o.error_z_m).abs() < 1e-9,
            "{o:?}"
        );
        assert!((0.0..=0.7).contains(&o.ball_z_m));
    }
    assert!(
        judged.iter().any(|o| o.hit == 1),
        "closed-loop with the physics predictor catches at least one of two: {judged:?}"
    );
    // Both throws got a Move; re-targets follow.
    let moves: Vec<u32> = sent
        .iter()
        .filter(|c| c.kind == CommandKind::Move as u8)
        .map(|c| c.trajectory_id)
        .collect();
    assert!(moves.len() >= 2, "moves for two trajectories: {moves:?}");
    assert!(
        sent.iter()
            .all(|c| c.target_z_m.is_finite() && (0.0..=0.7).contains(&c.target_z_m))
    );
    // The gripper really moved (state stream), within its range.
    let (lo, hi) = heights
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), h| (a.min(*h), b.max(*h)));
    assert!(
        hi - lo > 0.01 && lo >= 0.0 && hi <= 0.65,
        "gripper heights {lo}..{hi}"
    );
    sb.finish();
}
