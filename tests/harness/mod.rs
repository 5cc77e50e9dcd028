//! Test sandbox: an isolated iceoryx2 domain per test, child processes that are always reaped,
//! and a final check that nothing is left in /dev/shm or on disk.
//!
//! Each sandbox has its own iceoryx2 prefix (the /dev/shm file prefix), its own iceoryx2 root
//! folder under a fresh temporary directory, and its own deployment instance, so tests run in
//! parallel without seeing each other and never touch /tmp/iceoryx2.

pub mod cases;

use evcatch_runtime::{ConfigFile, DeploymentConfig, Ipc};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

static NEXT: AtomicU32 = AtomicU32::new(0);

/// One isolated deployment for one test.
pub struct Sandbox {
    /// Temporary folder holding the config and the iceoryx2 root.
    pub dir: PathBuf,
    /// iceoryx2 prefix of every shared-memory file of this sandbox.
    pub prefix: String,
    /// Deployment instance (channel name prefix).
    pub instance: String,
    /// The deployment config file.
    pub config: PathBuf,
    children: Vec<Child>,
    /// Held for the sandbox's life: see [`ONE_AT_A_TIME`]. Dropped last (declared last).
    _turn: std::sync::MutexGuard<'static, ()>,
}

/// The cross-process tests are one binary, whose test threads would otherwise run several
/// deployments at once on a 2-core machine: processes that pace themselves by the wall clock
/// (a camera at 5× real time, a 1 kHz robot, heartbeats) then starve each other and drop data
/// a test rightly counts. Sandboxes take turns, as when each module was its own binary and ran
/// alone; tests without a sandbox still run in parallel.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// What a finished child printed.
pub struct Finished {
    /// Exit status.
    pub status: ExitStatus,
    /// Everything on stdout.
    pub stdout: String,
    /// Everything on stderr.
    pub stderr: String,
}

impl Finished {
    /// The non-empty stderr lines.
    pub fn stderr_lines(&self) -> Vec<&str> {
        self.stderr
            .lines()
            .filter(|l| !l.trim().is_empty())
            .collect()
    }

    /// Every stdout line parsed as JSON (a line that is not fails the test, naming it).
    pub fn stdout_json(&self) -> Vec<serde_json::Value> {
        self.stdout
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
            .collect()
    }
}

impl Sandbox {
    /// A sandbox whose config has the isolation keys plus `extra` TOML (other sections or keys
    /// of `[deployment]` appended after the isolation keys).
    pub fn new(extra: &str) -> Sandbox {
        // A test that failed while holding its turn poisons the lock; the next may still go.
        let turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let n = NEXT.fetch_add(1, Ordering::SeqCst);
        let pid = std::process::id();
        let dir = std::env::temp_dir().join(format!("evcatch-test-{pid}-{n}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create sandbox dir");
        let prefix = format!("evt{pid}n{n}_");
        let instance = format!("t{pid}n{n}");
        let config = dir.join("evcatch.toml");
        let text = format!(
            "[deployment]\ninstance = \"{instance}\"\niceoryx2_prefix = \"{prefix}\"\niceoryx2_root = \"{}\"\nheartbeat_ms = 20\ntick_ms = 10\n{extra}\n",
            dir.join("iox2").display()
        );
        std::fs::write(&config, text).expect("write sandbox config");
        Sandbox {
            dir,
            prefix,
            instance,
            config,
            children: vec![],
            _turn: turn,
        }
    }

    /// A command running the `evcatch` binary under test.
    pub fn evcatch(&self) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_evcatch"));
        c.env_remove("RUST_LOG")
            .env_remove(evcatch_runtime::service::GENERATION_ENV);
        c
    }

    /// Simulates `throws` throws (seed `seed`) into the sandbox file `name` (its extension
    /// the format), with `extra` arguments (`--truth`, `-c`, …), and returns its path.
    pub fn simulate(
        &mut self,
        name: &str,
        (throws, seed): (u32, u64),
        extra: &[&std::ffi::OsStr],
    ) -> PathBuf {
        let rec = self.dir.join(name);
        let mut sim = self.evcatch();
        sim.arg("simulate")
            .args(["--throws", &throws.to_string(), "--seed", &seed.to_string()])
            .arg("--out")
            .arg(&rec)
            .args(extra);
        let made = self.run(sim, Duration::from_secs(60));
        assert!(made.status.success(), "simulate: {}", made.stderr);
        rec
    }

    /// Writes another file into the sandbox and returns its path.
    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.dir.join(name);
        std::fs::write(&p, text).expect("write sandbox file");
        p
    }

    /// Starts `cmd` with piped output; the sandbox reaps it in `finish` or on drop.
    pub fn spawn(&mut self, mut cmd: Command) -> usize {
        let child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn child");
        self.children.push(child);
        self.children.len() - 1
    }

    /// The pid of child `i`.
    /// Spawns a long-running child whose output goes to `<name>.out` / `<name>.err` in the
    /// sandbox (a pipe nobody reads would fill and block it).
    pub fn spawn_logged(&mut self, mut cmd: Command, name: &str) -> usize {
        let out = std::fs::File::create(self.dir.join(format!("{name}.out"))).expect("log file");
        let err = std::fs::File::create(self.dir.join(format!("{name}.err"))).expect("log file");
        let child = cmd
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .expect("spawn child");
        self.children.push(child);
        self.children.len() - 1
    }

    /// Text a `spawn_logged` child wrote so far (`out` or `err`).
    pub fn log(&self, name: &str, stream: &str) -> String {
        std::fs::read_to_string(self.dir.join(format!("{name}.{stream}"))).unwrap_or_default()
    }

    /// Waits for a `spawn_logged` child to exit.
    pub fn wait_logged(&mut self, i: usize, timeout: Duration) -> ExitStatus {
        let start = Instant::now();
        loop {
            if let Some(s) = self.children[i].try_wait().expect("try_wait") {
                return s;
            }
            if start.elapsed() > timeout {
                let _ = self.children[i].kill();
                let _ = self.children[i].wait();
                panic!("child {i} did not exit within {timeout:?}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    pub fn pid(&self, i: usize) -> u32 {
        self.children[i].id()
    }

    /// Whether child `i` has exited (it stays to be waited for).
    pub fn has_exited(&mut self, i: usize) -> bool {
        matches!(self.children[i].try_wait(), Ok(Some(_)))
    }

    /// Sends `signal` to child `i`.
    pub fn signal(&self, i: usize, signal: libc::c_int) {
        // SAFETY: the child is unreaped (the sandbox owns it), so its pid is not recycled.
        unsafe { libc::kill(self.children[i].id() as libc::pid_t, signal) };
    }

    /// Waits for child `i` to exit (killing it after `timeout`, which fails the test) and
    /// returns what it printed.
    pub fn wait(&mut self, i: usize, timeout: Duration) -> Finished {
        let child = &mut self.children[i];
        let mut out = child.stdout.take().expect("stdout piped");
        let mut err = child.stderr.take().expect("stderr piped");
        let t_out = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out.read_to_string(&mut s);
            s
        });
        let t_err = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = err.read_to_string(&mut s);
            s
        });
        let start = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().expect("try_wait") {
                break s;
            }
            if start.elapsed() > timeout {
                let _ = child.kill();
                let _ = child.wait();
                let stderr = t_err.join().unwrap_or_default();
                panic!("child {i} did not exit within {timeout:?}; stderr:\n{stderr}");
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        Finished {
            status,
            stdout: t_out.join().unwrap_or_default(),
            stderr: t_err.join().unwrap_or_default(),
        }
    }

    /// Runs `cmd` to completion (at most `timeout`).
    pub fn run(&mut self, cmd: Command, timeout: Duration) -> Finished {
        let i = self.spawn(cmd);
        self.wait(i, timeout)
    }

    /// The parsed sandbox config.
    pub fn config_file(&self) -> (ConfigFile, DeploymentConfig) {
        let file = ConfigFile::load(&self.config).expect("sandbox config parses");
        let dep = file
            .section("deployment")
            .expect("sandbox deployment section");
        (file, dep)
    }

    /// An iceoryx2 node of the test process inside the sandbox.
    pub fn ipc(&self, role: &str) -> Ipc {
        let (file, dep) = self.config_file();
        Ipc::new(&file, &dep, role).expect("test node")
    }

    /// The iceoryx2 config of the sandbox.
    pub fn iceoryx2_config(&self) -> iceoryx2::config::Config {
        let (file, dep) = self.config_file();
        evcatch_runtime::ipc::iceoryx2_config(&file, &dep).expect("iceoryx2 config")
    }

    /// Entries of /dev/shm that belong to this sandbox.
    pub fn shm_entries(&self) -> Vec<String> {
        shm_with_prefix(&self.prefix)
    }

    /// Stops and reaps every child, cleans the domain as an operator would after a crash,
    /// then asserts that nothing of the sandbox is left in /dev/shm or under its iceoryx2 root.
    /// Every process and node of the test must be gone before this is called.
    pub fn finish(mut self) {
        self.reap_all();
        let config = self.iceoryx2_config();
        let cleanup = Ipc::cleanup_domain(&config, None);
        assert_eq!(
            cleanup.others_alive, 0,
            "a node of this sandbox is still alive"
        );
        let left = self.shm_entries();
        assert!(left.is_empty(), "left in /dev/shm: {left:?}");
        let files = files_under(&self.dir.join("iox2"));
        assert!(files.is_empty(), "left under the iceoryx2 root: {files:?}");
    }

    fn reap_all(&mut self) {
        for c in &mut self.children {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
        self.children.clear();
    }
}

impl Drop for Sandbox {
    fn drop(&mut self) {
        self.reap_all();
        // Best effort after a failed test: never leave another test's machine dirty.
        if let Ok((file, dep)) = ConfigFile::load(&self.config).and_then(|f| {
            let d: DeploymentConfig = f.section("deployment")?;
            Ok((f, d))
        }) && let Ok(config) = evcatch_runtime::ipc::iceoryx2_config(&file, &dep)
        {
            let _ = Ipc::cleanup_domain(&config, None);
        }
        for e in shm_with_prefix(&self.prefix) {
            let _ = std::fs::remove_file(Path::new("/dev/shm").join(e));
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// /dev/shm entries whose name starts with `prefix`.
pub fn shm_with_prefix(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// Every regular file below `dir` (empty folders are fine: iceoryx2 keeps its directory tree).
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = vec![];
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(files_under(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}

/// True if process `pid` exists (zombies count as existing).
pub fn process_exists(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence and permission.
    unsafe { libc::kill(pid as libc::pid_t, 0) == 0 }
}
