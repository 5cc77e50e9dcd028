//! Camera and tracker as separate processes: a simulated throw becomes one trajectory of
//! track samples on the `track` channel.

use crate::harness::Sandbox;
use ipc_schema::channels::Track;
use ipc_schema::{TRACK_END, TRACK_FIRST};
use std::time::{Duration, Instant};

#[test]
fn a_simulated_throw_becomes_one_trajectory_on_the_track_channel() {
    let mut sb =
        Sandbox::new("[camera]\nspeed = 3.0\n[camera.sim]\nthrows = 1\nfirst_throw_s = 0.2\n");
    let ipc = sb.ipc("test-track");
    let track = ipc.inbox::<Track>().expect("track inbox");
    for service in ["tracker", "camera"] {
        let mut cmd = sb.evcatch();
        cmd.args(["service", service, "--config"]).arg(&sb.config);
        sb.spawn(cmd);
    }
    let mut samples = vec![];
    let start = Instant::now();
    while !samples
        .iter()
        .any(|s: &ipc_schema::TrackSample| s.flags & TRACK_END != 0)
        && start.elapsed() < Duration::from_secs(30)
    {
        track.drain(|s| samples.push(s)).expect("receive");
        std::thread::sleep(Duration::from_millis(2));
    }
    drop(track);
    drop(ipc);
    assert!(samples.len() > 20, "{} samples", samples.len());
    assert!(
        samples.iter().all(|s| s.trajectory_id == 1),
        "one trajectory"
    );
    assert!(samples[0].flags & TRACK_FIRST != 0 && samples[0].dt_us == 0);
    let end = samples.last().expect("samples");
    assert!(
        end.flags & TRACK_END != 0 && end.x_px >= 290.0,
        "ends at the interception column: {end:?}"
    );
    assert!(
        samples
            .windows(2)
            .all(|w| w[1].sequence == w[0].sequence + 1 && w[1].t_us >= w[0].t_us)
    );
    assert!(
        samples
            .iter()
            .all(|s| s.sampling == ipc_schema::Sampling::Events as u8)
    );
    sb.finish();
}
