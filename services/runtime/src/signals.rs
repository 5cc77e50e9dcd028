//! Who owns SIGINT and SIGTERM: this module, through `ctrlc`, once per process.
//!
//! iceoryx2's own handler is disabled on every node and WaitSet we create (it would swallow
//! SIGTERM while the process waits outside iceoryx2 calls); the wait loop polls the flag set
//! here at least once per deadline tick, so a signal stops a service within one tick.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Once, OnceLock};

static SHUTDOWN: AtomicBool = AtomicBool::new(false);
static INSTALL: Once = Once::new();
static INSTALLED: AtomicBool = AtomicBool::new(false);
static HOOK: OnceLock<fn()> = OnceLock::new();

/// Installs the SIGINT/SIGTERM handler (idempotent). Returns an error text if another handler
/// was installed by someone else first.
pub fn install() -> Result<(), String> {
    let mut result = Ok(());
    INSTALL.call_once(|| {
        result = ctrlc::set_handler(|| {
            SHUTDOWN.store(true, Ordering::SeqCst);
            if let Some(hook) = HOOK.get() {
                hook();
            }
        })
        .map_err(|e| format!("cannot install the SIGINT/SIGTERM handler: {e}"));
        // A write past `ulimit -f` then fails with EFBIG, an error the output rules clean up
        // after, instead of SIGXFSZ killing the process with its temporaries left behind.
        // SAFETY: setting a signal's disposition to SIG_IGN touches no memory of ours.
        unsafe {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
        }
        INSTALLED.store(result.is_ok(), Ordering::SeqCst);
    });
    result
}

/// True once `install` succeeded in this process.
pub fn is_installed() -> bool {
    INSTALLED.load(Ordering::SeqCst)
}

/// Also runs `hook` on SIGINT/SIGTERM, after the flag is set (the CLI removes its temporary
/// output files there). One hook per process; installs the handler if needed.
pub fn set_hook(hook: fn()) -> Result<(), String> {
    HOOK.set(hook)
        .map_err(|_| "a signal hook is already set".to_string())?;
    install()
}

/// True once SIGINT or SIGTERM arrived, or `request_shutdown` was called.
pub fn shutdown_requested() -> bool {
    SHUTDOWN.load(Ordering::SeqCst)
}

/// Asks the process's loops to stop, as a signal would.
pub fn request_shutdown() {
    SHUTDOWN.store(true, Ordering::SeqCst);
}
