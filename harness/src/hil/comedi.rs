//! Comedi backend: comedilib (`libcomedi.so.0`) loaded at run time with libloading, so the harness
//! builds and runs where it is not installed (there is no comedi crate).
//!
//! The library path is, in order: `hil.comedi.library` / `--comedi-lib`, the environment variable
//! `HARNESS_COMEDI_LIB`, then `libcomedi.so.0`. Raw codes are converted with the device's own
//! range table (comedi_get_range, comedi_to_phys/comedi_from_phys) under COMEDI_OOR_NAN, and the
//! codes 0 and maxdata are a sensor fault (out of range).
use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context};

use super::convert::Range;
use super::HilConfig;
use crate::endpoint::{ClockMode, PlantEndpoint, PlantFault, Scaling, StartInfo};

pub const DEFAULT_LIBRARY: &str = "libcomedi.so.0";
pub const LIBRARY_ENV: &str = "HARNESS_COMEDI_LIB";
/// enum comedi_subdevice_type
pub const SUBD_AI: c_int = 1;
pub const SUBD_AO: c_int = 2;
/// enum comedi_oor_behavior
pub const OOR_NAN: c_int = 1;

/// comedilib's `comedi_range`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComediRange {
    pub min: f64,
    pub max: f64,
    pub unit: c_uint,
}

type Dev = *mut c_void;

/// The comedilib functions the harness uses, resolved from the loaded library.
pub struct Comedi {
    path: PathBuf,
    open: unsafe extern "C" fn(*const c_char) -> Dev,
    close: unsafe extern "C" fn(Dev) -> c_int,
    data_read: unsafe extern "C" fn(Dev, c_uint, c_uint, c_uint, c_uint, *mut c_uint) -> c_int,
    data_write: unsafe extern "C" fn(Dev, c_uint, c_uint, c_uint, c_uint, c_uint) -> c_int,
    get_maxdata: unsafe extern "C" fn(Dev, c_uint, c_uint) -> c_uint,
    get_range: unsafe extern "C" fn(Dev, c_uint, c_uint, c_uint) -> *mut ComediRange,
    get_n_channels: unsafe extern "C" fn(Dev, c_uint) -> c_int,
    get_n_ranges: unsafe extern "C" fn(Dev, c_uint, c_uint) -> c_int,
    get_subdevice_type: unsafe extern "C" fn(Dev, c_uint) -> c_int,
    find_subdevice_by_type: unsafe extern "C" fn(Dev, c_int, c_uint) -> c_int,
    to_phys: unsafe extern "C" fn(c_uint, *mut ComediRange, c_uint) -> f64,
    from_phys: unsafe extern "C" fn(f64, *mut ComediRange, c_uint) -> c_uint,
    set_global_oor_behavior: unsafe extern "C" fn(c_int) -> c_int,
    errno: unsafe extern "C" fn() -> c_int,
    strerror: unsafe extern "C" fn(c_int) -> *const c_char,
    // Last: the library must outlive the function pointers above.
    _lib: libloading::Library,
}

/// Where to load comedilib from.
pub fn library_path(configured: Option<&Path>) -> PathBuf {
    configured
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os(LIBRARY_ENV).map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(DEFAULT_LIBRARY))
}

impl Comedi {
    /// Load comedilib and resolve every function; a clear error says what is missing.
    pub fn load(configured: Option<&Path>) -> anyhow::Result<Comedi> {
        let path = library_path(configured);
        // SAFETY: loading a shared library runs its initialisers; comedilib's are benign.
        let lib = unsafe { libloading::Library::new(&path) }.map_err(|e| {
            // libloading's message is "dlopen failed"; the reason (dlerror) is its source.
            let e = crate::util::error_text(&e);
            anyhow::anyhow!(
                "`--plant comedi:` needs comedilib, which could not be loaded from `{}` ({e}). \
                 Install it (Debian/Ubuntu: `apt-get install libcomedi0`; other systems: the \
                 comedilib package) or set {LIBRARY_ENV} / hil.comedi.library to its path",
                path.display()
            )
        })?;
        macro_rules! sym {
            ($name:literal) => {{
                // SAFETY: the type is comedilib.h's prototype for this symbol.
                let s = unsafe { lib.get(concat!($name, "\0").as_bytes()) }.map_err(|e| {
                    anyhow::anyhow!("`{}` is not a usable comedilib: it lacks {} ({e})", path.display(), $name)
                })?;
                *s
            }};
        }
        Ok(Comedi {
            open: sym!("comedi_open"),
            close: sym!("comedi_close"),
            data_read: sym!("comedi_data_read"),
            data_write: sym!("comedi_data_write"),
            get_maxdata: sym!("comedi_get_maxdata"),
            get_range: sym!("comedi_get_range"),
            get_n_channels: sym!("comedi_get_n_channels"),
            get_n_ranges: sym!("comedi_get_n_ranges"),
            get_subdevice_type: sym!("comedi_get_subdevice_type"),
            find_subdevice_by_type: sym!("comedi_find_subdevice_by_type"),
            to_phys: sym!("comedi_to_phys"),
            from_phys: sym!("comedi_from_phys"),
            set_global_oor_behavior: sym!("comedi_set_global_oor_behavior"),
            errno: sym!("comedi_errno"),
            strerror: sym!("comedi_strerror"),
            path: path.clone(),
            _lib: lib,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// comedi_errno and comedi_strerror of the last failed call.
    pub fn last_error(&self) -> (i32, String) {
        // SAFETY: plain calls; strerror returns a static string or NULL.
        unsafe {
            let e = (self.errno)();
            let p = (self.strerror)(e);
            let msg = if p.is_null() { format!("error {e}") } else { CStr::from_ptr(p).to_string_lossy().into_owned() };
            (e, msg)
        }
    }

    /// comedi_set_global_oor_behavior; returns the previous behaviour.
    pub fn set_oor_nan(&self) -> c_int {
        // SAFETY: plain call.
        unsafe { (self.set_global_oor_behavior)(OOR_NAN) }
    }

    /// Open a device file.
    pub fn open(self: &Arc<Self>, device: &str) -> anyhow::Result<Device> {
        let c = CString::new(device).with_context(|| format!("device name `{device}` contains a NUL"))?;
        // SAFETY: valid C string.
        let dev = unsafe { (self.open)(c.as_ptr()) };
        if dev.is_null() {
            let (e, msg) = self.last_error();
            let hint = if Path::new(device).exists() {
                "is the Comedi driver configured for it (comedi_config) and do you have permission?"
            } else {
                "the device does not exist: is the Comedi driver loaded?"
            };
            bail!("cannot open Comedi device {device}: {msg} (comedi errno {e}); {hint}");
        }
        Ok(Device { lib: Arc::clone(self), dev, name: device.to_string() })
    }
}

/// An open Comedi device; closed when dropped.
pub struct Device {
    lib: Arc<Comedi>,
    dev: Dev,
    name: String,
}

/// One configured channel: subdevice, channel, range and the device's conversion table.
#[derive(Debug, Clone, Copy)]
pub struct Channel {
    pub subdevice: u32,
    pub channel: u32,
    pub range: u32,
    pub aref: u32,
    pub maxdata: u32,
    pub table: ComediRange,
}

impl Channel {
    pub fn as_range(&self) -> Range {
        Range { min: self.table.min, max: self.table.max, maxdata: self.maxdata }
    }
}

impl Device {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Resolve a subdevice (given, or the first of `ty`), check channel and range, read maxdata and
    /// the range table.
    pub fn channel(
        &self,
        ty: c_int,
        subdevice: Option<u32>,
        channel: u32,
        range: u32,
        aref: u32,
    ) -> anyhow::Result<Channel> {
        let what = if ty == SUBD_AI { "analog-input" } else { "analog-output" };
        let l = &*self.lib;
        // SAFETY: all calls take the open device handle and plain integers.
        unsafe {
            let sub = match subdevice {
                Some(s) => {
                    let t = (l.get_subdevice_type)(self.dev, s);
                    if t != ty {
                        let (_, msg) = l.last_error();
                        bail!(
                            "{}: subdevice {s} is not an {what} subdevice (type {t}{})",
                            self.name,
                            if t < 0 { format!(": {msg}") } else { String::new() }
                        );
                    }
                    s
                }
                None => {
                    let s = (l.find_subdevice_by_type)(self.dev, ty, 0);
                    if s < 0 {
                        bail!("{} has no {what} subdevice", self.name);
                    }
                    s as u32
                }
            };
            let n_ch = (l.get_n_channels)(self.dev, sub);
            if n_ch < 0 || channel >= n_ch as u32 {
                bail!("{}: {what} subdevice {sub} has {n_ch} channels, channel {channel} does not exist", self.name);
            }
            let n_r = (l.get_n_ranges)(self.dev, sub, channel);
            if n_r < 0 || range >= n_r as u32 {
                bail!(
                    "{}: {what} subdevice {sub} channel {channel} has {n_r} ranges, range {range} does not exist",
                    self.name
                );
            }
            let maxdata = (l.get_maxdata)(self.dev, sub, channel);
            let rp = (l.get_range)(self.dev, sub, channel, range);
            if rp.is_null() || maxdata == 0 {
                let (e, msg) = l.last_error();
                bail!("{}: cannot read the range table of subdevice {sub}: {msg} (comedi errno {e})", self.name);
            }
            let table = *rp;
            if !(table.min.is_finite() && table.max.is_finite() && table.min < table.max) {
                bail!("{}: subdevice {sub} range {range} is [{}, {}]", self.name, table.min, table.max);
            }
            Ok(Channel { subdevice: sub, channel, range, aref, maxdata, table })
        }
    }

    /// comedi_data_read; Err((errno, strerror)).
    #[inline]
    pub fn read(&self, ch: &Channel) -> Result<u32, (i32, String)> {
        let mut code: c_uint = 0;
        // SAFETY: open device, a valid out pointer.
        let r = unsafe { (self.lib.data_read)(self.dev, ch.subdevice, ch.channel, ch.range, ch.aref, &mut code) };
        if r < 0 {
            return Err(self.lib.last_error());
        }
        Ok(code)
    }

    /// comedi_data_write.
    #[inline]
    pub fn write(&self, ch: &Channel, code: u32) -> Result<(), (i32, String)> {
        // SAFETY: open device, plain integers.
        let r = unsafe { (self.lib.data_write)(self.dev, ch.subdevice, ch.channel, ch.range, ch.aref, code) };
        if r < 0 {
            return Err(self.lib.last_error());
        }
        Ok(())
    }

    /// comedi_to_phys with the channel's table.
    #[inline]
    pub fn to_phys(&self, ch: &Channel, code: u32) -> f64 {
        let mut t = ch.table;
        // SAFETY: a valid pointer to our copy of the range.
        unsafe { (self.lib.to_phys)(code, &mut t, ch.maxdata) }
    }

    /// comedi_from_phys with the channel's table.
    #[inline]
    pub fn from_phys(&self, ch: &Channel, v: f64) -> u32 {
        let mut t = ch.table;
        // SAFETY: as above.
        unsafe { (self.lib.from_phys)(v, &mut t, ch.maxdata) }
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: closing the handle opened in `Comedi::open`, once.
        unsafe { (self.lib.close)(self.dev) };
    }
}

/// `--plant comedi:/dev/comediN`: the stage through a DAQ card. Always wall clock.
pub struct ComediEndpoint {
    dev: Device,
    ai: Channel,
    ao: Channel,
    scaling: Scaling,
    last_u: f64,
    last_k: u64,
    errors_in_safe_state: u64,
}

impl ComediEndpoint {
    /// Load comedilib, open the device, resolve the channels and write 0 V.
    pub fn open(cfg: &HilConfig) -> anyhow::Result<ComediEndpoint> {
        let device = cfg.device.as_deref().unwrap_or("/dev/comedi0");
        let c = &cfg.comedi;
        let lib = Arc::new(Comedi::load(c.library.as_deref())?);
        lib.set_oor_nan();
        let dev = lib.open(device)?;
        let ai = dev.channel(SUBD_AI, c.ai_subdevice, c.ai_channel, c.ai_range, c.aref)?;
        let ao = dev.channel(SUBD_AO, c.ao_subdevice, c.ao_channel, c.ao_range, c.aref)?;
        let mut ep =
            ComediEndpoint { dev, ai, ao, scaling: cfg.scaling, last_u: 0.0, last_k: 0, errors_in_safe_state: 0 };
        ep.write_u(0, 0.0, "comedi_data_write (initial 0 V)").map_err(|f| anyhow::anyhow!("{device}: {f}"))?;
        Ok(ep)
    }

    pub fn ai(&self) -> &Channel {
        &self.ai
    }
    pub fn ao(&self) -> &Channel {
        &self.ao
    }
    pub fn library(&self) -> &Path {
        self.dev.lib.path()
    }

    fn write_u(&mut self, k: u64, u: f64, call: &'static str) -> Result<(), PlantFault> {
        let r = self.ao.as_range();
        let v = self.scaling.controller_to_dac_volts(u).clamp(r.min, r.max);
        let code = self.dev.from_phys(&self.ao, v);
        self.dev.write(&self.ao, code).map_err(|(errno, msg)| PlantFault::Daq { k, call, errno, message: msg })?;
        self.last_u = self.scaling.dac_volts_to_controller(r.code_volts(code));
        Ok(())
    }
}

impl PlantEndpoint for ComediEndpoint {
    fn describe(&self) -> String {
        format!(
            "comedi {} (AI sub {} ch {} range {} [{}, {}] V, AO sub {} ch {} range {} [{}, {}] V)",
            self.dev.name(),
            self.ai.subdevice,
            self.ai.channel,
            self.ai.range,
            self.ai.table.min,
            self.ai.table.max,
            self.ao.subdevice,
            self.ao.channel,
            self.ao.range,
            self.ao.table.min,
            self.ao.table.max
        )
    }
    fn clock(&self) -> ClockMode {
        ClockMode::Wall
    }
    fn start(&mut self, _info: &StartInfo) -> Result<(), PlantFault> {
        Ok(())
    }
    fn measure(&mut self, k: u64) -> Result<f64, PlantFault> {
        self.last_k = k;
        let code = self.dev.read(&self.ai).map_err(|(errno, msg)| PlantFault::Daq {
            k,
            call: "comedi_data_read",
            errno,
            message: msg,
        })?;
        if code == 0 || code >= self.ai.maxdata {
            return Err(PlantFault::OutOfRange { k, code, maxdata: self.ai.maxdata });
        }
        let v = self.dev.to_phys(&self.ai, code);
        if v.is_nan() {
            return Err(PlantFault::SensorNan { k });
        }
        Ok(self.scaling.adc_volts_to_um(v))
    }
    fn actuate(&mut self, k: u64, u: f64) -> Result<(), PlantFault> {
        self.write_u(k, u, "comedi_data_write")
    }
    fn safe_write(&mut self, u: f64) -> Result<(), PlantFault> {
        let k = self.last_k;
        let r = self.write_u(k, u, "comedi_data_write (safe state)");
        if r.is_err() {
            self.errors_in_safe_state += 1;
        }
        r
    }
    fn last_output(&self) -> f64 {
        self.last_u
    }
    fn stop(&mut self) -> Result<(), PlantFault> {
        Ok(())
    }
    fn stats(&self) -> Vec<(String, u64)> {
        vec![("write_errors_in_safe_state".into(), self.errors_in_safe_state)]
    }
}
