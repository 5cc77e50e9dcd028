//! USB event cameras (`[camera] source = "usb:…"`), behind the cargo feature `usb`, through
//! the `neuromorphic-drivers` crate (MIT; Prophesee EVK3 HD/EVK4, iniVation DVXplorer and
//! DAVIS 346, CenturyArks VGA over libusb, vendored). No camera was attached while this was
//! written: the selector, the configuration check and the build are tested; reading a device
//! is not.
//!
//! `usb:` (or `usb:any`) takes the first camera found, `usb:TYPE` the first of that type
//! (`prophesee_evk4`, …), `usb:TYPE:SERIAL` that very camera. A device's timestamps start at 0
//! when it is opened, so each opening is placed at CLOCK_MONOTONIC (µs): data time keeps
//! increasing across an unplug and replug, and the gap ends any trajectory, as for a lost
//! network stream.

/// Camera types `usb:TYPE` accepts (neuromorphic-drivers' module names of its USB devices).
pub const TYPES: [&str; 5] = [
    "prophesee_evk4",
    "prophesee_evk3_hd",
    "inivation_dvxplorer",
    "inivation_davis346",
    "centuryarks_vga",
];

/// Which camera `usb:…` names.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct UsbSelector {
    /// A type from `TYPES`, or any.
    pub kind: Option<String>,
    /// A serial number, or any.
    pub serial: Option<String>,
}

impl UsbSelector {
    /// Parses what follows `usb:`.
    pub fn parse(rest: &str) -> Result<Self, String> {
        let rest = rest.trim();
        if rest.is_empty() || rest == "any" {
            return Ok(UsbSelector::default());
        }
        let (kind, serial) = match rest.split_once(':') {
            Some((k, s)) if !s.is_empty() => (k, Some(s.to_string())),
            Some((k, _)) => (k, None),
            None => (rest, None),
        };
        if !TYPES.contains(&kind) {
            return Err(format!(
                "usb:{rest}: unknown camera type `{kind}` (one of {}; or usb:any)",
                TYPES.join(", ")
            ));
        }
        Ok(UsbSelector {
            kind: Some(kind.to_string()),
            serial,
        })
    }
}

#[cfg(feature = "usb")]
pub use device::UsbCamera;

#[cfg(feature = "usb")]
mod device {
    use super::UsbSelector;
    use crate::formats::SensorSize;
    use ipc_schema::Event;
    use neuromorphic_drivers as nd;

    /// An open USB camera and the decoder of its raw buffers.
    pub struct UsbCamera {
        device: nd::Device,
        adapter: nd::Adapter,
        flag: nd::Flag<nd::Error, nd::UsbOverflow>,
        sensor: SensorSize,
        base_us: i64,
        name: String,
    }

    impl UsbCamera {
        /// Opens the first camera `selector` matches.
        pub fn open(selector: &UsbSelector) -> Result<Self, String> {
            let listed = nd::list_devices().map_err(|e| format!("cannot list USB devices: {e}"))?;
            let found = listed.iter().find(|d| {
                selector
                    .kind
                    .as_ref()
                    .is_none_or(|k| d.device_type.to_string() == *k)
                    && selector
                        .serial
                        .as_ref()
                        .is_none_or(|s| d.serial.as_ref().is_ok_and(|ds| ds == s))
            });
            let Some(found) = found else {
                return Err(format!(
                    "no matching USB camera ({} event camera(s) found)",
                    listed.len()
                ));
            };
            let (flag, event_loop) = nd::flag_and_event_loop()
                .map_err(|e| format!("cannot start the USB event loop: {e}"))?;
            let device = found
                .open(None, None, event_loop, flag.clone())
                .map_err(|e| format!("cannot open the {}: {e}", found.device_type))?;
            let (width, height) = match &device {
                nd::Device::PropheseeEvk4(_) => dims(&nd::prophesee_evk4::PROPERTIES),
                nd::Device::PropheseeEvk3Hd(_) => dims(&nd::prophesee_evk3_hd::PROPERTIES),
                nd::Device::InivationDvxplorer(_) => dims(&nd::inivation_dvxplorer::PROPERTIES),
                nd::Device::InivationDavis346(_) => dims(&nd::inivation_davis346::PROPERTIES),
                nd::Device::CenturyarksVga(_) => dims(&nd::centuryarks_vga::PROPERTIES),
                nd::Device::LucidTriton(_) => dims(&nd::lucid_triton::PROPERTIES),
            };
            let adapter = device.create_adapter();
            let name = format!("{} {}", device.name(), device.serial());
            Ok(UsbCamera {
                device,
                adapter,
                flag,
                sensor: SensorSize { width, height },
                base_us: (evcatch_runtime::monotonic_ns() / 1000) as i64,
                name,
            })
        }

        /// The sensor size.
        pub fn sensor(&self) -> SensorSize {
            self.sensor
        }

        /// The camera's name and serial number.
        pub fn name(&self) -> &str {
            &self.name
        }

        /// Appends the events of the next buffer (waiting at most `timeout`); an error when the
        /// device failed (unplugged, USB error).
        pub fn read(
            &mut self,
            timeout: std::time::Duration,
            out: &mut Vec<Event>,
        ) -> Result<(), String> {
            self.flag
                .load_error()
                .map_err(|e| format!("USB camera: {e}"))?;
            let Some(view) = self.device.next_with_timeout(&timeout) else {
                return Ok(());
            };
            let base = self.base_us;
            let mut push = |e: neuromorphic_types::PolarityEvent<u64, u16, u16>| {
                out.push(Event {
                    t_us: base.saturating_add(e.t as i64),
                    x: e.x,
                    y: e.y,
                    polarity: e.polarity as u8,
                    _pad: [0; 3],
                })
            };
            match &mut self.adapter {
                nd::Adapter::Evt3(a) => a.convert(view.slice, &mut push, |_| {}),
                nd::Adapter::Dvxplorer(a) => a.convert(view.slice, &mut push, |_| {}, |_| {}),
                nd::Adapter::Davis346(a) => {
                    a.convert(view.slice, &mut push, |_| {}, |_| {}, |_| {})
                }
            }
            Ok(())
        }
    }

    fn dims<C>(p: &nd::properties::Camera<C>) -> (u16, u16) {
        (p.width, p.height)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn selectors_name_any_camera_a_type_or_one_serial() {
        assert_eq!(UsbSelector::parse("").unwrap(), UsbSelector::default());
        assert_eq!(UsbSelector::parse("any").unwrap(), UsbSelector::default());
        let s = UsbSelector::parse("prophesee_evk4:00050421").unwrap();
        assert_eq!(s.kind.as_deref(), Some("prophesee_evk4"));
        assert_eq!(s.serial.as_deref(), Some("00050421"));
        let e = UsbSelector::parse("evk9").unwrap_err();
        assert!(e.contains("unknown camera type `evk9`"), "{e}");
        assert!(e.contains("inivation_dvxplorer"), "{e}");
    }
}
