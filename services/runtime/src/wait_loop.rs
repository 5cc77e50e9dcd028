//! The standard wait loop: sleep in a WaitSet (or spin) until input, a heartbeat, or shutdown.

use crate::config::WaitMode;
use crate::ipc::Svc;
use crate::signals::shutdown_requested;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use std::time::Duration;

/// What the loop body wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep waiting for input.
    Continue,
    /// Leave the loop (the service finished its job).
    Stop,
}

/// Why the wait loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopExit {
    /// SIGINT/SIGTERM (or `request_shutdown`).
    Shutdown,
    /// The body returned `Flow::Stop`.
    Finished,
}

/// Runs `body` after every wake-up until shutdown or `Flow::Stop`.
///
/// `listeners` are the inputs' listeners. In `Waitset` mode the thread sleeps until one of them
/// is notified, or at most `tick` (so heartbeats and the shutdown flag are seen in time); in
/// `BusyPoll` mode it never sleeps and calls `body` continuously. `body` must drain its inboxes
/// (a wake-up can stand for several samples) and beat the heartbeat when due.
pub fn run<E: From<String>>(
    listeners: &[Option<&Listener<Svc>>],
    mode: WaitMode,
    tick: Duration,
    mut body: impl FnMut() -> Result<Flow, E>,
) -> Result<LoopExit, E> {
    if body()? == Flow::Stop {
        return Ok(LoopExit::Finished);
    }
    let listeners: Vec<&Listener<Svc>> = listeners.iter().flatten().copied().collect();
    match mode {
        WaitMode::BusyPoll => loop {
            // Busy-polling readers have no listeners (see `Ipc::inbox_for`): no syscall here.
            if shutdown_requested() {
                return Ok(LoopExit::Shutdown);
            }
            if body()? == Flow::Stop {
                return Ok(LoopExit::Finished);
            }
            std::hint::spin_loop();
        },
        WaitMode::Waitset if listeners.is_empty() => loop {
            // A source with no inputs (the camera) paces itself; wake at the tick for heartbeats.
            if shutdown_requested() {
                return Ok(LoopExit::Shutdown);
            }
            std::thread::sleep(tick);
            if body()? == Flow::Stop {
                return Ok(LoopExit::Finished);
            }
        },
        WaitMode::Waitset => {
            let waitset = WaitSetBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<Svc>()
                .map_err(|e| E::from(format!("cannot create WaitSet: {e:?}")))?;
            let mut guards = Vec::with_capacity(listeners.len());
            for l in &listeners {
                guards.push(
                    waitset.attach_notification(*l).map_err(|e| {
                        E::from(format!("cannot attach listener to WaitSet: {e:?}"))
                    })?,
                );
            }
            loop {
                if shutdown_requested() {
                    return Ok(LoopExit::Shutdown);
                }
                waitset
                    .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, tick)
                    .map_err(|e| E::from(format!("WaitSet wait failed: {e:?}")))?;
                for l in &listeners {
                    let _ = l.try_wait(|_| {});
                }
                if body()? == Flow::Stop {
                    return Ok(LoopExit::Finished);
                }
            }
        }
    }
}
