//! One process per service of a deployment: a second tracker or camera started by hand beside
//! a running deployment used to join it silently and publish beside the first (two trackers'
//! trajectories interleaved, two cameras' clocks fighting). Each service now holds a name in
//! Linux's abstract socket namespace for its life; a second copy finds it taken and refuses.
//!
//! An abstract socket rather than a lock file: the kernel releases it the moment the process
//! dies, SIGKILL included, so nothing is left to clean (a lock file under the iceoryx2 root
//! would outlive every killed service) and no file system is written.

use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixListener};

/// The name `role` of the deployment `instance` holds: unique per iceoryx2 prefix, so
/// deployments of other prefixes never collide. Not per root: the shared memory is named by
/// the prefix and instance alone, and one root spelled two ways (`/tmp/x/./iox/`) would
/// otherwise be two claims on the same channels.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceClaim {
    key: String,
    role: String,
    instance: String,
}

/// A held claim; dropping it (or the process ending in any way) releases it.
#[derive(Debug)]
pub struct ServiceLock {
    _socket: UnixListener,
}

impl ServiceClaim {
    /// The claim of `role` (a service name) in the deployment `instance` of the iceoryx2 domain
    /// `config` describes.
    pub fn new(config: &iceoryx2::config::Config, instance: &str, role: &str) -> Self {
        let domain = format!("{}\0{instance}\0{role}", config.global.prefix);
        // Abstract names are at most 107 bytes: a hash of the whole key keeps any root short.
        ServiceClaim {
            key: format!("evcatch/{:016x}", fnv1a(domain.as_bytes())),
            role: role.to_string(),
            instance: instance.to_string(),
        }
    }

    /// Takes the claim, or says that another process holds it.
    pub fn acquire(&self) -> Result<ServiceLock, String> {
        let addr = SocketAddr::from_abstract_name(self.key.as_bytes())
            .map_err(|e| format!("service claim {}: {e}", self.key))?;
        match UnixListener::bind_addr(&addr) {
            Ok(socket) => Ok(ServiceLock { _socket: socket }),
            Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => Err(format!(
                "a {} of deployment `{}` is already running on this machine: a second one would \
                 publish beside it (stop it first, or give this one another instance)",
                self.role, self.instance
            )),
            Err(e) => Err(format!("service claim {}: {e}", self.key)),
        }
    }
}

/// FNV-1a, 64 bit: a stable hash of the claim's key (std's hasher is seeded per process, and
/// every process must derive the same name; four lines are not worth a dependency).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(root: &str, prefix: &str) -> iceoryx2::config::Config {
        use iceoryx2::prelude::{FileName, Path, SemanticString};
        let mut c = iceoryx2::config::Config::default();
        c.global
            .set_root_path(&Path::new(root.as_bytes()).expect("path"));
        c.global.prefix = FileName::new(prefix.as_bytes()).expect("prefix");
        c
    }

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let c = config(
            "/tmp/evcatch-claim-test/",
            &format!("clm{}_", std::process::id()),
        );
        let claim = ServiceClaim::new(&c, "lab", "tracker");
        let held = claim.acquire().expect("free");
        let e = claim.acquire().expect_err("held");
        assert!(
            e.contains("a tracker of deployment `lab` is already running"),
            "{e}"
        );
        // The same prefix under another root, or spelled another way, is the same claim.
        let same = ServiceClaim::new(
            &config(
                "/tmp/./evcatch-claim-test/",
                &format!("clm{}_", std::process::id()),
            ),
            "lab",
            "tracker",
        );
        assert!(same.acquire().is_err());
        // Another role, instance or prefix is another claim.
        let other = [
            ServiceClaim::new(&c, "lab", "camera"),
            ServiceClaim::new(&c, "lab2", "tracker"),
            ServiceClaim::new(
                &config("/tmp/evcatch-claim-test/", "clmother_"),
                "lab",
                "tracker",
            ),
        ];
        let also: Vec<ServiceLock> = other.iter().map(|o| o.acquire().expect("free")).collect();
        drop(held);
        drop(also);
        claim.acquire().expect("released");
    }

    #[test]
    fn the_hash_is_fnv1a() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
