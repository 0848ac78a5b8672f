//! The command-line form of the option types of lower layers ([`PlantArgs`], [`Split`],
//! [`Objective`]): clap stays in the CLI, and the types stay plain data where they are used.
use std::path::PathBuf;

use clap::builder::PossibleValue;
use clap::{value_parser, Arg, ArgAction, ArgMatches, Command};

use crate::endpoint::ClockMode;
use crate::experiment::metrics::Objective;
use crate::experiment::uncertainty::Split;
use crate::hil::{PlantArgs, PlantSpec};

/// `--NAME VALUE`, optional, with its help line (as clap's derive writes them).
fn opt(id: &'static str, long: &'static str, value_name: &'static str, help: Option<&'static str>) -> Arg {
    let a = Arg::new(id).long(long).action(ArgAction::Set).required(false).value_name(value_name);
    match help {
        Some(h) => a.help(h),
        None => a,
    }
}

impl clap::Args for PlantArgs {
    fn augment_args(cmd: Command) -> Command {
        const CLOCK: &str = "Clock of the emulated DAQ: lock-step or wall";
        cmd.arg(
            opt(
                "plant",
                "plant",
                "KIND",
                Some("Plant endpoint: fmu (default), emulated, emulated:/dev/shm/NAME, comedi:/dev/comedi0"),
            )
            .value_parser(value_parser!(PlantSpec)),
        )
        .arg(opt("clock", "clock", "MODE", Some(CLOCK)).value_parser(value_parser!(ClockMode)))
        .arg(
            opt(
                "daq_profile",
                "daq-profile",
                "NAME",
                Some("Converter profile of the emulated DAQ: pci1710 (12 bit) or pci1716 / 16bit"),
            )
            .value_parser(value_parser!(String)),
        )
        .arg(
            opt(
                "ai_subdevice",
                "ai-subdevice",
                "AI_SUBDEVICE",
                Some("Comedi analog-input subdevice (default: first AI subdevice)"),
            )
            .value_parser(value_parser!(u32)),
        )
        .arg(opt("ai_channel", "ai-channel", "AI_CHANNEL", None).value_parser(value_parser!(u32)))
        .arg(
            opt("ai_range", "ai-range", "AI_RANGE", Some("Comedi AI range index (PCI-1710: 4 = +-10 V)"))
                .value_parser(value_parser!(u32)),
        )
        .arg(opt("ao_subdevice", "ao-subdevice", "AO_SUBDEVICE", None).value_parser(value_parser!(u32)))
        .arg(opt("ao_channel", "ao-channel", "AO_CHANNEL", None).value_parser(value_parser!(u32)))
        .arg(
            opt("ao_range", "ao-range", "AO_RANGE", Some("Comedi AO range index (PCI-1710: 1 = 0-10 V)"))
                .value_parser(value_parser!(u32)),
        )
        .arg(
            opt("sensor_gain", "sensor-gain", "UM_PER_V", Some("Sensor gain, µm per ADC volt"))
                .value_parser(value_parser!(f64)),
        )
        .arg(
            opt("sensor_offset", "sensor-offset", "UM", Some("Sensor offset, µm at 0 V"))
                .value_parser(value_parser!(f64)),
        )
        .arg(
            opt("dac_gain", "dac-gain", "DAC_GAIN", Some("DAC volts per controller volt"))
                .value_parser(value_parser!(f64)),
        )
        .arg(
            opt("dac_offset", "dac-offset", "DAC_OFFSET", Some("DAC volts at controller 0 V"))
                .value_parser(value_parser!(f64)),
        )
        .arg(
            opt(
                "comedi_lib",
                "comedi-lib",
                "PATH",
                Some("Path of libcomedi (default libcomedi.so.0, env HARNESS_COMEDI_LIB)"),
            )
            .value_parser(value_parser!(PathBuf)),
        )
        .arg(
            opt(
                "faults",
                "fault",
                "NAME=VALUE",
                Some("Emulator fault or option, NAME=VALUE (keys of [hil.faults]; repeatable)"),
            )
            .action(ArgAction::Append)
            .value_parser(value_parser!(String)),
        )
        .arg(
            Arg::new("no_rt")
                .long("no-rt")
                .action(ArgAction::SetTrue)
                .help("Do not ask for SCHED_FIFO, mlockall or CPU affinity"),
        )
    }

    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}

impl clap::FromArgMatches for PlantArgs {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        let mut a = PlantArgs::default();
        a.update_from_arg_matches(m)?;
        Ok(a)
    }

    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        fn one<T: Clone + Send + Sync + 'static>(m: &ArgMatches, id: &str) -> Option<T> {
            m.get_one::<T>(id).cloned()
        }
        self.plant = one(m, "plant");
        self.clock = one(m, "clock");
        self.daq_profile = one(m, "daq_profile");
        self.ai_subdevice = one(m, "ai_subdevice");
        self.ai_channel = one(m, "ai_channel");
        self.ai_range = one(m, "ai_range");
        self.ao_subdevice = one(m, "ao_subdevice");
        self.ao_channel = one(m, "ao_channel");
        self.ao_range = one(m, "ao_range");
        self.sensor_gain = one(m, "sensor_gain");
        self.sensor_offset = one(m, "sensor_offset");
        self.dac_gain = one(m, "dac_gain");
        self.dac_offset = one(m, "dac_offset");
        self.comedi_lib = one(m, "comedi_lib");
        self.faults = m.get_many::<String>("faults").map(|v| v.cloned().collect()).unwrap_or_default();
        self.no_rt = m.get_flag("no_rt");
        Ok(())
    }
}

impl clap::ValueEnum for Split {
    fn value_variants<'a>() -> &'a [Self] {
        &[Split::Train, Split::Test]
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        let help = match self {
            Split::Train => "Stages for tuning",
            Split::Test => "Stages for judging",
        };
        Some(PossibleValue::new(self.as_str()).help(help))
    }
}

impl clap::ValueEnum for Objective {
    fn value_variants<'a>() -> &'a [Self] {
        &[Objective::Rms, Objective::Iae, Objective::Max]
    }
    fn to_possible_value(&self) -> Option<PossibleValue> {
        let help = match self {
            Objective::Rms => "RMS error over the window (eq. 41)",
            Objective::Iae => "Integral of |e| over the window divided by its length (the MA of eq. 43)",
            Objective::Max => "max |e| over the window (eq. 42)",
        };
        Some(PossibleValue::new(self.as_str()).help(help))
    }
}
