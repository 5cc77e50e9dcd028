//! The supervisor's control service: iceoryx2 request-response, a `ControlRequest` in, a UTF-8
//! JSON document out (`evcatch ctl status | restart SERVICE | stop | swap`).

use crate::ipc::{Ipc, IpcError, Svc};
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use ipc_schema::ControlRequest;
use ipc_schema::channels::service_name;
use std::time::{Duration, Instant};

/// Name of the control service inside a deployment.
pub const CONTROL: &str = "control";

/// Largest response, bytes.
const MAX_RESPONSE: usize = 64 * 1024;

type Factory = iceoryx2::service::port_factory::request_response::PortFactory<
    Svc,
    ControlRequest,
    (),
    [u8],
    (),
>;

fn factory(ipc: &Ipc) -> Result<(String, Factory), IpcError> {
    let full = service_name(ipc.instance(), CONTROL);
    let err = |what: String| IpcError::Channel {
        channel: full.clone(),
        what,
    };
    let sn = ServiceName::new(&full).map_err(|e| err(format!("bad name: {e:?}")))?;
    let f = ipc
        .node()
        .service_builder(&sn)
        .request_response::<ControlRequest, [u8]>()
        .max_clients(8)
        .max_servers(1)
        .open_or_create()
        .map_err(|e| err(format!("{e:?}")))?;
    Ok((full, f))
}

/// The supervisor's end.
pub struct ControlServer {
    server: Server<Svc, ControlRequest, (), [u8], ()>,
    name: String,
    _factory: Factory,
}

impl std::fmt::Debug for ControlServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlServer")
            .field("name", &self.name)
            .finish()
    }
}

impl ControlServer {
    /// Creates the deployment's control service (one server).
    pub fn new(ipc: &Ipc) -> Result<Self, IpcError> {
        let (name, f) = factory(ipc)?;
        let server = f
            .server_builder()
            .initial_max_slice_len(MAX_RESPONSE)
            .create()
            .map_err(|e| IpcError::Channel {
                channel: name.clone(),
                what: format!("server: {e:?}"),
            })?;
        Ok(ControlServer {
            server,
            name,
            _factory: f,
        })
    }

    /// Answers every pending request with `handle`'s JSON.
    pub fn serve(
        &self,
        mut handle: impl FnMut(&ControlRequest) -> String,
    ) -> Result<usize, IpcError> {
        let mut n = 0;
        let err = |what: String| IpcError::Channel {
            channel: self.name.clone(),
            what,
        };
        while let Some(active) = self
            .server
            .receive()
            .map_err(|e| err(format!("receive: {e:?}")))?
        {
            let text = handle(&active);
            let bytes = text.as_bytes();
            let len = bytes.len().min(MAX_RESPONSE);
            let response = active
                .loan_slice_uninit(len)
                .map_err(|e| err(format!("loan: {e:?}")))?;
            let response = response.write_from_slice(&bytes[..len]);
            response.send().map_err(|e| err(format!("send: {e:?}")))?;
            n += 1;
        }
        Ok(n)
    }
}

/// A client (the `evcatch ctl` CLI).
pub struct ControlClient {
    client: Client<Svc, ControlRequest, (), [u8], ()>,
    name: String,
    _factory: Factory,
}

impl std::fmt::Debug for ControlClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlClient")
            .field("name", &self.name)
            .finish()
    }
}

impl ControlClient {
    /// Opens the deployment's control service.
    pub fn new(ipc: &Ipc) -> Result<Self, IpcError> {
        let (name, f) = factory(ipc)?;
        let client = f.client_builder().create().map_err(|e| IpcError::Channel {
            channel: name.clone(),
            what: format!("client: {e:?}"),
        })?;
        Ok(ControlClient {
            client,
            name,
            _factory: f,
        })
    }

    /// Sends `request` and waits up to `timeout` for the JSON answer.
    pub fn call(&self, request: ControlRequest, timeout: Duration) -> Result<String, IpcError> {
        let err = |what: String| IpcError::Channel {
            channel: self.name.clone(),
            what,
        };
        let deadline = Instant::now() + timeout;
        // The server may not be connected yet right after start: retry until the deadline. A
        // request sent while no server is connected reaches nobody and is never answered (a
        // `ctl` started with `run` used to wait out its whole timeout), so it is sent again.
        let pending = loop {
            match self.client.send_copy(request) {
                Ok(p) if p.number_of_server_connections() > 0 => break p,
                Ok(_) if Instant::now() >= deadline => {
                    return Err(err(format!(
                        "no supervisor answered within {timeout:?} (is the deployment running?)"
                    )));
                }
                Ok(_) => std::thread::sleep(Duration::from_millis(5)),
                Err(e) if Instant::now() >= deadline => return Err(err(format!("send: {e:?}"))),
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        };
        loop {
            if let Some(r) = pending
                .receive()
                .map_err(|e| err(format!("receive: {e:?}")))?
            {
                return String::from_utf8(r.payload().to_vec())
                    .map_err(|_| err("response is not UTF-8".into()));
            }
            if Instant::now() >= deadline {
                return Err(err(format!(
                    "no answer within {timeout:?} (is the supervisor running?)"
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// Environment variable telling a predictor to start in standby for a hot-swap: it rebuilds
/// its state from the track history and publishes only after the hand-over order.
pub const SWAP_STANDBY_ENV: &str = "EVCATCH_SWAP_STANDBY";

/// Whether this process was started as a hot-swap standby ([`SWAP_STANDBY_ENV`] = 1).
pub fn is_swap_standby() -> bool {
    std::env::var(SWAP_STANDBY_ENV).is_ok_and(|v| v == "1")
}
/// Environment variable replacing `[predictor] model` for a swapped-in predictor.
pub const PREDICTOR_MODEL_ENV: &str = "EVCATCH_PREDICTOR_MODEL";
